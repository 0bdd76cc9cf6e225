//! Simulator profiles: the thesis' scenes, each documented with the lines of
//! `reference/thesis.txt` it reproduces, and the scene generator that builds
//! a seeded [`Scene`] from one.
//!
//! - `lab-sandbox` (section 3.4, lines ~3226-3559): a 2.8 m x 0.6 m sandbox,
//!   camera 0.9 m up at θ ∈ {25, 35, 45, 55, 65}°, clutter level Cl 0-6 of
//!   increasing weed cover. `lab-sandbox:theta=55,cl=6`.
//! - `dowel-grid` (section 3.5.4, lines ~3960-4212): 20 mm dowels planted one
//!   at a time at 45 positions of a 5 x 9 grid with 100 mm spacing on a matte
//!   plate, camera 0.9 m up at 45°. `dowel-grid:pos=12`.
//! - `field-nz` (chapter 5's New Zealand trials): a flat bed with roughness,
//!   bumps and dips (SE3, Table 5.5), about 12.7 spears per metre of row with
//!   about 29 % of them harvest-eligible (h_t = 230 mm, line ~1760): Table
//!   5.4's Harvests block gives its sections' eligible spears (TP + FN =
//!   entries / (1 + R (1/P − 1)): 74, 65 and 84) and its All Detections
//!   block all of their spears (the entries: 257, 252 and 252, the "761
//!   ground-truth z-height measurements" of line ~7668), 223 / 761; close
//!   pairs (CE2), hidden spears (CE1), malformed and ferning spears (CE3),
//!   fallen spears, weeds, clods and stones; camera 0.95 m up at 45° looking
//!   along the row (AHR-1, line ~4660), moving at 0.3 m/s, 30 frames/s.
//! - `field-ca`: the Californian trapezoidal rolled bed of Figure 5.1, larger
//!   clods and grass-like weeds; otherwise as `field-nz`.
//!
//! Every field can be overridden after the name: `field-nz:speed=0.7,lighting=night`.
//! The field profiles' ToF sensor is the field's (`sim::tof::TofConfig::field`),
//! the lab profiles' the lab's; `sensor=lab` gives a field the lab's sensor.

use serde::Serialize;

use super::miscalibration::MiscalibrationConfig;
use super::rgb::Lighting;
use super::scene::{BedShape, BedSpec, Material, ObjectClass, Scene, SceneBuilder, SpearFlags};
use crate::error::{Error, Result};
use crate::rng;

/// The longest simulated row, metres (its bed heightfield: 5 mm cells, about 0.3 MB a metre).
pub const MAX_ROW_M: f64 = 1000.0;

/// How objects are laid out.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum Layout {
    /// Spears along the row's centre line.
    Row,
    /// The lab sandbox: `spears` spears scattered over the box.
    Sandbox { spears: usize },
    /// One dowel at grid position `position` (0..45, row-major, 5 across x 9 along).
    DowelGrid { position: usize },
}

