//! Around the perception pipeline, on the CPU: software frame
//! synchronisation (thesis section 4.3.1), coordinate frames (4.3.4), the
//! asparagus register (4.3.3), target scheduling (4.3.5, 5.3), the arm and
//! the motion controller it drives.

pub mod arm;
pub mod coords;
pub mod fragments;
pub mod ground_speed;
pub mod logged;
pub mod motion;
pub mod mount_estimate;
pub mod register;
pub mod schedule;
pub mod slip_estimate;
pub mod strips;
pub mod sync;
