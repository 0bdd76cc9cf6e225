//! Time-of-flight effects applied to a clean depth render, each with a
//! parameter and a switch: range noise (growing with distance and incidence
//! angle; thesis line ~2770: about 10 mm on its Kinect; see `sigma_1m` for
//! the calibration), flying pixels at
//! depth discontinuities (a mix of foreground and background depth along the
//! ray, redrawn every frame — thesis Figure 3.7), dropouts at grazing angles
//! and low reflectance, optional multipath bias and sunlight; and the errors
//! that do not average out over frames: a per-pixel range offset fixed for
//! the sensor and motion blur at edges from the ground speed. `lab` (the
//! default) is calibrated on the thesis' dowel experiment; `field` is the
//! field profiles' (`docs/experiments.md` gives each magnitude's source).

use serde::{Deserialize, Serialize};

use super::render::CleanDepth;
use crate::rng;

/// Bit set in a depth label pixel when the pixel is a flying pixel.
pub use crate::mask::FLYING_BIT;

/// ToF effect parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TofConfig {
    /// Range noise on/off.
    pub noise: bool,
    /// Range σ at 1 m and normal incidence, metres (default 0.003).
    ///
    /// Calibration: the thesis calls its Kinect's range precision "approximately
    /// 10mm" (line ~2770) without a range; its dowel experiment (Table 3.2)
    /// measured 6.5 mm of unfiltered base-point spread at 1.0-1.7 m. With 0.010
    /// at 1 m our dowel grid spreads 13 mm, twice the thesis' measurement; with
    /// 0.003 (the thesis' q1 → q0 model, `eval cp-filter`) it spreads 7.8 mm,
    /// and σ reaches about 10 mm at 2.3 m, the far half of the field view.
    pub sigma_1m: f64,
    /// σ grows as (range / 1 m)^distance_exponent (default 1.5).
    pub distance_exponent: f64,
    /// σ grows as 1 / cos(incidence)^incidence_exponent (default 0.5), cos floored at 0.2.
    pub incidence_exponent: f64,
    /// Flying pixels on/off.
    pub flying: bool,
    /// Probability that a pixel at a depth discontinuity becomes a flying pixel (default 0.3).
    pub flying_rate: f64,
    /// Depth jump between 4-neighbours that makes a discontinuity, metres (default 0.03).
    pub flying_jump: f64,
    /// Dropouts on/off.
    pub dropouts: bool,
    /// Incidence angle where grazing dropouts start and where every pixel drops, degrees.
    pub grazing_deg: (f64, f64),
    /// Returns weaker than this (albedo · cos / range²) may drop (default 0.02).
    pub min_signal: f64,
    /// Multipath bias on soil next to spears, metres (0 = off; default 0).
    pub multipath_bias: f64,
    /// Sunlight level 0..1: σ x (1 + 2 s) and extra random dropouts 4 % x s (default 0).
    pub sunlight: f64,
    /// σ of a per-pixel range offset drawn once per sensor (the run's seed),
    /// the same in every frame, metres (0 = off; default 0).
    pub fixed_pattern: f64,
    /// Integration span over which the moving camera smears depth edges,
    /// seconds (0 = off; default 0).
    pub motion_time: f64,
}

impl Default for TofConfig {
    fn default() -> Self {
        TofConfig {
            noise: true,
            sigma_1m: 0.003,
            distance_exponent: 1.5,
            incidence_exponent: 0.5,
            flying: true,
            flying_rate: 0.3,
            flying_jump: 0.03,
            dropouts: true,
            grazing_deg: (78.0, 88.0),
            min_signal: 0.02,
            multipath_bias: 0.0,
            sunlight: 0.0,
            fixed_pattern: 0.0,
            motion_time: 0.0,
        }
    }
}

impl TofConfig {
    /// Every effect off: the clean render, quantised.
    pub fn off() -> Self {
        TofConfig {
            noise: false,
            flying: false,
            dropouts: false,
            multipath_bias: 0.0,
            sunlight: 0.0,
            fixed_pattern: 0.0,
            motion_time: 0.0,
            ..Default::default()
        }
    }

    /// The lab's sensor (the default, calibrated on the dowel experiment).
    pub fn lab() -> Self {
        TofConfig::default()
    }

    /// The field profiles' sensor: range σ 10 mm at 1.4 m (the thesis' "range
    /// precision of approximately 10mm", line ~2774), a fixed 2 mm per-pixel
    /// offset, 4 mm of multipath on the soil beside objects and a 15 ms
    /// integration span (the last three assumptions, `docs/experiments.md`).
    pub fn field() -> Self {
        TofConfig {
            sigma_1m: 0.0061,
            fixed_pattern: 0.002,
            multipath_bias: 0.004,
            motion_time: 0.015,
            ..TofConfig::default()
        }
    }

