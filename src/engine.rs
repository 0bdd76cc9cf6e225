//! The engine, per frame (thesis Figure 4.1): odometry from the wheel
//! encoder → the frame perceived ([`Perceiver`]: cloud → box mask → soil
//! plane → clusters → CP filter → spear models) → world base points into the
//! asparagus register → the arm coordinator, ticked between frames.

use glam::DVec3;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::backend::Backend;
use crate::calib::CameraCalibration;
use crate::check;
use crate::cloud::CloudConfig;
use crate::detect::worker::LatestBoxes;
use crate::error::{Error, Result};
use crate::frame::DepthFrame;
use crate::io::qsb::Odometer;
use crate::mask::BoxMask;
use crate::perceive::{PerceiveConfig, Perceiver};
pub use crate::rig::Mount;
use crate::sim::render::mount_rotation;
use crate::spear::{SpearObservation, TopView, TopViewConfig};
use crate::track::arm::{Arm, ArmConfig};
use crate::track::fragments::{fragments, Footprint};
use crate::track::motion::MotionController;
use crate::track::mount_estimate::{MountEstimate, MountTracking};
use crate::track::register::{Detection, Entry, Register, RegisterConfig};
use crate::track::slip_estimate::{SlipEstimate, SlipTracking};

/// The `[engine]` section: the run loop's own settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct EngineSettings {
    /// Arm ticks per second between frames, 1 to 10000 (default 100).
    pub arm_rate_hz: f64,
    /// Clusters one GPU frame keeps: the size of its one readback; a frame
    /// with more is dropped with an error saying so, 1 to 65535 (default 256).
    pub gpu_max_clusters: u32,
    /// The camera's tilt and height follow the soil plane each frame fits,
    /// by this weight a frame, 0 to 1 (0: the configured mount throughout,
    /// the thesis; default 0.05; `track::mount_estimate`).
    pub mount_smoothing: f64,
    /// A plane whose tilt (degrees) or height (metres) is farther than
    /// these from the configured mount is refused (defaults 2.0 and 0.05).
    pub mount_gate_deg: f64,
    pub mount_gate_m: f64,
    /// The odometry's scale follows the register points' drift by this
    /// weight a frame, 0 to 1 (0: λ as calibrated, the thesis; default
    /// 0.05), within ±`slip_max` (0.05), when the entries' odometry spreads
    /// reach `slip_min_spread` m² (1.0), from points seen `slip_ahead_min`
    /// to `slip_ahead_max` m ahead (0.5, 1.2; `track::slip_estimate`).
    pub slip_gain: f64,
    pub slip_max: f64,
    pub slip_min_spread: f64,
    pub slip_ahead_min: f64,
    pub slip_ahead_max: f64,
}

impl Default for EngineSettings {
    fn default() -> Self {
        EngineSettings {
            arm_rate_hz: 100.0,
            gpu_max_clusters: 256,
            mount_smoothing: 0.05,
            mount_gate_deg: 2.0,
            mount_gate_m: 0.05,
            slip_gain: 0.05,
            slip_max: 0.05,
            slip_min_spread: 1.0,
            slip_ahead_min: 0.5,
            slip_ahead_max: 1.2,
        }
    }
}

impl EngineSettings {
    /// Every field in range (section `[engine]`).
    pub fn validate(&self) -> Result<()> {
        check::range("engine", "arm_rate_hz", self.arm_rate_hz, 1.0, 10_000.0)?;
        check::range("engine", "gpu_max_clusters", self.gpu_max_clusters, 1, 65_535)?;
        check::range("engine", "mount_smoothing", self.mount_smoothing, 0.0, 1.0)?;
        check::range("engine", "mount_gate_deg", self.mount_gate_deg, 0.0, 45.0)?;
        check::range("engine", "mount_gate_m", self.mount_gate_m, 0.0, 1.0)?;
        check::range("engine", "slip_gain", self.slip_gain, 0.0, 1.0)?;
        check::range("engine", "slip_max", self.slip_max, 0.0, 0.5)?;
        check::range("engine", "slip_min_spread", self.slip_min_spread, 0.0, 1e6)?;
        check::range("engine", "slip_ahead_min", self.slip_ahead_min, -10.0, 10.0)?;
        check::range(
            "engine",
            "slip_ahead_max",
            self.slip_ahead_max,
            self.slip_ahead_min,
            10.0,
        )
    }

    /// How the odometry's scale follows the register.
    pub fn slip_tracking(&self) -> SlipTracking {
        SlipTracking {
            gain: self.slip_gain,
            max: self.slip_max,
            min_spread: self.slip_min_spread,
            ahead: (self.slip_ahead_min, self.slip_ahead_max),
        }
    }

