//! The ToF field simulator: seeded asparagus scenes with ground truth, the
//! instrument every figure of the engine is measured with.
//!
//! A [`Simulator`] holds one scene (a row, the lab sandbox or the dowel grid,
//! see [`profile`]) and a camera rig that moves along it; [`Simulator::frame`]
//! renders frame k — Kinect v2 depth with the ToF effects of [`tof`], RGB from
//! a second camera, per-pixel instance labels for both, and a [`FrameTruth`].
//! Everything is a pure function of (profile, ToF settings, seed, k).

pub mod miscalibration;
pub mod motion_blur;
pub mod profile;
pub mod render;
pub mod rgb;
pub mod scene;
pub mod shapes;
pub mod tof;
pub mod truth;
pub mod vehicle;

use glam::DVec3;
use rayon::prelude::*;

use crate::calib::{CalibrationFile, CameraCalibration, Distortion};
use crate::error::{Error, Result};
use crate::frame::{DepthFrame, RgbFrame};
pub use profile::Profile;
use render::{Binned, PosedCamera};
pub use scene::{ObjectClass, Scene};
pub use tof::TofConfig;
pub use truth::FrameTruth;

/// The nominal Kinect v2 calibration shipped in `calibration/kinect_v2.toml`.
pub fn kinect_v2() -> CameraCalibration {
    let file: std::result::Result<CalibrationFile, _> =
        toml::from_str(include_str!("../../calibration/kinect_v2.toml"));
    match file {
        Ok(f) => f.depth,
        Err(e) => panic!("calibration/kinect_v2.toml: {e}"), // ok: compiled in, parsed by every sim test
    }
}

/// The simulated RGB camera: 576x360 (the detector's input size), 70° HFOV, no distortion.
pub fn rgb_camera() -> CameraCalibration {
    let f = 576.0 / (2.0 * 35f64.to_radians().tan());
    CameraCalibration {
        name: "sim rgb 576x360".into(),
        width: 576,
        height: 360,
        fx: f,
        fy: f,
        cx: 287.5,
        cy: 179.5,
        depth_scale: 0.001,
        distortion: Distortion::default(),
    }
}

/// Offset of the RGB camera from the depth camera along the depth camera's x axis, metres.
pub const RGB_OFFSET: f64 = 0.052;

/// One rendered frame.
pub struct SimFrame {
    pub depth: DepthFrame,
    pub rgb: RgbFrame,
    /// Depth-image instance labels: 0 no return, 1 soil, 2.. objects;
    /// [`tof::FLYING_BIT`] marks flying pixels.
    pub depth_labels: Vec<u16>,
    pub rgb_labels: Vec<u16>,
    /// Noise-free camera z-depth, metres (0 = no surface), before quantisation.
    pub clean_z: Vec<f32>,
    /// Measured z-depth, metres, before quantisation.
    pub measured_z: Vec<f32>,
    pub truth: FrameTruth,
}

/// A scene, a rig and the ToF settings.
pub struct Simulator {
    pub profile: Profile,
    pub tof: TofConfig,
    pub seed: u64,
    pub scene: Scene,
    depth_cam: PosedCamera,
    rgb_cam: PosedCamera,
    ray_len: Vec<f32>,
    /// RGB pixel → depth pixel homography of the nominal soil plane (row-major).
    pub homography: [[f64; 3]; 3],
    /// Robot x of frames 0..len() where a vehicle drove them
    /// ([`Simulator::drive`]); later frames at the profile's constant speed.
    path: Vec<f64>,
}

impl Simulator {
    /// The labels of the scene's spears (the truth mask's classes).
    pub fn spear_labels(&self) -> std::collections::HashSet<u16> {
        self.scene
            .objects
            .iter()
            .filter(|o| o.class == scene::ObjectClass::Spear)
            .map(|o| o.label)
            .collect()
    }

    /// Build the scene for `frames` frames of `profile`.
    pub fn new(profile: Profile, tof: TofConfig, seed: u64, frames: usize) -> Result<Self> {
        Self::with_cameras(profile, tof, seed, frames, kinect_v2(), rgb_camera())
    }

    /// As [`Simulator::new`] with other cameras.
    pub fn with_cameras(
        profile: Profile,
        tof: TofConfig,
        seed: u64,
        frames: usize,
        depth: CameraCalibration,
        rgb: CameraCalibration,
    ) -> Result<Self> {
        depth.validate().map_err(Error::Config)?;
        rgb.validate().map_err(Error::Config)?;
        profile.checked_extent(frames)?;
        let scene = profile.build_scene(seed, frames);
        Ok(Self::from_scene(profile, tof, seed, scene, depth, rgb))
    }

