//! Input and output: file formats, frame sources (the simulator, folders,
//! ROS 2 MCAP bags, GenICam and Kinect v2 cameras), the QSB-D encoder interface and the Galil DMC motion
//! controller (each with a simulator that speaks its protocol).

pub mod backoff;
pub mod depth_image;
pub mod dir_source;
pub mod galil;
pub mod genicam;
#[cfg(feature = "kinect2")]
pub mod kinect2;
pub mod kinect2_model;
pub mod labelled;
pub mod mcap_read;
pub mod mcap_source;
pub mod pcd;
pub mod qsb;
pub mod rgb_image;
pub mod ros;
pub mod source;
