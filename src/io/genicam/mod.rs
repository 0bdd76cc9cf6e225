//! GenICam cameras (GigE Vision, USB3 Vision) through aravis: `[genicam]`,
//! how a range component becomes depth, and frame-id bookkeeping (always
//! built and tested), and the source itself (cargo feature `genicam`).

pub mod config;
#[cfg(feature = "genicam")]
mod device;
pub mod frame_ids;
pub mod range;

pub use config::{GenicamConfig, Trigger};
#[cfg(feature = "genicam")]
pub use device::{discover, list, CameraReport, DeviceInfo, GenicamSource};
