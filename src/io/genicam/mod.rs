//! GenICam cameras (GigE Vision, USB3 Vision) through aravis: `[genicam]`,
//! how a range component becomes depth, and frame-id bookkeeping (always
//! built and tested), and the source itself (cargo feature `genicam`).

pub mod config;
pub mod frame_ids;
#[cfg(feature = "genicam")]
mod list;
#[cfg(feature = "genicam")]
mod open;
pub mod range;
#[cfg(feature = "genicam")]
mod report;
#[cfg(feature = "genicam")]
mod source;

pub use config::{GenicamConfig, Trigger};
#[cfg(feature = "genicam")]
pub use list::{discover, list, DeviceInfo};
#[cfg(feature = "genicam")]
pub use report::CameraReport;
#[cfg(feature = "genicam")]
pub use source::GenicamSource;
