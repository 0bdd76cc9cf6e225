//! RGB shading of ray hits: soil texture, green spears with bracts, weeds in
//! varied greens, stones; lighting for day, twilight and night (LEDs at the
//! camera, as in AHR-1's light shield, thesis line ~4650).

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::render::RayHit;
use super::scene::{value_noise, Material};
use crate::rng;

/// Scene lighting of the RGB camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Lighting {
    Day,
    Twilight,
    Night,
}

impl std::str::FromStr for Lighting {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "day" => Ok(Lighting::Day),
            "twilight" => Ok(Lighting::Twilight),
            "night" => Ok(Lighting::Night),
            _ => Err(format!("lighting {s:?}: expected day, twilight or night")),
        }
    }
}

fn albedo(hit: &RayHit, seed: u64) -> DVec3 {
    let p = hit.point;
    match hit.material {
        Material::Soil => {
            // Grains (one value per 3 mm cell) over smooth 30 mm variation.
            let grain = rng::uniform(
                seed ^ 0x5011,
                ((p.x / 0.003).floor() as i64 as u64) << 32 ^ ((p.y / 0.003).floor() as i64 as u64),
            ) * 2.0
                - 1.0;
            let n2 = value_noise(seed ^ 0x5012, p.x, p.y, 0.03);
            let k = 0.8 + 0.08 * grain + 0.1 * n2;
            DVec3::new(0.46, 0.34, 0.24) * k
        }
        Material::Spear { purple } => {
            // Bracts: darker triangles in rows up the stem.
            let phi = hit.normal.y.atan2(hit.normal.x) / std::f64::consts::TAU;
            let row = p.z / 0.028 + phi * 2.0;
            let bract = (row - row.floor()) < 0.22;
            let base = if bract {
                DVec3::new(0.30, 0.40, 0.17).lerp(DVec3::new(0.42, 0.25, 0.35), purple)
            } else {
                DVec3::new(0.40, 0.62, 0.24)
            };
            base * (0.92 + 0.08 * value_noise(seed ^ 0x5013, p.x + p.z, p.y, 0.01))
        }
        Material::Leaf { tint } => DVec3::new(0.22 + 0.2 * tint, 0.45 + 0.15 * tint, 0.12 + 0.05 * tint),
        Material::Stone { grey } => DVec3::splat(0.35 + 0.4 * grey),
        Material::Matte { grey } => DVec3::splat(grey),
    }
}

/// Sky (no hit) colour.
pub fn sky(lighting: Lighting) -> [u8; 3] {
    match lighting {
        Lighting::Day => [170, 195, 225],
        Lighting::Twilight => [70, 75, 110],
        Lighting::Night => [4, 4, 6],
    }
}

/// Shade one hit seen from `eye`; `noise_key` makes the sensor noise per pixel.
pub fn shade(hit: &RayHit, eye: DVec3, lighting: Lighting, seed: u64, noise_key: u64) -> [u8; 3] {
    let a = albedo(hit, seed);
    let n = hit.normal;
    let to_eye = (eye - hit.point).normalize();
    let n = if n.dot(to_eye) < 0.0 { -n } else { n };
    let light = match lighting {
        Lighting::Day => {
            let sun = DVec3::new(0.3, 0.4, 0.87).normalize();
            DVec3::splat(0.5) + DVec3::new(1.0, 0.97, 0.9) * n.dot(sun).max(0.0) * 0.7
        }
        Lighting::Twilight => {
            let sun = DVec3::new(0.85, 0.2, 0.25).normalize();
            DVec3::new(0.12, 0.13, 0.2) + DVec3::new(0.5, 0.35, 0.3) * n.dot(sun).max(0.0)
        }
        Lighting::Night => {
            let r2 = (eye - hit.point).length_squared().max(0.05);
            DVec3::splat(0.02) + DVec3::splat(1.1 * n.dot(to_eye).max(0.0) / r2)
        }
    };
    let c = a * light;
    let noise = (rng::uniform(seed ^ 0x4A11, noise_key) - 0.5) * 0.025;
    let lut = gamma_lut();
    let to_u8 = |x: f64| lut[((x + noise).clamp(0.0, 1.0) * (GAMMA_STEPS - 1) as f64) as usize];
    [to_u8(c.x), to_u8(c.y), to_u8(c.z)]
}

const GAMMA_STEPS: usize = 4096;

/// Linear [0, 1] → 8-bit with display gamma 2.2, tabulated once.
fn gamma_lut() -> &'static [u8; GAMMA_STEPS] {
    static LUT: std::sync::OnceLock<[u8; GAMMA_STEPS]> = std::sync::OnceLock::new();
    LUT.get_or_init(|| {
        let mut t = [0u8; GAMMA_STEPS];
        for (i, v) in t.iter_mut().enumerate() {
            *v = ((i as f64 / (GAMMA_STEPS - 1) as f64).powf(1.0 / 2.2) * 255.0).round() as u8;
        }
        t
    })
}
