//! Input and output: file formats, the QSB-D encoder interface and the Galil
//! DMC motion controller (each with a simulator that speaks its protocol).

pub mod depth_image;
pub mod galil;
pub mod pcd;
pub mod qsb;
pub mod source;
