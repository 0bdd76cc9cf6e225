//! Frame sources: where the engine's frames come from. The simulator is the
//! default; recordings and cameras plug into the same trait.

use crate::calib::CameraCalibration;
use crate::detect::sim::truth_boxes;
use crate::detect::TruthBoxes;
use crate::error::Result;
use crate::frame::{DepthFrame, RgbFrame};
use crate::sim::{FrameTruth, Profile, Simulator, TofConfig};

/// One synchronised set of sensor data.
pub struct DataFrame {
    /// The frame's number in its stream (0, 1, ...; skipped frames count).
    pub seq: u64,
    pub depth: DepthFrame,
    pub rgb: Option<RgbFrame>,
    /// Wheel-encoder count at capture, when the source has encoders.
    pub encoder_counts: Option<i64>,
    /// Ground truth, when the source knows it (the simulator).
    pub truth: Option<Box<FrameTruth>>,
    /// Per depth pixel, the simulated object label (flying bit included).
    pub labels: Option<Vec<u16>>,
    /// The truth's boxes in the RGB image, for the simulated detector.
    pub truth_boxes: Option<TruthBoxes>,
}

/// A source of frames. `next_frame` returns `Ok(None)` at the end of the stream.
pub trait FrameSource: Send {
    fn next_frame(&mut self) -> Result<Option<DataFrame>>;
    /// The depth camera's calibration.
    fn depth_calibration(&self) -> &CameraCalibration;
    /// A name for logs and reports (`sim:field-nz`, …).
    fn name(&self) -> String;
    /// The camera's nominal frame rate, when the source knows it.
    fn fps(&self) -> Option<f64> {
        None
    }
    /// Pass over `n` frames (a real-time consumer that fell behind).
    fn skip(&mut self, n: usize) -> Result<()> {
        for _ in 0..n {
            if self.next_frame()?.is_none() {
                break;
            }
        }
        Ok(())
    }
}

/// What the simulator renders per frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimFeed {
    /// Depth and per-pixel labels (the truth mask's input); no RGB.
    Labels,
    /// Depth, RGB, the frame's truth and the truth's boxes (a detector's input).
    Full,
}

/// The simulator as a frame source.
pub struct SimSource {
    sim: Simulator,
    calib: CameraCalibration,
    next: usize,
    frames: usize,
    feed: SimFeed,
    /// Seed of the truth boxes' jitter draws (`detect::sim::truth_boxes`).
    box_seed: u64,
}

impl SimSource {
    /// `frames` frames of `profile` (see [`Profile::parse`]) with seed
    /// `seed`, rendered in full (RGB and truth).
    pub fn new(profile: &str, tof: TofConfig, seed: u64, frames: usize) -> Result<Self> {
        let sim = Simulator::new(Profile::parse(profile)?, tof, seed, frames)?;
        Ok(Self::from_simulator(sim, frames, SimFeed::Full, seed))
    }

    /// A source over `sim`'s first `frames` frames.
    pub fn from_simulator(sim: Simulator, frames: usize, feed: SimFeed, box_seed: u64) -> Self {
        SimSource {
            calib: crate::sim::kinect_v2(),
            sim,
            next: 0,
            frames,
            feed,
            box_seed,
        }
    }

    /// The simulator behind the source.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }
}

impl FrameSource for SimSource {
    fn next_frame(&mut self) -> Result<Option<DataFrame>> {
        let k = self.next;
        if k >= self.frames {
            return Ok(None);
        }
        self.next += 1;
        let p = &self.sim.profile;
        let counts = ((self.sim.robot_x(k) - p.start_x) * p.counts_per_metre).round() as i64;
        Ok(Some(match self.feed {
            SimFeed::Labels => {
                let (depth, labels) = self.sim.depth_frame_labelled(k);
                DataFrame {
                    seq: k as u64,
                    depth,
                    rgb: None,
                    encoder_counts: Some(counts),
                    truth: None,
                    labels: Some(labels),
                    truth_boxes: None,
                }
            }
            SimFeed::Full => {
                let f = self.sim.frame(k);
                let boxes = truth_boxes(&f, self.box_seed);
                DataFrame {
                    seq: k as u64,
                    encoder_counts: Some(counts),
                    depth: f.depth,
                    rgb: Some(f.rgb),
                    labels: Some(f.depth_labels),
                    truth: Some(Box::new(f.truth)),
                    truth_boxes: Some(boxes),
                }
            }
        }))
    }

    fn depth_calibration(&self) -> &CameraCalibration {
        &self.calib
    }

    fn name(&self) -> String {
        format!("sim:{}", self.sim.profile.name)
    }

    fn fps(&self) -> Option<f64> {
        Some(self.sim.profile.fps)
    }

    fn skip(&mut self, n: usize) -> Result<()> {
        self.next = self.next.saturating_add(n);
        Ok(())
    }
}
