//! Input and output: file formats now; cameras, encoders and the motion
//! controller later.

pub mod depth_image;
pub mod pcd;
pub mod source;
