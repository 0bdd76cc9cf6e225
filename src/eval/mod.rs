//! The thesis' experiments, run on the simulator: `asparagus-vision eval …`.

pub mod cp_filter;
pub mod detector;
pub mod failures;
pub mod harvest;
pub mod plane;
pub mod plot;
pub mod skipped;
pub mod spears;