/// Every parameter of a profile.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Profile {
    pub name: String,
    pub layout: Layout,
    pub bed: BedSpec,
    pub soil: Material,
    /// Bed half width (y extent), metres.
    pub half_width: f64,
    /// Row (or box) length, metres.
    pub length: f64,
    pub camera_height: f64,
    pub tilt_deg: f64,
    /// Camera x at frame 0, metres.
    pub start_x: f64,
    /// Ground speed, m/s.
    pub speed: f64,
    /// Camera frame rate, frames/s.
    pub fps: f64,
    /// Clutter level (lab-sandbox), 0-6.
    pub clutter: u32,
    pub spears_per_m: f64,
    /// Share of spears drawn at or above h_t (before malformed, fallen and
    /// hidden ones, which the truth does not count as eligible).
    pub eligible_fraction: f64,
    /// No spear stands with its base x in [clear.0, clear.1) (row layout):
    /// the thesis' field trial cleared "a small zone immediately before each
    /// test section" so that the arm was idle when the section began (line
    /// ~7691). Empty by default.
    pub clear: (f64, f64),
    /// Harvest height threshold h_t, metres.
    pub h_t: f64,
    pub spear_height_max: f64,
    pub diameter: (f64, f64),
    pub max_tilt_deg: f64,
    pub max_bend_deg: f64,
    /// Lateral spread of crowns about the row centre, metres (σ).
    pub spread_y: f64,
    pub p_pair: f64,
    pub p_hidden: f64,
    pub p_malformed: f64,
    pub p_fallen: f64,
    pub weeds_per_m2: f64,
    pub weed_blades: (usize, usize),
    pub weed_length: (f64, f64),
    pub clods_per_m2: f64,
    pub clod_radius: (f64, f64),
    pub stones_per_m2: f64,
    pub stone_radius: (f64, f64),
    pub lighting: Lighting,
    /// Wheel-encoder counts per metre travelled (4096 counts/rev on a 0.6 m wheel).
    pub counts_per_metre: f64,
    /// How far what the engine is told of the rig is off (`field` in the
    /// field profiles, none in the lab's; `calib_error=K` scales `field`).
    pub miscalibration: MiscalibrationConfig,
    /// The ToF sensor's effects: the field's (`TofConfig::field`) or the
    /// lab's (`TofConfig::lab`, calibrated on the dowel experiment);
    /// `sensor=lab` or `sensor=field` chooses.
    pub field_sensor: bool,
}

impl Profile {
    /// The ToF sensor of this profile's scenes: the field's in the field
    /// profiles, the lab's (calibrated on the dowel experiment) in the others.
    pub fn tof(&self) -> super::tof::TofConfig {
        if self.field_sensor {
            super::tof::TofConfig::field()
        } else {
            super::tof::TofConfig::lab()
        }
    }

    fn field_nz() -> Self {
        Profile {
            name: "field-nz".into(),
            layout: Layout::Row,
            bed: BedSpec {
                shape: BedShape::Flat,
                roughness: 0.004,
                bumps_per_m2: 1.5,
                bump_height: 0.025,
                bump_radius: (0.05, 0.15),
            },
            soil: Material::Soil,
            half_width: 0.9,
            length: 30.0,
            camera_height: 0.95,
            tilt_deg: 45.0,
            start_x: 0.0,
            speed: 0.3,
            fps: 30.0,
            clutter: 0,
            spears_per_m: 12.7,
            eligible_fraction: 0.29,
            clear: (0.0, 0.0),
            h_t: 0.23,
            spear_height_max: 0.35,
            diameter: (0.008, 0.025),
            max_tilt_deg: 30.0,
            max_bend_deg: 12.0,
            spread_y: 0.05,
            p_pair: 0.06,
            p_hidden: 0.05,
            p_malformed: 0.04,
            p_fallen: 0.02,
            weeds_per_m2: 2.0,
            weed_blades: (5, 12),
            weed_length: (0.03, 0.12),
            clods_per_m2: 5.0,
            clod_radius: (0.008, 0.025),
            stones_per_m2: 3.0,
            stone_radius: (0.005, 0.015),
            lighting: Lighting::Day,
            counts_per_metre: 4096.0 / (std::f64::consts::PI * 0.6),
            miscalibration: MiscalibrationConfig::field(),
            field_sensor: true,
        }
    }