    /// A simulator over a scene built elsewhere (tests build analytic scenes).
    pub fn from_scene(
        profile: Profile,
        tof: TofConfig,
        seed: u64,
        scene: Scene,
        depth: CameraCalibration,
        rgb: CameraCalibration,
    ) -> Self {
        let r = render::mount_rotation(profile.tilt_deg);
        let p0 = DVec3::new(profile.start_x, 0.0, profile.camera_height);
        let depth_cam = PosedCamera::new(depth, r, p0);
        let rgb_cam = PosedCamera::new(rgb, r, p0 + r.col(0) * RGB_OFFSET);
        let ray_len = (0..depth_cam.calib.width as usize * depth_cam.calib.height as usize)
            .map(|i| depth_cam.ray(i).map_or(1.0, |r| r.length() as f32))
            .collect();
        let homography = plane_homography(&rgb_cam, &depth_cam);
        Simulator {
            profile,
            tof,
            seed,
            scene,
            depth_cam,
            rgb_cam,
            ray_len,
            homography,
            path: Vec::new(),
        }
    }

    /// The depth camera's calibration.
    pub fn depth_calibration(&self) -> &CameraCalibration {
        &self.depth_cam.calib
    }

    /// Robot (depth camera) x at frame k.
    pub fn robot_x(&self, k: usize) -> f64 {
        match self.path.get(k) {
            Some(&x) => x,
            None => self.profile.start_x + self.profile.speed * k as f64 / self.profile.fps,
        }
    }

    /// Ground speed into frame k, m/s (the profile's, where not driven).
    pub fn speed_at(&self, k: usize) -> f64 {
        match (k.checked_sub(1).and_then(|j| self.path.get(j)), self.path.get(k)) {
            (Some(a), Some(b)) => (b - a) * self.profile.fps,
            _ => self.profile.speed,
        }
    }

    /// Put the robot at world x `x` for frame `k`, the next frame not yet
    /// driven (a vehicle under speed control; frames are driven in order).
    pub fn drive(&mut self, k: usize, x: f64) -> Result<()> {
        if k != self.path.len() || !x.is_finite() {
            return Err(Error::Config(format!(
                "sim: frame {k} driven to x {x} after {} frames driven",
                self.path.len()
            )));
        }
        self.path.push(x);
        Ok(())
    }

    /// The depth camera's pose at frame k.
    pub fn depth_camera(&self, k: usize) -> PosedCamera {
        let mut p = self.depth_cam.position;
        p.x = self.robot_x(k);
        self.depth_cam.moved_to(p)
    }

    fn rgb_camera_at(&self, k: usize) -> PosedCamera {
        let mut p = self.rgb_cam.position;
        p.x += self.robot_x(k) - self.profile.start_x;
        self.rgb_cam.moved_to(p)
    }

    /// Render only frame k's depth image (no RGB, no truth): for experiments
    /// that need depth alone. Identical to `frame(k).depth`.
    pub fn depth_frame(&self, k: usize) -> DepthFrame {
        let fseed = crate::rng::hash64(self.seed, 0xF4A3_0000 + k as u64);
        let dcam = self.depth_camera(k);
        let (_, _, data, _) = self.render_depth(&dcam, fseed, self.speed_at(k));
        DepthFrame {
            width: dcam.calib.width,
            height: dcam.calib.height,
            data,
            timestamp: k as f64 / self.profile.fps,
        }
    }

    /// Frame k's depth image and depth labels (no RGB, no truth): what the
    /// engine's simulated camera and its stand-in detector need.
    pub fn depth_frame_labelled(&self, k: usize) -> (DepthFrame, Vec<u16>) {
        let fseed = crate::rng::hash64(self.seed, 0xF4A3_0000 + k as u64);
        let dcam = self.depth_camera(k);
        let (_, _, data, labels) = self.render_depth(&dcam, fseed, self.speed_at(k));
        (
            DepthFrame {
                width: dcam.calib.width,
                height: dcam.calib.height,
                data,
                timestamp: k as f64 / self.profile.fps,
            },
            labels,
        )
    }

