//! ROS 2 on the wire: the CDR encoding and the few messages a run reads
//! and records (no ROS install needed).

pub mod cdr;
pub mod msgs;