    /// How the mount follows the soil plane.
    pub fn mount_tracking(&self) -> MountTracking {
        MountTracking {
            smoothing: self.mount_smoothing,
            gate_deg: self.mount_gate_deg,
            gate_m: self.mount_gate_m,
        }
    }
}

/// The sections an engine is built from (`Config::engine` gathers them).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EngineConfig {
    pub cloud: CloudConfig,
    pub perceive: PerceiveConfig,
    pub register: RegisterConfig,
    pub arm: ArmConfig,
    /// When a detection's top may be hidden, its length is not averaged.
    pub top_view: TopViewConfig,
    pub engine: EngineSettings,
    /// Ground-speed regulation ([`Engine::ground_speed_command`]).
    pub ground_speed: crate::track::ground_speed::GroundSpeedConfig,
}

/// Running counts.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EngineStats {
    pub frames: u64,
    /// Frames that failed (a corrupt frame, a stage error): dropped and counted.
    pub dropped: u64,
    pub detections: u64,
    /// Detections dropped as a taller one's fragments ([`crate::track::fragments`]; not in `detections`).
    pub fragments: u64,
    /// Detections joined to a taller one as its other strip ([`crate::track::strips`]; not in `detections`).
    pub strips: u64,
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
    /// Register entries cropped behind the arm, and the confirmed among
    /// them: counted whether or not the engine keeps them ([`Engine::keep_history`]).
    pub cropped: u64,
    pub cropped_confirmed: u64,
    /// Grips the arm made and the engine did not keep.
    pub grips_forgotten: u64,
    /// The GPU fault that moved the engine to the CPU backend (that frame
    /// dropped), if one did: the engine's frame number (from 0) and the error.
    pub gpu_fault: Option<(u64, String)>,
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
    /// The configured mount, and its tilt and height as the soil plane corrects them.
    configured_mount: Mount,
    mount: MountEstimate,
    /// How a frame is perceived (CPU frame, GPU frame, or stage by stage).
    perceiver: Perceiver,
    /// The depth camera's calibration (the CPU perceiver a GPU fault falls back to).
    calib: CameraCalibration,
    pub register: Register,
    /// Entries cropped from the register (behind the arm), for the record,
    /// when the engine keeps its history (else only counted).
    pub archive: Vec<Entry>,
    /// Keep the cropped entries and the arm's grips (an evaluation matches
    /// them against the truth); a run on a field only counts them, so its
    /// memory stays flat however long it runs.
    history: bool,
    pub arm: Arm,
    pub rails: M,
    odometer: Odometer,
    /// The encoder's distance at the last frame, and the distance as the
    /// slip estimate corrects it (the robot x is the mount's start plus it).
    raw_distance: Option<f64>,
    distance: f64,
    slip: SlipEstimate,
    last: Option<(f64, f64)>,
    /// Ground speed estimate, m/s.
    pub speed: f64,
    pub robot_x: f64,
    t_arm: f64,
    /// Is a spear's top seen (else its length does not count)?
    top_view: TopView,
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
        let perceiver = Perceiver::new(
            &backend,
            &calib,
            &cfg.cloud,
            cfg.perceive.clone(),
            cfg.engine.gpu_max_clusters,
        )?;
        Ok(Engine {
            register: Register::new(cfg.register.clone()),
            arm: Arm::new(cfg.arm.clone()),
            top_view: TopView::new(&calib, cfg.top_view.clone()),
            calib,
            cfg,
            robot_x: mount.start_x,
            mount: MountEstimate::new(mount.tilt_deg, mount.height),
            configured_mount: mount,
            perceiver,
            archive: Vec::new(),
            history: false,
            rails,
            odometer: Odometer::new(lambda, modulus),
            raw_distance: None,
            distance: 0.0,
            slip: SlipEstimate::default(),
            last: None,
            speed: 0.0,
            t_arm: f64::NEG_INFINITY,
            stats: EngineStats::default(),
        })
    }

    /// How this engine perceives a frame, for logs.
    pub fn perceiver(&self) -> &'static str {
        self.perceiver.describe()
    }

    /// What the last frame's perception gave (stale after a dropped frame).
    pub fn last_output(&self) -> &crate::perceive::FrameOutput {
        self.perceiver.output()
    }

    /// The last frame's residual points and cluster labels (CPU backend).
    pub fn residual_cloud(&self) -> Option<Vec<([f32; 3], u32)>> {
        self.perceiver.residual_cloud()
    }

    /// The rig's mount, its tilt and height as the soil plane tracks them.
    pub fn mount(&self) -> Mount {
        Mount {
            tilt_deg: self.mount.tilt_deg,
            height: self.mount.height,
            ..self.configured_mount.clone()
        }
    }

    /// The odometry's slip correction.
    pub fn slip_estimate(&self) -> &SlipEstimate {
        &self.slip
    }

    /// The mount tracker (its planes taken and refused).
    pub fn mount_estimate(&self) -> &MountEstimate {
        &self.mount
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
        let dt = 1.0 / self.cfg.engine.arm_rate_hz.max(1.0);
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
        if !self.history {
            self.stats.grips_forgotten += self.arm.grips.len() as u64;
            self.arm.grips.clear();
        }
        Ok(())
    }

    /// The ground speed to command at time `t`, m/s
    /// ([`crate::track::ground_speed`]; `None` under constant control): the
    /// register's qualifying targets where dead reckoning puts them now.
    pub fn ground_speed_command(&self, t: f64) -> Option<f64> {
        use crate::track::ground_speed::{self as gs, SpeedControl};
        let cfg = &self.cfg.ground_speed;
        if cfg.control == SpeedControl::Constant {
            return None;
        }
        let (t0, x0) = self.last.unwrap_or((t, self.robot_x));
        let bl = self.arm.base_link_x(x0 + self.speed * (t - t0).max(0.0));
        let at = |e: &Entry| (e.base[0] - bl, e.base[1]);
        let targets: Vec<(f64, f64)> = self
            .register
            .entries
            .iter()
            .filter(|e| e.harvestable && e.attainable && e.confirmed && !e.harvested)
            .map(at)
            .collect();
        let current = self.arm.target().and_then(|id| self.register.get(id)).map(at);
        let from = self.arm.heading().map_or((0.0, 0.0), |p| (p[0], p[1]));
        let s = gs::Situation {
            targets: &targets,
            current,
            busy_for: gs::busy_for(&self.arm.state, t, &self.cfg.arm, self.arm.move_ends()),
            from,
            speed_now: self.speed,
        };
        Some(gs::command(cfg, &self.cfg.arm, &s))
    }

    /// Keep every cropped register entry in [`Engine::archive`] and every grip
    /// in `arm.grips` (off by default: they are only counted).
    pub fn keep_history(&mut self, keep: bool) {
        self.history = keep;
    }

    /// Confirmed register entries so far: cropped and current.
    pub fn confirmed(&self) -> usize {
        self.stats.cropped_confirmed as usize + self.register.entries.iter().filter(|e| e.confirmed).count()
    }

    /// Grips so far (the spears harvested).
    pub fn harvested(&self) -> usize {
        self.stats.grips_forgotten as usize + self.arm.grips.len()
    }

    /// One frame at time `t` with the encoder reading `count`. A frame the
    /// pipeline cannot process is dropped and counted (its error returned).
    pub fn frame(&mut self, t: f64, depth: &DepthFrame, count: u32, mask: BoxMask) -> Result<()> {
        let x = self.advance(t, count);
        self.finish_frame(depth, mask, x)
    }

    /// One frame masked with the newest boxes of the detector's own thread
    /// (`detect::worker`), made `frame - boxes.frame` frames ago at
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
        boxes: Option<&LatestBoxes>,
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
        let raw = self.odometer.update(count);
        self.distance = match self.raw_distance {
            Some(r) => self.distance + self.slip.step(raw - r),
            None => raw,
        };
        self.raw_distance = Some(raw);
        let x = self.configured_mount.start_x + self.distance;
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
        self.stats.cropped += gone.len() as u64;
        self.stats.cropped_confirmed += gone.iter().filter(|e| e.confirmed).count() as u64;
        if self.history {
            self.archive.extend(gone);
        }
        result
    }

    fn perceive(&mut self, depth: &DepthFrame, mask: BoxMask, robot_x: f64) -> Result<()> {
        let plane = match self.perceiver.run(depth, &mask) {
            Ok(out) => out.plane,
            Err(e) => return Err(self.gpu_fault(e)),
        };
        // This frame's soil plane corrects the mount before its spears go to the World.
        self.mount.update(&self.cfg.engine.mount_tracking(), plane);
        let to_world = self.camera_to_world(robot_x);
        let spears = &self.perceiver.output().spears;
        let hidden = |t: [f64; 3]| self.top_view.hidden(depth, t);
        self.register.set_odometry(
            robot_x,
            self.configured_mount.start_x + self.raw_distance.unwrap_or(0.0),
        );
        register_spears(
            &mut self.register,
            &mut self.stats,
            self.speed,
            &to_world,
            &hidden,
            spears,
        );
        let range = self.register.cfg.rate_range;
        let seen = in_view(&self.calib, self.mount.tilt_deg, self.mount.height, robot_x, range);
        self.register.in_view(&seen);
        self.slip
            .update(&self.cfg.engine.slip_tracking(), &self.register.entries);
        Ok(())
    }

    /// After a frame's error: a GPU backend's device error (a lost device, a
    /// failed submission or readback, a validation error) moves the engine
    /// to the CPU backend for the frames that follow, logged and counted;
    /// the frame itself is dropped. Errors of the frame's data change nothing.
    fn gpu_fault(&mut self, e: Error) -> Error {
        if !(self.perceiver.on_gpu() && matches!(e, Error::Gpu(_))) {
            return e;
        }
        match Perceiver::new(
            &Backend::Cpu,
            &self.calib,
            &self.cfg.cloud,
            self.cfg.perceive.clone(),
            0,
        ) {
            Ok(cpu) => {
                let frame = self.stats.frames.saturating_sub(1); // counted on arrival
                tracing::error!("frame {frame}: {e}; the engine goes on on the CPU backend");
                self.perceiver = cpu;
                self.stats.gpu_fault = Some((frame, e.to_string()));
                Error::Gpu(format!("{e}; the frames that follow run on the CPU backend"))
            }
            Err(cpu_err) => Error::Gpu(format!("{e}; and the CPU backend failed too: {cpu_err}")),
        }
    }

    /// Every entry kept so far: archived (with [`Engine::keep_history`]) and current.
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