    /// Render frame k.
    pub fn frame(&self, k: usize) -> SimFrame {
        let fseed = crate::rng::hash64(self.seed, 0xF4A3_0000 + k as u64);
        let dcam = self.depth_camera(k);
        let rcam = self.rgb_camera_at(k);
        // Depth and RGB are independent: render them side by side.
        let ((clean, measured, depth_data, depth_labels), (rgb, rgb_labels)) = rayon::join(
            || self.render_depth(&dcam, fseed, self.speed_at(k)),
            || self.render_rgb(&rcam, k),
        );
        let (w, h) = (dcam.calib.width as usize, dcam.calib.height as usize);
        let (rw, rh) = (rcam.calib.width as usize, rcam.calib.height as usize);
        let time = k as f64 / self.profile.fps;
        let truth = truth::frame_truth(self, k, &dcam, &rcam, &depth_labels, &rgb_labels, &measured.flying);
        SimFrame {
            depth: DepthFrame {
                width: w as u32,
                height: h as u32,
                data: depth_data,
                timestamp: time,
            },
            rgb: RgbFrame {
                width: rw as u32,
                height: rh as u32,
                data: rgb,
                timestamp: time,
            },
            depth_labels,
            rgb_labels,
            clean_z: clean.z,
            measured_z: measured.z,
            truth,
        }
    }
}

impl Simulator {
    /// Depth, with ToF effects, the camera moving at `speed` m/s along the
    /// row: (clean render, measured metres, raw units, labels).
    fn render_depth(
        &self,
        dcam: &PosedCamera,
        fseed: u64,
        speed: f64,
    ) -> (render::CleanDepth, tof::Measured, Vec<u16>, Vec<u16>) {
        let clean = render::render_depth(&Binned::new(&self.scene, dcam, 8.0));
        let w = dcam.calib.width as usize;
        let travel = speed * self.tof.motion_time;
        let start_z = (travel != 0.0).then(|| motion_blur::start_depth(&clean, dcam, DVec3::X * travel));
        let seeds = tof::Seeds {
            frame: fseed,
            sensor: crate::rng::hash64(self.seed, 0x5E45_0000),
        };
        let measured = tof::apply(&self.tof, &clean, &self.ray_len, w, seeds, start_z.as_deref());
        let depth_data = tof::quantise(&measured.z, dcam.calib.depth_scale);
        let mut depth_labels = clean.label.clone();
        depth_labels
            .par_iter_mut()
            .zip(measured.flying.par_iter().zip(depth_data.par_iter()))
            .for_each(|(l, (&f, &d))| {
                if d == 0 {
                    *l = 0;
                } else if f {
                    *l |= tof::FLYING_BIT;
                }
            });
        (clean, measured, depth_data, depth_labels)
    }

    /// RGB image and its labels.
    fn render_rgb(&self, rcam: &PosedCamera, k: usize) -> (Vec<u8>, Vec<u16>) {
        let (rw, rh) = (rcam.calib.width as usize, rcam.calib.height as usize);
        let binned = Binned::new(&self.scene, rcam, 8.0);
        let mut rgb = vec![0u8; rw * rh * 3];
        let mut rgb_labels = vec![0u16; rw * rh];
        let sky = rgb::sky(self.profile.lighting);
        rgb.par_chunks_mut(rw * 3)
            .zip(rgb_labels.par_chunks_mut(rw))
            .enumerate()
            .for_each(|(v, (row, lrow))| {
                for u in 0..rw {
                    let c = match binned.cast(u, v) {
                        Some(hit) => {
                            lrow[u] = hit.label;
                            let key = ((k as u64) << 32) | (v * rw + u) as u64;
                            rgb::shade(&hit, rcam.position, self.profile.lighting, self.seed, key)
                        }
                        None => sky,
                    };
                    row[3 * u..3 * u + 3].copy_from_slice(&c);
                }
            });
        (rgb, rgb_labels)
    }
}

/// The homography taking RGB pixels to depth pixels for points on the soil
/// plane z = 0, fitted by least squares over a grid of plane points seen by
/// both cameras (exact for pinhole cameras; the depth camera's distortion
/// leaves a residual, as it did for the thesis' registration).
pub fn plane_homography(from: &PosedCamera, to: &PosedCamera) -> [[f64; 3]; 3] {
    let mut pairs = Vec::new();
    for i in 0..12 {
        for j in 0..12 {
            let x = from.position.x + 0.3 + 2.2 * i as f64 / 11.0;
            let y = -0.8 + 1.6 * j as f64 / 11.0;
            let p = DVec3::new(x, y, 0.0);
            if let (Some(a), Some(b)) = (from.project(from.to_camera(p)), to.project(to.to_camera(p))) {
                pairs.push((a, b));
            }
        }
    }
    crate::homography::fit_normalised(&pairs).unwrap_or([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
}
