//! Around the perception pipeline, on the CPU: software frame
//! synchronisation (thesis section 4.3.1), the asparagus register (4.3.3)
//! and target scheduling (4.3.5, 5.3).

pub mod arm;
pub mod frames;
pub mod register;
pub mod schedule;
pub mod sync;