    /// `default` (`base`: the profile's own sensor), `lab`, `field` or `off`,
    /// then `key=value` overrides: `default:sigma_1m=0.004,flying_rate=0.2`,
    /// `off:noise=true`. Keys are the field names; switches take `true`/`false`.
    pub fn parse(spec: &str, base: &TofConfig) -> crate::Result<Self> {
        let (name, rest) = spec.split_once(':').unwrap_or((spec, ""));
        let mut t = match name {
            "default" | "" => base.clone(),
            "lab" => TofConfig::lab(),
            "field" => TofConfig::field(),
            "off" | "clean" => TofConfig::off(),
            other => {
                return Err(crate::Error::Config(format!(
                    "ToF setting {other:?}: expected default, lab, field or off, then key=value overrides"
                )))
            }
        };
        for kv in rest.split(',').filter(|s| !s.is_empty()) {
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| crate::Error::Config(format!("ToF override {kv:?} is not key=value")))?;
            let num = || {
                v.parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite() && *x >= 0.0)
                    .ok_or_else(|| crate::Error::Config(format!("ToF override {k}={v:?}: not a non-negative number")))
            };
            let flag = || {
                v.parse::<bool>()
                    .map_err(|_| crate::Error::Config(format!("ToF override {k}={v:?}: not true or false")))
            };
            match k {
                "noise" => t.noise = flag()?,
                "flying" => t.flying = flag()?,
                "dropouts" => t.dropouts = flag()?,
                "sigma_1m" => t.sigma_1m = num()?,
                "distance_exponent" => t.distance_exponent = num()?,
                "incidence_exponent" => t.incidence_exponent = num()?,
                "flying_rate" => t.flying_rate = num()?.min(1.0),
                "flying_jump" => t.flying_jump = num()?,
                "min_signal" => t.min_signal = num()?,
                "multipath_bias" => t.multipath_bias = num()?,
                "sunlight" => t.sunlight = num()?.min(1.0),
                "fixed_pattern" => t.fixed_pattern = num()?,
                "motion_time" => t.motion_time = num()?.min(1.0),
                _ => return Err(crate::Error::Config(format!("unknown ToF override {k:?}"))),
            }
        }
        Ok(t)
    }

    /// The configured range σ at `range` metres and incidence cosine `cos_inc`.
    pub fn sigma(&self, range: f64, cos_inc: f64) -> f64 {
        self.sigma_1m * pow_fast(range, self.distance_exponent) / pow_fast(cos_inc.max(0.2), self.incidence_exponent)
            * (1.0 + 2.0 * self.sunlight)
    }
}

/// x^e with fast paths for the common exponents (same value as `powf` up to rounding).
#[inline]
fn pow_fast(x: f64, e: f64) -> f64 {
    if e == 0.0 {
        1.0
    } else if e == 0.5 {
        x.sqrt()
    } else if e == 1.0 {
        x
    } else if e == 1.5 {
        x * x.sqrt()
    } else if e == 2.0 {
        x * x
    } else {
        x.powf(e)
    }
}

