//! The engine end to end, per frame (on the CPU backend the allocation-free
//! [`crate::pipeline::FramePipeline`]; on the GPU backend cloud, mask, plane
//! and clusters as kernels, CP filter and models on the CPU): odometry from the wheel encoder →
//! depth frame → cloud → box mask → soil plane → clusters → CP filter →
//! spear models ([`crate::spear::observe`]) → world base points into the
//! asparagus register → the arm coordinator, ticked between frames.
//!
//! The mask comes from a [`BoxMask`]: a detector's boxes warped through the
//! homography (the `mask_warp` kernel), or on simulated frames the truth's
//! spear boxes in depth space directly, or none.

use std::collections::HashSet;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::calib::CameraCalibration;
use crate::error::Result;
use crate::frame::{DepthFrame, OrganisedCloud};
use crate::io::galil::MotionController;
use crate::io::qsb::Odometer;
use crate::pipeline::{Backend, CloudStage};
use crate::sim::render::mount_rotation;
use crate::spear::{observe, SpearPipelineConfig};
use crate::track::arm::{Arm, ArmConfig};
use crate::track::register::{Entry, Register, RegisterConfig};

/// Everything the engine is configured with.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EngineConfig {
    pub pipeline: SpearPipelineConfig,
    pub register: RegisterConfig,
    pub arm: ArmConfig,
    /// Arm ticks per second between frames (default 100).
    pub arm_rate_hz: f64,
    /// Clusters one GPU frame keeps (the readback's size; a frame with more
    /// is dropped with an error saying so); 0 = 256.
    pub gpu_max_clusters: u32,
    /// When a detection's top may be hidden, its length is not averaged.
    pub top_view: crate::spear::TopViewConfig,
}

/// Where the depth camera sits on the robot (the AHR-1 mount).
#[derive(Clone, Debug, PartialEq)]
pub struct Mount {
    pub height: f64,
    pub tilt_deg: f64,
    /// World x of the camera when the encoder reads its first count.
    pub start_x: f64,
}

pub use crate::pipeline::BoxMask;

/// Running counts.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EngineStats {
    pub frames: u64,
    /// Frames that failed (a corrupt frame, a stage error): dropped and counted.
    pub dropped: u64,
    pub detections: u64,
    /// Detections whose top may be hidden (their lengths are not averaged).
    pub hidden_tops: u64,
    pub primaries: u64,
    /// Frames masked with the detector thread's boxes ([`Engine::frame_with_boxes`]),
    /// and how many frames old those boxes were: in sum (for the mean) and at most.
    pub box_frames: u64,
    pub box_age_sum: u64,
    pub box_age_max: u64,
    /// Frames that came before the detector's first boxes (nothing kept).
    pub no_boxes: u64,
}

impl EngineStats {
    /// Mean age of the boxes that masked a frame, in frames.
    pub fn box_age_mean(&self) -> f64 {
        if self.box_frames == 0 {
            0.0
        } else {
            self.box_age_sum as f64 / self.box_frames as f64
        }
    }
}

/// The engine.
pub struct Engine<M: MotionController> {
    pub cfg: EngineConfig,
    mount: Mount,
    backend: Backend,
    /// The stage-by-stage path's cloud (MHM on the GPU backend); `None`
    /// when a whole-frame pipeline runs the frame.
    stage: Option<CloudStage>,
    pub register: Register,
    /// Entries cropped from the register (behind the arm), for the record.
    pub archive: Vec<Entry>,
    pub arm: Arm,
    pub rails: M,
    odometer: Odometer,
    last: Option<(f64, f64)>,
    /// Ground speed estimate, m/s.
    pub speed: f64,
    pub robot_x: f64,
    t_arm: f64,
    mask_kernel: Option<crate::gpu::mask_warp::MaskWarp>,
    /// The depth camera, for boxes made at an earlier pose.
    mask_params: crate::layout::ResidualParams,
    /// Is a spear's top seen (else its length does not count)?
    top_view: crate::spear::TopView,
    /// The CPU backend's whole frame (allocation-free); `None` on the GPU backend.
    frame_pipe: Option<Box<crate::pipeline::FramePipeline>>,
    /// The GPU backend's whole frame, one submission (RANSAC); `None` on the
    /// CPU backend and with MHM (which runs stage by stage).
    gpu_pipe: Option<Box<crate::gpu::frame::GpuFramePipeline>>,
    pub stats: EngineStats,
}

