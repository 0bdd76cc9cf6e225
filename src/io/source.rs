//! Frame sources: where the engine's frames come from. The simulator is the
//! default; recordings and cameras plug into the same trait.

use crate::calib::CameraCalibration;
use crate::detect::sim::truth_boxes;
use crate::detect::TruthBoxes;
use crate::error::{Error, Result};
use crate::frame::{DepthFrame, RgbFrame};
use crate::rig::{MountSection, RigHints};
use crate::sim::{FrameTruth, Profile, Simulator, TofConfig};

/// One synchronised set of sensor data.
#[derive(Clone)]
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
    /// The boxes (RGB pixels x0, y0, x1, y1) the recorded run masked this
    /// frame with, when the source is a recording that has them.
    pub boxes: Option<Vec<glam::Vec4>>,
    /// Where the camera was when those boxes were made, in its frame now
    /// (metres; zero for boxes of this very frame).
    pub box_shift: [f32; 3],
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
    /// What the source knows of its rig (by default its depth camera).
    fn rig(&self) -> RigHints {
        RigHints {
            camera: Some(self.depth_calibration().clone()),
            ..Default::default()
        }
    }
    /// A camera streaming in real time: it paces itself and passes over what
    /// the consumer has no time for (the run loop neither waits nor skips).
    fn live(&self) -> bool {
        false
    }
    /// The source can give RGB images (a detector's input).
    fn has_rgb(&self) -> bool {
        true
    }
    /// The source's own counters (a camera's stream statistics), for the run's report.
    fn report(&self) -> Option<serde_json::Value> {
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
            calib: sim.depth_calibration().clone(),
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
                    boxes: None,
                    box_shift: [0.0; 3],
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
                    boxes: None,
                    box_shift: [0.0; 3],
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

    fn rig(&self) -> RigHints {
        sim_rig(&self.sim, self.box_seed)
    }

    fn skip(&mut self, n: usize) -> Result<()> {
        self.next = self.next.saturating_add(n);
        Ok(())
    }
}

/// The rig of a simulated row: its cameras, mount, homography and encoder.
pub fn sim_rig(sim: &Simulator, seed: u64) -> RigHints {
    let p = &sim.profile;
    RigHints {
        camera: Some(sim.depth_calibration().clone()),
        mount: Some(MountSection {
            height: p.camera_height,
            tilt_deg: p.tilt_deg,
            start_x: p.start_x,
        }),
        homography: Some(sim.homography),
        metres_per_count: Some(1.0 / p.counts_per_metre),
        modulus: Some(1 << 24),
        seed: Some(seed),
    }
}

/// The first `period` frames of a source, replayed without end: each pass
/// carries the stream's sequence numbers, timestamps and encoder counts on
/// (as if the robot drove on through the same stretch of field again), so a
/// long run — a soak test of memory — is fed for free. The frames are held
/// in memory: `period` × one frame's depth, RGB and truth.
pub struct Cycle {
    frames: Vec<DataFrame>,
    calib: CameraCalibration,
    rig: RigHints,
    name: String,
    fps: Option<f64>,
    next: u64,
    /// One pass's time and encoder counts (the last frame's step included).
    span_t: f64,
    span_counts: i64,
}

impl Cycle {
    /// Read `period` frames (at least 2) of `source` to replay.
    pub fn new(mut source: Box<dyn FrameSource>, period: usize) -> Result<Self> {
        if period < 2 {
            return Err(Error::Config(format!("--cycle {period}: at least 2 frames")));
        }
        let mut frames = Vec::new();
        while frames.len() < period {
            match source.next_frame()? {
                Some(f) => frames.push(f),
                None => break,
            }
        }
        if frames.len() < period {
            return Err(Error::Config(format!(
                "--cycle {period}: {} has only {} frames",
                source.name(),
                frames.len()
            )));
        }
        let (first, last) = (&frames[0], &frames[period - 1]);
        let steps = (period - 1) as f64;
        let span_t = (last.depth.timestamp - first.depth.timestamp) * period as f64 / steps;
        let span_counts = match (first.encoder_counts, last.encoder_counts) {
            (Some(a), Some(b)) => ((b - a) as f64 * period as f64 / steps).round() as i64,
            _ => 0,
        };
        Ok(Cycle {
            calib: source.depth_calibration().clone(),
            rig: source.rig(),
            name: format!("{} (its first {period} frames, cycled)", source.name()),
            fps: source.fps(),
            frames,
            next: 0,
            span_t,
            span_counts,
        })
    }
}

impl FrameSource for Cycle {
    fn next_frame(&mut self) -> Result<Option<DataFrame>> {
        let n = self.frames.len() as u64;
        let (pass, k) = (self.next / n, (self.next % n) as usize);
        let mut f = self.frames[k].clone();
        f.seq = self.next;
        f.depth.timestamp += pass as f64 * self.span_t;
        if let Some(rgb) = &mut f.rgb {
            rgb.timestamp += pass as f64 * self.span_t;
        }
        f.encoder_counts = f.encoder_counts.map(|c| c + pass as i64 * self.span_counts);
        self.next += 1;
        Ok(Some(f))
    }

    fn depth_calibration(&self) -> &CameraCalibration {
        &self.calib
    }

    fn name(&self) -> String {
        self.name.clone()
    }

    fn fps(&self) -> Option<f64> {
        self.fps
    }

    fn rig(&self) -> RigHints {
        self.rig.clone()
    }

    fn skip(&mut self, n: usize) -> Result<()> {
        self.next = self.next.saturating_add(n as u64);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Replayed frames carry the stream's sequence, time and counts on, one
    /// frame step across each seam, and show the same depth as their originals.
    #[test]
    fn a_cycle_carries_time_and_counts_on_across_its_seam() {
        let src = SimSource::new("field-nz", TofConfig::default(), 1, 3).unwrap();
        let mut c = Cycle::new(Box::new(src), 3).unwrap();
        let f: Vec<DataFrame> = (0..7).map(|_| c.next_frame().unwrap().unwrap()).collect();
        let dt = f[1].depth.timestamp - f[0].depth.timestamp;
        let dc = f[1].encoder_counts.unwrap() - f[0].encoder_counts.unwrap();
        assert!(dt > 0.0 && dc > 0);
        for k in 1..7 {
            assert_eq!(f[k].seq, k as u64);
            assert!(
                (f[k].depth.timestamp - f[k - 1].depth.timestamp - dt).abs() < 1e-9,
                "frame {k}"
            );
            let step = f[k].encoder_counts.unwrap() - f[k - 1].encoder_counts.unwrap();
            assert!((step - dc).abs() <= 1, "frame {k}: {step} counts, not {dc}");
            assert_eq!(f[k].depth.data, f[k % 3].depth.data, "frame {k}");
        }
        assert!(Cycle::new(
            Box::new(SimSource::new("field-nz", TofConfig::default(), 1, 2).unwrap()),
            3
        )
        .is_err());
        assert!(Cycle::new(
            Box::new(SimSource::new("field-nz", TofConfig::default(), 1, 2).unwrap()),
            1
        )
        .is_err());
    }
}