/// A standard normal draw from two counter-based uniforms (Box-Muller).
#[inline]
pub fn gaussian(seed: u64, counter: u64) -> f64 {
    let u1 = rng::uniform(seed, 2 * counter).max(1e-300);
    let u2 = rng::uniform(seed, 2 * counter + 1);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Two independent standard normals from one pair of counter-based uniforms.
#[inline]
pub fn gaussian_pair(seed: u64, counter: u64) -> (f64, f64) {
    let u1 = rng::uniform(seed, 2 * counter).max(1e-300);
    let u2 = rng::uniform(seed, 2 * counter + 1);
    let r = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
    (r * c, r * s)
}

/// The measured frame: depth in metres (0 = no return) and the flying mask.
pub struct Measured {
    pub z: Vec<f32>,
    pub flying: Vec<bool>,
}

/// The seeds of one frame's effects: `frame` redrawn each frame, `sensor`
/// the same for every frame of one camera (the fixed pattern).
#[derive(Clone, Copy, Debug)]
pub struct Seeds {
    pub frame: u64,
    pub sensor: u64,
}

/// Apply the effects. `ray_len[i]` is |(x/z, y/z, 1)| of pixel i (range = z ·
/// ray_len); `start_z`, where given, the clean depth each pixel saw at the
/// start of the integration ([`super::motion_blur::start_depth`]).
pub fn apply(
    cfg: &TofConfig,
    clean: &CleanDepth,
    ray_len: &[f32],
    width: usize,
    seeds: Seeds,
    start_z: Option<&[f32]>,
) -> Measured {
    let seed = seeds.frame;
    use rayon::prelude::*;
    let n = clean.z.len();
    let h = n / width.max(1);
    let zc = &clean.z;
    let cos_g0 = cfg.grazing_deg.0.to_radians().cos();
    let mut z = vec![0f32; n];
    let mut flying = vec![false; n];
    z.par_chunks_mut(width)
        .zip(flying.par_chunks_mut(width))
        .enumerate()
        .for_each(|(v, (zr, fr))| {
            let mut pair = (usize::MAX, (0.0, 0.0));
            for u in 0..width {
                let i = v * width + u;
                let z0 = zc[i] as f64;
                if z0 <= 0.0 {
                    continue;
                }
                let key = i as u64 * 8;
                let mut zi = z0;
                // Flying pixel: mix with the neighbour across the largest jump.
                if cfg.flying {
                    let (jump, zn) = discontinuity(zc, width, h, u, v);
                    if jump > cfg.flying_jump && rng::uniform(seed ^ 0xF1F1, key) < cfg.flying_rate {
                        let alpha = 0.15 + 0.7 * rng::uniform(seed ^ 0xF1F1, key + 1);
                        zi = z0 + alpha * (zn - z0);
                        fr[u] = true;
                    }
                }
                // Motion blur: the surface changed within the integration.
                if let Some(zs) = start_z.map(|s| s[i] as f64).filter(|&zs| zs > 0.0 && !fr[u]) {
                    if (zs - z0).abs() > cfg.flying_jump {
                        zi = z0 + rng::uniform(seed ^ 0xB1B1, key) * (zs - z0);
                        fr[u] = true;
                    }
                }
                if cfg.multipath_bias > 0.0 && clean.label[i] == 1 && near_object(&clean.label, width, u, v, 3) {
                    zi += cfg.multipath_bias;
                }
                let range = zi * ray_len[i] as f64;
                let cos = clean.cos_inc[i] as f64;
                if cfg.dropouts {
                    let p_graze = if cos >= cos_g0 {
                        0.0
                    } else {
                        let (g0, g1) = cfg.grazing_deg;
                        let inc = cos.clamp(0.0, 1.0).acos().to_degrees();
                        ((inc - g0) / (g1 - g0).max(1e-9)).clamp(0.0, 1.0)
                    };
                    let signal = clean.albedo[i] as f64 * cos / (range * range).max(1e-6);
                    let p_weak = (1.0 - signal / cfg.min_signal).clamp(0.0, 1.0);
                    let p_sun = 0.04 * cfg.sunlight;
                    let p = 1.0 - (1.0 - p_graze) * (1.0 - p_weak) * (1.0 - p_sun);
                    if rng::uniform(seed ^ 0xD0D0, key) < p {
                        fr[u] = false;
                        continue;
                    }
                }
                let mut r = range;
                if cfg.noise {
                    // Pixels 2j and 2j+1 share one Box-Muller draw (its cosine and sine).
                    if pair.0 != i / 2 {
                        pair = (i / 2, gaussian_pair(seed ^ 0x7015E, (i / 2) as u64));
                    }
                    let g = if i % 2 == 0 { pair.1 .0 } else { pair.1 .1 };
                    r += cfg.sigma(range, cos) * g;
                }
                if cfg.fixed_pattern > 0.0 {
                    r += cfg.fixed_pattern * gaussian(seeds.sensor ^ 0xF1CED, i as u64);
                }
                zr[u] = (r / ray_len[i] as f64).max(0.0) as f32;
            }
        });
    Measured { z, flying }
}

/// Largest |depth jump| to a valid 4-neighbour, and that neighbour's depth.
#[inline]
pub fn discontinuity(z: &[f32], w: usize, h: usize, u: usize, v: usize) -> (f64, f64) {
    let i = v * w + u;
    let z0 = z[i] as f64;
    let mut best = (0.0, z0);
    let mut consider = |j: usize| {
        let zj = z[j] as f64;
        if zj > 0.0 && (zj - z0).abs() > best.0 {
            best = ((zj - z0).abs(), zj);
        }
    };
    if u > 0 {
        consider(i - 1);
    }
    if u + 1 < w {
        consider(i + 1);
    }
    if v > 0 {
        consider(i - w);
    }
    if v + 1 < h {
        consider(i + w);
    }
    best
}

fn near_object(label: &[u16], w: usize, u: usize, v: usize, r: usize) -> bool {
    let row = &label[v * w..(v + 1) * w];
    (u.saturating_sub(r)..(u + r + 1).min(w)).any(|x| row[x] >= 2)
}

/// Metres → raw depth units (rounded), 0 stays 0, clamped to u16.
pub fn quantise(z: &[f32], depth_scale: f64) -> Vec<u16> {
    use rayon::prelude::*;
    z.par_iter()
        .map(|&m| {
            if m <= 0.0 {
                0
            } else {
                (m as f64 / depth_scale).round().clamp(1.0, 65_535.0) as u16
            }
        })
        .collect()
}