impl<M: MotionController> Engine<M> {
    /// An engine on `backend` for `calib`'s camera at `mount`, counting
    /// `lambda` metres per encoder count modulo `modulus`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        cfg: EngineConfig,
        backend: Backend,
        calib: CameraCalibration,
        mount: Mount,
        lambda: f64,
        modulus: u32,
        rails: M,
    ) -> Result<Self> {
        cfg.arm.rails.validate()?;
        let frame_pipe = match backend {
            Backend::Cpu => Some(Box::new(crate::pipeline::FramePipeline::new(
                &calib,
                &Default::default(),
                cfg.pipeline.clone(),
            )?)),
            Backend::Gpu(_) => None,
        };
        let gpu_pipe = match &backend {
            Backend::Gpu(ctx) if cfg.pipeline.soil.method == crate::soil::PlaneMethod::Ransac => {
                Some(Box::new(crate::gpu::frame::GpuFramePipeline::new(
                    ctx.clone(),
                    &calib,
                    &Default::default(),
                    cfg.pipeline.clone(),
                    cfg.gpu_max_clusters,
                )?))
            }
            _ => None,
        };
        let stage = match (&frame_pipe, &gpu_pipe) {
            (None, None) => Some(CloudStage::new(&backend, &calib, &Default::default())?),
            _ => None,
        };
        let top_view = cfg.top_view.clone();
        Ok(Engine {
            register: Register::new(cfg.register.clone()),
            arm: Arm::new(cfg.arm.clone()),
            cfg,
            robot_x: mount.start_x,
            mount,
            backend,
            stage,
            archive: Vec::new(),
            rails,
            odometer: Odometer::new(lambda, modulus),
            last: None,
            speed: 0.0,
            t_arm: f64::NEG_INFINITY,
            mask_kernel: None,
            mask_params: crate::layout::ResidualParams::default().with_camera(&calib),
            top_view: crate::spear::TopView::new(&calib, top_view),
            frame_pipe,
            gpu_pipe,
            stats: EngineStats::default(),
        })
    }

    /// The depth camera's pose in the World frame with the robot at `robot_x`
    /// (the mount's rotation, then the camera's position): camera → World.
    fn camera_to_world(&self, robot_x: f64) -> impl Fn(DVec3) -> DVec3 {
        let r = mount_rotation(self.mount.tilt_deg);
        let t = DVec3::new(robot_x, 0.0, self.mount.height);
        move |p| r * p + t
    }

    /// Tick the arm up to time `t`, dead-reckoning the robot from the last
    /// odometry at the estimated speed; `set_clock` sets a simulated
    /// controller's clock (a real one runs on its own).
    pub fn tick_arm(&mut self, t: f64, set_clock: &mut dyn FnMut(&mut M, f64)) -> Result<()> {
        let dt = 1.0 / self.cfg.arm_rate_hz.max(1.0);
        if !self.t_arm.is_finite() {
            self.t_arm = t;
        }
        let (t0, x0) = self.last.unwrap_or((t, self.robot_x));
        while self.t_arm <= t {
            let ta = self.t_arm;
            set_clock(&mut self.rails, ta);
            let x = x0 + self.speed * (ta - t0);
            self.arm.step(ta, x, self.speed, &mut self.register, &mut self.rails)?;
            self.t_arm += dt;
        }
        Ok(())
    }

    /// One frame at time `t` with the encoder reading `count`. A frame the
    /// pipeline cannot process is dropped and counted (its error returned).
    pub fn frame(&mut self, t: f64, depth: &DepthFrame, count: u32, mask: BoxMask) -> Result<()> {
        let x = self.advance(t, count);
        self.finish_frame(depth, mask, x)
    }

    /// One frame masked with the newest boxes of the detector's own thread
    /// ([`crate::detect::worker`]), made `frame - boxes.frame` frames ago at
    /// odometry x `boxes.robot_x`: each point is tested where it was then
    /// (the shift the odometry gives, [`Engine::shift_since`]); the age is
    /// counted in [`EngineStats`]. Without boxes yet nothing passes the mask.
    #[allow(clippy::too_many_arguments)]
    pub fn frame_with_boxes(
        &mut self,
        t: f64,
        depth: &DepthFrame,
        count: u32,
        frame: u64,
        boxes: Option<&crate::detect::worker::LatestBoxes>,
        rgb_of: &[glam::Vec2],
        margin: f32,
    ) -> Result<()> {
        let x = self.advance(t, count);
        let (b, shift): (&[glam::Vec4], [f32; 3]) = match boxes {
            Some(l) => {
                let age = frame.saturating_sub(l.frame);
                self.stats.box_frames += 1;
                self.stats.box_age_sum += age;
                self.stats.box_age_max = self.stats.box_age_max.max(age);
                (&l.boxes, self.shift_since(l.robot_x, x))
            }
            None => {
                self.stats.no_boxes += 1;
                (&[], [0.0; 3])
            }
        };
        let mask = BoxMask::Boxes {
            boxes: b,
            rgb_of,
            margin,
            shift,
        };
        self.finish_frame(depth, mask, x)
    }

    /// Where the depth camera was at odometry x `then`, in its frame at `now`:
    /// R^T (C_now − C_then) with R the mount's rotation (camera → World) and
    /// C the camera's position, which moves with the robot along World x.
    pub fn shift_since(&self, then: f64, now: f64) -> [f32; 3] {
        camera_shift(self.mount.tilt_deg, now - then)
    }

    /// Odometry and speed for a frame at `t` with encoder reading `count`.
    fn advance(&mut self, t: f64, count: u32) -> f64 {
        self.stats.frames += 1;
        let x = self.mount.start_x + self.odometer.update(count);
        if let Some((t0, x0)) = self.last {
            if t > t0 {
                // Smoothed: encoders at one count per quadrature cycle are coarse.
                let v = (x - x0) / (t - t0);
                self.speed = if self.stats.frames <= 2 {
                    v
                } else {
                    0.7 * self.speed + 0.3 * v
                };
            }
        }
        self.last = Some((t, x));
        self.robot_x = x;
        x
    }

    fn finish_frame(&mut self, depth: &DepthFrame, mask: BoxMask, x: f64) -> Result<()> {
        let result = self.perceive(depth, mask, x);
        if result.is_err() {
            self.stats.dropped += 1;
        }
        // Crop what is behind the rails' back end.
        let behind = self.arm.base_link_x(x) + self.cfg.arm.rails.workspace.min[0] - 0.1;
        let gone = self.register.crop(behind);
        self.archive.extend(gone);
        result
    }

    fn perceive(&mut self, depth: &DepthFrame, mask: BoxMask, robot_x: f64) -> Result<()> {
        let to_world = self.camera_to_world(robot_x);
        // Without a whole-frame pipeline (MHM on the GPU), stage by stage.
        let staged = if self.frame_pipe.is_none() && self.gpu_pipe.is_none() {
            self.observe_in_stages(depth, &mask)?
        } else {
            Vec::new()
        };
        let spears = match (self.frame_pipe.as_mut(), self.gpu_pipe.as_mut()) {
            (Some(pipe), _) => &pipe.run(depth, &mask)?.spears,
            (None, Some(pipe)) => &pipe.run(depth, &mask)?.spears,
            (None, None) => &staged,
        };
        let hidden = |t: [f64; 3]| self.top_view.hidden(depth, t);
        register_spears(
            &mut self.register,
            &mut self.stats,
            self.speed,
            &to_world,
            &hidden,
            spears,
        );
        Ok(())
    }

    /// The stage-by-stage reference path's spears of one frame (`spear::observe`).
    fn observe_in_stages(&mut self, depth: &DepthFrame, mask: &BoxMask) -> Result<Vec<crate::spear::SpearObservation>> {
        let stage = self
            .stage
            .as_mut()
            .ok_or_else(|| crate::Error::Config("the engine has no cloud stage".into()))?;
        let cloud = stage.run(depth)?;
        mask.check(cloud.points.len())?;
        let masked = match mask {
            BoxMask::Boxes {
                boxes,
                rgb_of,
                margin,
                shift,
            } if *shift != [0.0; 3] => {
                // Boxes of an earlier pose: the residual kernel's reprojection, on the CPU.
                let mut mp = self.mask_params;
                mp.set_shift(*shift);
                let points = cloud
                    .points
                    .iter()
                    .enumerate()
                    .map(|(i, &p)| {
                        // Kept points carry their box tag in w, as mask_warp writes them.
                        let t = if p.w != 0.0 {
                            crate::cpu::residual::box_tag(&mp, p, i, rgb_of, boxes, *margin)
                        } else {
                            0
                        };
                        if t != 0 {
                            p.truncate().extend(t as f32)
                        } else {
                            glam::Vec4::ZERO
                        }
                    })
                    .collect();
                OrganisedCloud {
                    width: cloud.width,
                    height: cloud.height,
                    points,
                }
            }
            BoxMask::Boxes {
                boxes, rgb_of, margin, ..
            } => {
                let n = cloud.points.len();
                let params = crate::layout::MaskWarpParams {
                    n_pixels: n as u32,
                    n_boxes: boxes.len() as u32,
                    margin: *margin,
                    _pad: 0,
                };
                let points = match &self.backend {
                    Backend::Gpu(ctx) => {
                        let k = match &self.mask_kernel {
                            Some(k) => k,
                            None => self.mask_kernel.insert(crate::gpu::mask_warp::MaskWarp::new(ctx)?),
                        };
                        k.run(ctx, &params, rgb_of, boxes, &cloud.points)?
                    }
                    Backend::Cpu => {
                        let mut out = vec![glam::Vec4::ZERO; n];
                        crate::cpu::mask_warp::mask_warp(&params, rgb_of, boxes, &cloud.points, &mut out)?;
                        out
                    }
                };
                OrganisedCloud {
                    width: cloud.width,
                    height: cloud.height,
                    points,
                }
            }
            _ => apply_mask(&cloud, mask),
        };
        Ok(observe(&self.cfg.pipeline, &self.backend, &cloud, &masked)?.1)
    }

    /// Every entry seen so far: archived and current.
    pub fn all_entries(&self) -> impl Iterator<Item = &Entry> {
        self.archive.iter().chain(&self.register.entries)
    }
}

