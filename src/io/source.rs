//! Frame sources: where the engine's frames come from. The simulator is the
//! default; recordings and cameras plug into the same trait.

use crate::calib::CameraCalibration;
use crate::error::Result;
use crate::frame::{DepthFrame, RgbFrame};
use crate::sim::{FrameTruth, Profile, Simulator, TofConfig};

/// One synchronised set of sensor data.
pub struct DataFrame {
    pub depth: DepthFrame,
    pub rgb: Option<RgbFrame>,
    /// Wheel-encoder count at capture, when the source has encoders.
    pub encoder_counts: Option<i64>,
    /// Ground truth, when the source knows it (the simulator).
    pub truth: Option<Box<FrameTruth>>,
}

/// A source of frames. `next_frame` returns `Ok(None)` at the end of the stream.
pub trait FrameSource: Send {
    fn next_frame(&mut self) -> Result<Option<DataFrame>>;
    /// The depth camera's calibration.
    fn depth_calibration(&self) -> &CameraCalibration;
    /// A name for logs and reports (`sim:field-nz`, …).
    fn name(&self) -> String;
}

/// The simulator as a frame source.
pub struct SimSource {
    sim: Simulator,
    calib: CameraCalibration,
    next: usize,
    frames: usize,
}

impl SimSource {
    /// `frames` frames of `profile` (see [`Profile::parse`]) with seed `seed`.
    pub fn new(profile: &str, tof: TofConfig, seed: u64, frames: usize) -> Result<Self> {
        let sim = Simulator::new(Profile::parse(profile)?, tof, seed, frames)?;
        Ok(SimSource {
            calib: crate::sim::kinect_v2(),
            sim,
            next: 0,
            frames,
        })
    }

    /// The simulator behind the source.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }
}

impl FrameSource for SimSource {
    fn next_frame(&mut self) -> Result<Option<DataFrame>> {
        if self.next >= self.frames {
            return Ok(None);
        }
        let f = self.sim.frame(self.next);
        self.next += 1;
        Ok(Some(DataFrame {
            encoder_counts: Some(f.truth.encoder_counts),
            depth: f.depth,
            rgb: Some(f.rgb),
            truth: Some(Box::new(f.truth)),
        }))
    }

    fn depth_calibration(&self) -> &CameraCalibration {
        &self.calib
    }

    fn name(&self) -> String {
        format!("sim:{}", self.sim.profile.name)
    }
}