    /// The named profile with `key=value` overrides (`name:key=value,…`).
    pub fn parse(spec: &str) -> Result<Self> {
        let (name, rest) = spec.split_once(':').unwrap_or((spec, ""));
        let mut p = match name {
            "field-nz" => Profile::field_nz(),
            "field-ca" => Profile {
                name: "field-ca".into(),
                bed: BedSpec {
                    shape: BedShape::Trapezoid {
                        top_width: 0.7,
                        height: 0.2,
                        slope_deg: 35.0,
                    },
                    roughness: 0.006,
                    bumps_per_m2: 2.0,
                    bump_height: 0.03,
                    bump_radius: (0.05, 0.2),
                },
                weed_blades: (8, 20),
                weed_length: (0.08, 0.25),
                weeds_per_m2: 3.0,
                clods_per_m2: 8.0,
                clod_radius: (0.02, 0.06),
                ..Profile::field_nz()
            },
            "lab-sandbox" => Profile {
                name: "lab-sandbox".into(),
                layout: Layout::Sandbox { spears: 6 },
                bed: BedSpec {
                    shape: BedShape::Flat,
                    roughness: 0.003,
                    bumps_per_m2: 0.0,
                    bump_height: 0.0,
                    bump_radius: (0.05, 0.1),
                },
                half_width: 0.3,
                length: 2.8,
                camera_height: 0.9,
                start_x: 0.2,
                speed: 0.0,
                clutter: 0,
                p_pair: 0.0,
                p_hidden: 0.0,
                p_malformed: 0.0,
                p_fallen: 0.0,
                clods_per_m2: 0.0,
                stones_per_m2: 0.0,
                lighting: Lighting::Night,
                miscalibration: MiscalibrationConfig::none(),
                field_sensor: false,
                ..Profile::field_nz()
            },
            "dowel-grid" => Profile {
                name: "dowel-grid".into(),
                layout: Layout::DowelGrid { position: 0 },
                bed: BedSpec {
                    shape: BedShape::Flat,
                    roughness: 0.0,
                    bumps_per_m2: 0.0,
                    bump_height: 0.0,
                    bump_radius: (0.05, 0.1),
                },
                soil: Material::Matte { grey: 0.75 },
                half_width: 0.5,
                length: 2.0,
                camera_height: 0.9,
                start_x: 0.0,
                speed: 0.0,
                diameter: (0.02, 0.02),
                weeds_per_m2: 0.0,
                clods_per_m2: 0.0,
                stones_per_m2: 0.0,
                lighting: Lighting::Night,
                miscalibration: MiscalibrationConfig::none(),
                field_sensor: false,
                ..Profile::field_nz()
            },
            other => {
                return Err(Error::Config(format!(
                    "unknown simulator profile {other:?}; profiles: lab-sandbox, dowel-grid, field-nz, field-ca"
                )))
            }
        };
        for kv in rest.split(',').filter(|s| !s.is_empty()) {
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| Error::Config(format!("profile override {kv:?} is not key=value")))?;
            let num = || {
                v.parse::<f64>()
                    .map_err(|_| Error::Config(format!("profile override {k}={v:?}: not a number")))
            };
            match k {
                "theta" | "tilt" => p.tilt_deg = num()?,
                "cl" | "clutter" => {
                    let c = num()?;
                    if !(0.0..=6.0).contains(&c) {
                        return Err(Error::Config(format!("clutter level {c} is outside 0-6")));
                    }
                    p.clutter = c as u32;
                }
                "pos" | "position" => {
                    let pos = num()? as usize;
                    if pos >= 45 {
                        return Err(Error::Config(format!("dowel position {pos} is outside 0-44")));
                    }
                    p.layout = Layout::DowelGrid { position: pos };
                }
                "speed" => p.speed = num()?,
                "fps" => p.fps = num()?,
                "height" => p.camera_height = num()?,
                "density" => p.spears_per_m = num()?,
                "eligible" => p.eligible_fraction = num()?,
                "clear_from" => p.clear.0 = num()?,
                "clear_to" => p.clear.1 = num()?,
                "length" => p.length = num()?,
                "lighting" => p.lighting = v.parse().map_err(Error::Config)?,
                "sensor" => {
                    p.field_sensor = match v {
                        "field" => true,
                        "lab" => false,
                        _ => return Err(Error::Config(format!("sensor={v:?}: expected field or lab"))),
                    }
                }
                "calib_error" => {
                    let k = num()?;
                    if !(0.0..=10.0).contains(&k) {
                        return Err(Error::Config(format!("calib_error {k} is outside 0-10")));
                    }
                    p.miscalibration = MiscalibrationConfig::field().scaled(k);
                }
                _ => return Err(Error::Config(format!("unknown profile override {k:?}"))),
            }
        }
        // Every override finite and in a range a field could have.
        for (k, v, lo, hi) in [
            ("fps", p.fps, 0.1, 1000.0),
            ("speed", p.speed, 0.0, 10.0),
            ("height", p.camera_height, 0.05, 10.0),
            ("tilt", p.tilt_deg, 1e-3, 90.0),
            ("density", p.spears_per_m, 0.0, 1000.0),
            ("eligible", p.eligible_fraction, 0.0, 1.0),
            ("length", p.length, 0.0, MAX_ROW_M),
            ("clear_from", p.clear.0, -MAX_ROW_M, MAX_ROW_M),
            ("clear_to", p.clear.1, -MAX_ROW_M, MAX_ROW_M),
        ] {
            if !(v >= lo && v <= hi) {
                return Err(Error::Config(format!(
                    "profile {spec:?}: {k} = {} must be in [{lo}, {hi}]",
                    crate::check::shown(v)
                )));
            }
        }
        if p.name == "lab-sandbox" {
            // Clutter: weed clusters cover more of the box as Cl rises (thesis Figure 3.4).
            p.weeds_per_m2 = 4.0 * p.clutter as f64;
            p.weed_blades = (6 + 2 * p.clutter as usize, 10 + 3 * p.clutter as usize);
            p.weed_length = (0.04, 0.08 + 0.02 * p.clutter as f64);
            p.clods_per_m2 = if p.clutter >= 3 { 2.0 * p.clutter as f64 } else { 0.0 };
            p.clod_radius = (0.01, 0.03);
        }
        Ok(p)
    }

    /// The bed's x range for `frames` frames, refused past [`MAX_ROW_M`] (the
    /// heightfield is stored whole: 5 mm cells).
    pub fn checked_extent(&self, frames: usize) -> Result<(f64, f64)> {
        let (x0, x1) = self.x_extent(frames);
        if !(x1 - x0 <= MAX_ROW_M) {
            return Err(Error::Config(format!(
                "a row for {frames} frames at {} m/s and {} frames/s is {:.0} m long; the simulator's limit is {MAX_ROW_M} m",
                self.speed,
                self.fps,
                x1 - x0
            )));
        }
        Ok((x0, x1))
    }

    /// The x range the bed must cover for frames 0..frames.
    pub fn x_extent(&self, frames: usize) -> (f64, f64) {
        let travel = self.speed * frames as f64 / self.fps;
        (self.start_x - 1.0, (self.start_x + travel + 6.0).max(self.length + 1.0))
    }

    /// Build the seeded scene (its extent checked by [`Profile::checked_extent`]).
    pub fn build_scene(&self, seed: u64, frames: usize) -> Scene {
        let (x0, x1) = self.x_extent(frames);
        let bed = self.bed.build(seed, x0, x1, self.half_width + 0.5, 0.005);
        let mut b = SceneBuilder::new(bed, self.bed.clone(), self.soil);
        let u = |stream: u64, k: u64| rng::uniform(seed ^ stream.wrapping_mul(0x1000_0000_01B3), k);
        let height = |k: u64| {
            if u(11, k) < self.eligible_fraction {
                self.h_t + (self.spear_height_max - self.h_t) * u(12, k)
            } else {
                self.h_t * u(12, k).max(0.05)
            }
        };
        let diameter = |k: u64| self.diameter.0 + (self.diameter.1 - self.diameter.0) * u(13, k);
        match &self.layout {
            Layout::DowelGrid { position } => {
                let (i, j) = (position / 5, position % 5);
                let x = self.start_x + self.camera_height - 0.4 + 0.1 * i as f64;
                let y = 0.1 * (j as f64 - 2.0);
                // Dowel height: not given in the thesis; 200 mm assumed.
                b.dowel(x, y, 0.2, 0.02);
            }
            Layout::Sandbox { spears } => {
                for k in 0..*spears as u64 {
                    let x = self.start_x + 0.5 + 1.6 * u(1, k);
                    let y = (u(2, k) - 0.5) * 2.0 * (self.half_width - 0.08);
                    let tilt = self.max_tilt_deg * 0.5 * u(3, k);
                    b.spear(
                        x,
                        y,
                        height(k),
                        diameter(k),
                        tilt,
                        u(4, k) * std::f64::consts::TAU,
                        0.0,
                        SpearFlags::default(),
                        self.h_t,
                        false,
                    );
                }
            }
            Layout::Row => {
                // Spears per metre counts every spear: primaries, pair partners and
                // hidden ones, over the row less its cleared zone.
                let row = (self.start_x + 0.3, self.start_x + self.length);
                let cleared = (self.clear.1.min(row.1) - self.clear.0.max(row.0)).max(0.0);
                let share = 1.0 - cleared / (row.1 - row.0).max(1e-9);
                let n = (self.spears_per_m * self.length * share).round() as usize;
                for k in 0u64.. {
                    if b.scene.spears.len() >= n {
                        break;
                    }
                    let x = self.start_x + 0.3 + (self.length - 0.3) * u(1, k);
                    if x >= self.clear.0 && x < self.clear.1 {
                        continue;
                    }
                    let y = self.spread_y * super::tof::gaussian(seed ^ 0x5EED, k).clamp(-3.0, 3.0);
                    let tilt = self.max_tilt_deg * u(3, k).powi(2);
                    let az = u(4, k) * std::f64::consts::TAU;
                    let bend = self.max_bend_deg * (u(5, k) - 0.5) * 2.0;
                    let malformed = u(6, k) < self.p_malformed;
                    let fallen = u(7, k) < self.p_fallen;
                    let flags = SpearFlags {
                        malformed,
                        ..Default::default()
                    };
                    let h = height(k);
                    b.spear(x, y, h, diameter(k), tilt, az, bend, flags, self.h_t, fallen);
                    if u(8, k) < self.p_pair && b.scene.spears.len() < n {
                        let a = u(9, k) * std::f64::consts::TAU;
                        let gap = 0.015 + 0.015 * u(10, k) + diameter(k);
                        let flags = SpearFlags {
                            pair: true,
                            ..Default::default()
                        };
                        b.spear(
                            x + gap * a.cos(),
                            y + gap * a.sin(),
                            height(k + 7_000_000),
                            diameter(k + 7_000_000),
                            tilt * 0.5,
                            az + 0.5,
                            0.0,
                            flags,
                            self.h_t,
                            false,
                        );
                        if let Some(s) = b.scene.spears.iter_mut().rev().nth(1) {
                            s.flags.pair = true;
                        }
                    }
                    if u(14, k) < self.p_hidden && h > 0.12 && b.scene.spears.len() < n {
                        // Behind along the view (larger x), shorter: occluded by this one (CE1).
                        let flags = SpearFlags {
                            hidden: true,
                            ..Default::default()
                        };
                        b.spear(
                            x + 0.05 + 0.05 * u(15, k),
                            y + 0.005 * (u(16, k) - 0.5),
                            h * (0.4 + 0.4 * u(17, k)),
                            diameter(k),
                            0.0,
                            0.0,
                            0.0,
                            flags,
                            self.h_t,
                            false,
                        );
                    }
                }
            }
        }
        let area = (self.length + 1.0) * 2.0 * self.half_width;
        let count = |density: f64| (density * area).round() as u64;
        let pos = |s: u64, k: u64| {
            (
                self.start_x + (self.length + 1.0) * u(s, k),
                (u(s + 1, k) - 0.5) * 2.0 * self.half_width,
            )
        };
        for k in 0..count(self.weeds_per_m2) {
            let (x, y) = pos(20, k);
            let blades =
                self.weed_blades.0 + (u(22, k) * (self.weed_blades.1 - self.weed_blades.0 + 1) as f64) as usize;
            b.weed(
                seed ^ (k + 1).wrapping_mul(0xABCD),
                x,
                y,
                blades,
                self.weed_length,
                u(23, k),
            );
        }
        for k in 0..count(self.clods_per_m2) {
            let (x, y) = pos(30, k);
            let r = self.clod_radius.0 + (self.clod_radius.1 - self.clod_radius.0) * u(32, k);
            b.lump(ObjectClass::Clod, x, y, r, 0.3 + 0.3 * u(33, k), Material::Soil);
        }
        for k in 0..count(self.stones_per_m2) {
            let (x, y) = pos(40, k);
            let r = self.stone_radius.0 + (self.stone_radius.1 - self.stone_radius.0) * u(42, k);
            b.lump(ObjectClass::Stone, x, y, r, 0.4, Material::Stone { grey: u(43, k) });
        }
        b.scene
    }
}