/// Where a camera on a mount tilted `tilt_deg` was `travel` metres of
/// forward travel ago, in its present frame: R^T (travel, 0, 0).
pub fn camera_shift(tilt_deg: f64, travel: f64) -> [f32; 3] {
    let d = mount_rotation(tilt_deg).transpose() * DVec3::new(travel, 0.0, 0.0);
    [d.x as f32, d.y as f32, d.z as f32]
}

/// The cloud with pixels outside the mask invalidated.
fn apply_mask(cloud: &OrganisedCloud, mask: &BoxMask) -> OrganisedCloud {
    let mut out = cloud.clone();
    if let BoxMask::Labels { labels, spears } = mask {
        truth_label_mask(labels, spears, &mut out);
    }
    out
}

/// One frame's spears (camera frame) into the register at ground speed
/// `speed`, their bases through `to_world`; counted in `stats`.
fn register_spears(
    register: &mut Register,
    stats: &mut EngineStats,
    speed: f64,
    to_world: &dyn Fn(DVec3) -> DVec3,
    top_hidden: &dyn Fn([f64; 3]) -> bool,
    spears: &[crate::spear::SpearObservation],
) {
    let dets: Vec<_> = spears
        .iter()
        .map(|m| {
            let length = (!top_hidden(m.top)).then_some(m.length);
            stats.hidden_tops += length.is_none() as u64;
            (to_world(DVec3::from_array(m.base)).to_array(), length)
        })
        .collect();
    stats.detections += dets.len() as u64;
    register.set_ground_speed(speed);
    let primaries = register
        .detect_frame(&dets)
        .iter()
        .filter(|d| matches!(d, crate::track::register::Detection::Primary(_)))
        .count();
    stats.primaries += primaries as u64;
}