/// Is a world point in view of the camera at `robot_x` on a mount of
/// `tilt_deg` and `height`: in front of it within `range` along the
/// optical axis, and projecting (pinhole, no distortion) at least 5 px
/// inside the image?
pub fn in_view(
    calib: &CameraCalibration,
    tilt_deg: f64,
    height: f64,
    robot_x: f64,
    range: f64,
) -> impl Fn([f64; 3]) -> bool + '_ {
    let rt = mount_rotation(tilt_deg).transpose();
    let t = DVec3::new(robot_x, 0.0, height);
    let (w, h) = (calib.width as f64, calib.height as f64);
    move |b| {
        let p = rt * (DVec3::from_array(b) - t);
        if !(p.z > 0.0 && p.z <= range) {
            return false;
        }
        let (u, v) = (calib.fx * p.x / p.z + calib.cx, calib.fy * p.y / p.z + calib.cy);
        (5.0..w - 5.0).contains(&u) && (5.0..h - 5.0).contains(&v)
    }
}

/// One frame's spears (camera frame) into the register at ground speed
/// `speed`, their bases through `to_world`; counted in `stats`.
fn register_spears(
    register: &mut Register,
    stats: &mut EngineStats,
    speed: f64,
    to_world: &dyn Fn(DVec3) -> DVec3,
    top_hidden: &dyn Fn([f64; 3]) -> bool,
    spears: &[SpearObservation],
) {
    let bases: Vec<[f64; 3]> = spears
        .iter()
        .map(|m| to_world(DVec3::from_array(m.base)).to_array())
        .collect();
    let (spears, bases) = crate::track::strips::join_strips(spears, bases, register.cfg.min_apart, &mut stats.strips);
    let feet: Vec<Footprint> = (bases.iter().zip(&spears))
        .map(|(&base, m)| Footprint {
            base,
            z_height: m.z_height,
        })
        .collect();
    let fragment = fragments(&feet, register.cfg.d_t, register.cfg.fragment_ratio);
    stats.fragments += fragment.iter().filter(|&&f| f).count() as u64;
    let dets: Vec<_> = spears
        .iter()
        .zip(&bases)
        .zip(&fragment)
        .filter(|(_, &f)| !f)
        .map(|((m, &base), _)| {
            let length = (!top_hidden(m.top)).then_some(register.cfg.measured(m.length, m.z_height));
            stats.hidden_tops += length.is_none() as u64;
            (base, length)
        })
        .collect();
    stats.detections += dets.len() as u64;
    register.set_ground_speed(speed);
    let primaries = register
        .detect_frame(&dets)
        .iter()
        .filter(|d| matches!(d, Detection::Primary(_)))
        .count();
    stats.primaries += primaries as u64;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(x: f64, z_height: f64) -> SpearObservation {
        SpearObservation {
            base: [x, 0.0, 0.0],
            top: [x, 0.0, z_height],
            length: z_height,
            z_height,
            widths: Default::default(),
            n_points: 50,
            cluster_id: 0,
            bottom: 0.0,
        }
    }

    #[test]
    fn fragments_at_a_spears_foot_do_not_reach_the_register() {
        // A spear, a piece at its foot 20 mm away, a short spear of its own 80 mm away.
        let spears = [obs(1.0, 0.3), obs(1.02, 0.06), obs(1.08, 0.06)];
        for (ratio, entries, dropped) in [(0.5, 2, 1), (0.0, 3, 0)] {
            let mut reg = Register::new(RegisterConfig {
                fragment_ratio: ratio,
                ..Default::default()
            });
            let mut stats = EngineStats::default();
            register_spears(&mut reg, &mut stats, 0.3, &|p| p, &|_| false, &spears);
            assert_eq!(reg.entries.len(), entries, "ratio {ratio}");
            assert_eq!(stats.fragments, dropped, "ratio {ratio}");
            assert_eq!(stats.detections, entries as u64, "ratio {ratio}");
        }
    }

    #[test]
    fn two_strips_of_one_spear_are_one_detection_at_their_mean() {
        // A spear's two strips 12 mm apart (300 and 100 points), a neighbour 40 mm away.
        let mut spears = [obs(1.0, 0.30), obs(1.012, 0.28), obs(1.04, 0.25)];
        spears[0].n_points = 300;
        spears[1].n_points = 100;
        for (min_apart, entries, joined) in [(0.015, 2, 1), (0.0, 3, 0)] {
            let mut reg = Register::new(RegisterConfig {
                min_apart,
                ..Default::default()
            });
            let mut stats = EngineStats::default();
            register_spears(&mut reg, &mut stats, 0.3, &|p| p, &|_| false, &spears);
            assert_eq!(reg.entries.len(), entries, "min_apart {min_apart}");
            assert_eq!(stats.strips, joined, "min_apart {min_apart}");
            assert_eq!(stats.detections, entries as u64, "min_apart {min_apart}");
            if joined > 0 {
                let e = reg.entries.iter().find(|e| e.base[0] < 1.02).unwrap();
                assert!((e.base[0] - 1.003).abs() < 1e-9, "{:?}", e.base);
                assert_eq!(e.lengths, vec![0.30]);
            }
        }
    }

    #[test]
    fn a_leaning_spear_reads_tall_by_length_and_short_by_height() {
        use crate::track::register::Measure;
        // 0.21 m tall, 0.26 m long: under h_t = 0.23 by height, over it by length.
        let mut leaning = obs(1.0, 0.21);
        leaning.length = 0.26;
        for (measure, want, harvestable) in [(Measure::Height, 0.21, false), (Measure::Length, 0.26, true)] {
            let mut reg = Register::new(RegisterConfig {
                measure,
                ..Default::default()
            });
            let mut stats = EngineStats::default();
            register_spears(&mut reg, &mut stats, 0.3, &|p| p, &|_| false, &[leaning]);
            let e = &reg.entries[0];
            assert_eq!(e.lengths, vec![want], "{measure:?}");
            assert_eq!(reg.cfg.harvestable(&e.lengths), harvestable, "{measure:?}");
        }
    }

    #[test]
    fn a_base_is_in_view_where_its_pixel_is() {
        let c = crate::sim::kinect_v2();
        let (tilt, height, x) = (30.0, 1.2, 4.0);
        let r = mount_rotation(tilt);
        // The world point a camera pixel sees at 1.3 m.
        let world = |u: f64, v: f64| {
            let p = DVec3::new((u - c.cx) / c.fx * 1.3, (v - c.cy) / c.fy * 1.3, 1.3);
            (r * p + DVec3::new(x, 0.0, height)).to_array()
        };
        let seen = in_view(&c, tilt, height, x, 2.0);
        let (w, h) = (c.width as f64, c.height as f64);
        assert!(seen(world(w / 2.0, h / 2.0)));
        assert!(seen(world(5.5, h / 2.0)) && !seen(world(4.5, h / 2.0)));
        assert!(seen(world(w / 2.0, h - 5.5)) && !seen(world(w / 2.0, h - 4.5)));
        assert!(!seen([x - 1.0, 0.0, 0.0]), "behind the camera");
        // Another camera position, another view.
        assert!(!in_view(&c, tilt, height, x + 3.0, 2.0)(world(w / 2.0, h / 2.0)));
        // At 1.3 m: inside a 1.31 m range, not a 1.29 m one.
        assert!(in_view(&c, tilt, height, x, 1.31)(world(w / 2.0, h / 2.0)));
        assert!(!in_view(&c, tilt, height, x, 1.29)(world(w / 2.0, h / 2.0)));
    }
}
