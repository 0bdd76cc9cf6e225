//! asparagus-vision: a perception engine for selective robotic harvesting of
//! green asparagus, after M. Peebles' PhD thesis (AHR-1 and AHR-2 harvesters).
//!
//! Every heavy stage is a WGSL compute shader run through wgpu ([`gpu`]) with
//! a CPU twin of the same maths ([`cpu`]) that is both the test oracle and
//! the backend where no GPU exists. The README's "Layout" section maps the
//! modules; `docs/stages.md` holds the thesis notes behind each stage.

// `!(x > t)` is deliberate: it rejects NaN as the shaders' tests do.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// CPU twins keep the shaders' index loops so the two read side by side.
#![allow(clippy::needless_range_loop)]

pub mod backend;
pub mod bench;
pub mod calib;
pub mod check;
pub mod cloud;
pub mod cluster;
pub mod columns;
pub mod compact;
pub mod config;
pub mod cpu;
pub mod detect;
pub mod engine;
pub mod error;
pub mod eval;
pub mod frame;
pub mod gpu;
pub mod homography;
pub mod io;
pub mod layout;
pub mod mask;
pub mod perceive;
pub mod recent;
pub mod rig;
pub mod rng;
pub mod run;
pub mod sim;
pub mod soil;
pub mod spear;
pub mod track;

pub use backend::{Backend, BackendChoice};
pub use calib::CameraCalibration;
pub use cloud::CloudStage;
pub use config::Config;
pub use error::{Error, Result};
pub use frame::{DepthFrame, OrganisedCloud, RgbFrame};