/// Invalidate every point outside the depth-image boxes (grown by 4 px) of
/// the pixels labelled with one of `spears` (flying pixels included): the
/// simulator's truth standing in for a detector.
pub fn truth_label_mask(labels: &[u16], spears: &HashSet<u16>, cloud: &mut OrganisedCloud) {
    let keep = truth_label_keep(labels, spears, cloud.width as usize, cloud.height as usize);
    for (p, k) in cloud.points.iter_mut().zip(keep) {
        if !k {
            *p = glam::Vec4::ZERO;
        }
    }
}

/// Per pixel of a `w x h` image: inside the box (grown by 4 px) of a pixel
/// labelled with one of `spears` ([`truth_label_mask`]'s test).
pub fn truth_label_keep(labels: &[u16], spears: &HashSet<u16>, w: usize, h: usize) -> Vec<bool> {
    let mut boxes: std::collections::HashMap<u16, [usize; 4]> = Default::default();
    for (i, &l) in labels.iter().enumerate().take(w * h) {
        let l = l & !crate::sim::tof::FLYING_BIT;
        if spears.contains(&l) {
            let (u, v) = (i % w, i / w);
            let b = boxes.entry(l).or_insert([u, v, u, v]);
            *b = [b[0].min(u), b[1].min(v), b[2].max(u), b[3].max(v)];
        }
    }
    let mut keep = vec![false; w * h];
    for b in boxes.values() {
        for v in b[1].saturating_sub(4)..(b[3] + 5).min(h) {
            keep[v * w + b[0].saturating_sub(4)..v * w + (b[2] + 5).min(w)].fill(true);
        }
    }
    keep
}

/// A detector's boxes on a simulated frame, above C_t `confidence`, as the
/// inclusive pixel boxes [`BoxMask::Boxes`] takes.
pub fn detector_boxes(
    det: &mut dyn crate::detect::BoxSource,
    frame: &crate::sim::SimFrame,
    seed: u64,
    confidence: f32,
) -> Result<Vec<glam::Vec4>> {
    let truth = crate::detect::sim::truth_boxes(frame, seed);
    Ok(crate::detect::mask_boxes(
        det.detect(&frame.rgb, Some(&truth))?,
        confidence,
    ))
}
