//! Scene geometry of the ToF field simulator, in the World frame (x along the
//! row, y across it, z up, metres): a bed heightfield and a list of objects
//! made of two exact primitives, truncated cones and spheres.
//!
//! Spears are chains of truncated cones (tapered, tilted, optionally bent,
//! with a conical tip); weeds are clusters of thin cone blades; clods and
//! stones are partly buried spheres; dowels are cylinders.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::rng;

pub use super::shapes::{Cone, Disc, Hit, Shape, Sphere};

/// Bed cross-section.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum BedShape {
    Flat,
    /// Californian rolled bed (thesis Figure 5.1): a flat top of `top_width`
    /// raised `height` above the furrows, sides sloping at `slope_deg`.
    Trapezoid {
        top_width: f64,
        height: f64,
        slope_deg: f64,
    },
}

/// The soil surface z = h(x, y), sampled on a regular grid and interpolated
/// bilinearly (so a flat bed is exactly a plane).
#[derive(Clone, Debug)]
pub struct Heightfield {
    pub x0: f64,
    pub y0: f64,
    pub cell: f64,
    pub nx: usize,
    pub ny: usize,
    /// Heights, column-major: `h[ix * ny + iy]`.
    pub h: Vec<f32>,
}

impl Heightfield {
    /// Height and gradient (dh/dx, dh/dy) at (x, y); outside the grid the edge value holds.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let inv = 1.0 / self.cell;
        let fx = ((x - self.x0) * inv).clamp(0.0, (self.nx - 2) as f64);
        let fy = ((y - self.y0) * inv).clamp(0.0, (self.ny - 2) as f64);
        let (ix, iy) = ((fx as usize).min(self.nx - 2), (fy as usize).min(self.ny - 2));
        let (ax, ay) = (fx - ix as f64, fy - iy as f64);
        // Column-major (y fastest): an image row sweeps across the bed, so its
        // samples are neighbours in memory.
        let i = ix * self.ny + iy;
        let (h00, h01, h10, h11) = (
            self.h[i] as f64,
            self.h[i + 1] as f64,
            self.h[i + self.ny] as f64,
            self.h[i + self.ny + 1] as f64,
        );
        let h0 = h00 + (h10 - h00) * ax;
        let h1 = h01 + (h11 - h01) * ax;
        let h = h0 + (h1 - h0) * ay;
        let dx = ((h10 - h00) * (1.0 - ay) + (h11 - h01) * ay) * inv;
        let dy = (h1 - h0) * inv;
        (h, dx, dy)
    }

    /// Height only.
    #[inline]
    pub fn height(&self, x: f64, y: f64) -> f64 {
        self.sample(x, y).0
    }
}

/// Smooth value noise in [-1, 1] at (x, y) / scale, seeded.
pub fn value_noise(seed: u64, x: f64, y: f64, scale: f64) -> f64 {
    let (gx, gy) = (x / scale, y / scale);
    let (ix, iy) = (gx.floor(), gy.floor());
    let (fx, fy) = (gx - ix, gy - iy);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let corner = |dx: i64, dy: i64| {
        let k = ((ix as i64 + dx) as u64).wrapping_mul(0x0100_0000_01B3)
            ^ ((iy as i64 + dy) as u64).wrapping_mul(0x9E37_79B9);
        rng::uniform(seed, k) * 2.0 - 1.0
    };
    let a = corner(0, 0) + (corner(1, 0) - corner(0, 0)) * sx;
    let b = corner(0, 1) + (corner(1, 1) - corner(0, 1)) * sx;
    a + (b - a) * sy
}

/// How a bed is built.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BedSpec {
    pub shape: BedShape,
    /// Amplitude of fine roughness, metres (value noise at 25 mm and 80 mm).
    pub roughness: f64,
    /// Local bumps and dips (SE3) per square metre.
    pub bumps_per_m2: f64,
    /// Largest bump or dip height, metres (sign random).
    pub bump_height: f64,
    /// Bump radius range, metres.
    pub bump_radius: (f64, f64),
}

impl BedSpec {
    /// Bake the bed over x in [x0, x1], y in [-half_width, half_width].
    pub fn build(&self, seed: u64, x0: f64, x1: f64, half_width: f64, cell: f64) -> Heightfield {
        let nx = (((x1 - x0) / cell).ceil() as usize + 2).max(2);
        let ny = ((2.0 * half_width / cell).ceil() as usize + 2).max(2);
        let area = (x1 - x0) * 2.0 * half_width;
        let nb = (self.bumps_per_m2 * area).round() as usize;
        let bumps: Vec<(f64, f64, f64, f64)> = (0..nb)
            .map(|k| {
                let u = |j: u64| rng::uniform(seed ^ 0xB0B, k as u64 * 8 + j);
                let r = self.bump_radius.0 + (self.bump_radius.1 - self.bump_radius.0) * u(2);
                let hgt = self.bump_height * (0.3 + 0.7 * u(3)) * if u(4) < 0.5 { -1.0 } else { 1.0 };
                (x0 + (x1 - x0) * u(0), -half_width + 2.0 * half_width * u(1), r, hgt)
            })
            .collect();
        let mut h = vec![0f32; nx * ny];
        use rayon::prelude::*;
        h.par_chunks_mut(ny).enumerate().for_each(|(ix, col)| {
            let x = x0 + ix as f64 * cell;
            for (iy, v) in col.iter_mut().enumerate() {
                let y = -half_width + iy as f64 * cell;
                let mut z = match self.shape {
                    BedShape::Flat => 0.0,
                    BedShape::Trapezoid {
                        top_width,
                        height,
                        slope_deg,
                    } => {
                        let run = height / slope_deg.to_radians().tan();
                        let off = (y.abs() - top_width / 2.0).max(0.0);
                        -(off / run).min(1.0) * height
                    }
                };
                if self.roughness > 0.0 {
                    z += self.roughness
                        * (0.6 * value_noise(seed ^ 0x50_11, x, y, 0.025)
                            + 0.4 * value_noise(seed ^ 0x50_12, x, y, 0.08));
                }
                *v = z as f32;
            }
        });
        // Bumps and dips, each splatted over the cells within 3 radii.
        for &(bx, by, r, bh) in &bumps {
            let (cx, cy) = (((bx - x0) / cell) as i64, ((by + half_width) / cell) as i64);
            let reach = (3.0 * r / cell).ceil() as i64;
            for iy in (cy - reach).max(0)..(cy + reach + 1).min(ny as i64) {
                for ix in (cx - reach).max(0)..(cx + reach + 1).min(nx as i64) {
                    let (x, y) = (x0 + ix as f64 * cell, -half_width + iy as f64 * cell);
                    let d2 = ((x - bx).powi(2) + (y - by).powi(2)) / (r * r);
                    if d2 < 9.0 {
                        let k = ix as usize * ny + iy as usize;
                        h[k] = (h[k] as f64 + bh * (-d2).exp()) as f32;
                    }
                }
            }
        }
        Heightfield {
            x0,
            y0: -half_width,
            cell,
            nx,
            ny,
            h,
        }
    }
}

/// What an object is; `label()` maps it to the ground-truth class name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectClass {
    Spear,
    FallenSpear,
    Weed,
    Clod,
    Stone,
    Dowel,
}

/// Surface look for the RGB render.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Material {
    Soil,
    /// Spear green with bracts; `purple` tints the tip.
    Spear {
        purple: f64,
    },
    Leaf {
        tint: f64,
    },
    Stone {
        grey: f64,
    },
    Matte {
        grey: f64,
    },
}

impl Material {
    /// Near-infrared reflectance used by the ToF dropout model (0..1).
    pub fn nir_albedo(&self) -> f64 {
        match self {
            Material::Soil => 0.35,
            Material::Spear { .. } => 0.6,
            Material::Leaf { .. } => 0.55,
            Material::Stone { grey } => 0.2 + 0.5 * grey,
            Material::Matte { grey } => *grey,
        }
    }
}

/// A primitive with the object it belongs to.
#[derive(Clone, Copy, Debug)]
pub struct Primitive {
    pub shape: Shape,
    /// Bounding sphere of `shape` (centre, radius), for quick rejection.
    pub bounds: (DVec3, f64),
    /// Instance label of the object (>= 2; 1 is soil, 0 is no return).
    pub label: u16,
    pub material: Material,
}

/// Spear attributes that decide the failure classes of thesis Table 5.5.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SpearFlags {
    /// Planted close beside another spear (CE2).
    pub pair: bool,
    /// Planted behind a taller spear along the view (CE1).
    pub hidden: bool,
    /// Malformed or ferning head (CE3).
    pub malformed: bool,
}

/// One spear's ground truth (World frame).
#[derive(Clone, Debug, Serialize)]
pub struct Spear {
    pub label: u16,
    /// Where the axis meets the soil.
    pub base: DVec3,
    pub tip: DVec3,
    /// Tip height above the soil at the base (the thesis' z-height).
    pub z_height: f64,
    /// Polyline length of the axis from the soil to the tip.
    pub length: f64,
    pub diameter: f64,
    pub tilt_deg: f64,
    pub flags: SpearFlags,
    /// Height at or above h_t and well formed.
    pub eligible: bool,
    /// Axis polyline, soil to tip (for the consistency test and the models).
    pub axis: Vec<DVec3>,
}

/// An object of the scene.
#[derive(Clone, Debug, Serialize)]
pub struct Object {
    pub label: u16,
    pub class: ObjectClass,
    /// Index into `Scene::spears` for spears.
    pub spear: Option<usize>,
}

/// Everything the renderer needs.
#[derive(Clone, Debug)]
pub struct Scene {
    pub bed: Heightfield,
    pub bed_spec: BedSpec,
    pub objects: Vec<Object>,
    pub primitives: Vec<Primitive>,
    pub spears: Vec<Spear>,
    pub soil_material: Material,
}

/// Incremental scene construction with labels assigned in order.
pub struct SceneBuilder {
    pub scene: Scene,
}

impl SceneBuilder {
    pub fn new(bed: Heightfield, bed_spec: BedSpec, soil_material: Material) -> Self {
        SceneBuilder {
            scene: Scene {
                bed,
                bed_spec,
                objects: Vec::new(),
                primitives: Vec::new(),
                spears: Vec::new(),
                soil_material,
            },
        }
    }

    fn next_label(&self) -> u16 {
        (self.scene.objects.len() + 2).min(u16::MAX as usize) as u16
    }

    /// Add an object made of `shapes`; returns its label.
    pub fn add(&mut self, class: ObjectClass, material: Material, shapes: &[Shape]) -> u16 {
        let label = self.next_label();
        self.scene.objects.push(Object {
            label,
            class,
            spear: None,
        });
        for &shape in shapes {
            self.scene.primitives.push(Primitive {
                shape,
                bounds: shape.bounds(),
                label,
                material,
            });
        }
        label
    }

    /// Add a spear rooted at (x, y) on the soil.
    #[allow(clippy::too_many_arguments)] // ok: every parameter is a named physical attribute
    pub fn spear(
        &mut self,
        x: f64,
        y: f64,
        height: f64,
        diameter: f64,
        tilt_deg: f64,
        azimuth: f64,
        bend_deg: f64,
        flags: SpearFlags,
        h_t: f64,
        fallen: bool,
    ) -> u16 {
        let ground = self.scene.bed.height(x, y);
        let base = DVec3::new(x, y, ground);
        let r0 = diameter / 2.0;
        let r_top = r0 * 0.8;
        let tip_len = (2.2 * r0).min(height * 0.5).max(0.0);
        let n_seg = 3;
        // Axis: start tilted, bend by bend_deg spread over the segments (towards the azimuth).
        let mut axis = vec![base - DVec3::new(0.0, 0.0, 0.03)];
        let tilt = tilt_deg.to_radians();
        let dir_at = |k: usize| {
            let a = tilt + bend_deg.to_radians() * k as f64 / n_seg as f64;
            let a = if fallen { 88f64.to_radians() } else { a };
            DVec3::new(a.sin() * azimuth.cos(), a.sin() * azimuth.sin(), a.cos())
        };
        // Body length along the axis such that the tip reaches `height` above the soil (approximately for bent spears).
        let cos_mean = (0..n_seg).map(|k| dir_at(k).z).sum::<f64>() / n_seg as f64;
        let body = if fallen {
            height
        } else {
            ((height - tip_len * dir_at(n_seg - 1).z) / cos_mean.max(0.2)).max(0.0)
        };
        let mut p = base;
        axis.push(base);
        let mut shapes = Vec::new();
        shapes.push(Shape::Cone(Cone {
            p0: axis[0],
            p1: base,
            r0,
            r1: r0,
        }));
        for k in 0..n_seg {
            let q = p + dir_at(k) * (body / n_seg as f64);
            let (ra, rb) = (
                r0 + (r_top - r0) * k as f64 / n_seg as f64,
                r0 + (r_top - r0) * (k + 1) as f64 / n_seg as f64,
            );
            if body > 0.0 {
                shapes.push(Shape::Cone(Cone {
                    p0: p,
                    p1: q,
                    r0: ra,
                    r1: rb,
                }));
            }
            p = q;
            axis.push(p);
        }
        let tip = p + dir_at(n_seg - 1) * tip_len;
        if tip_len > 0.0 {
            shapes.push(Shape::Cone(Cone {
                p0: p,
                p1: tip,
                r0: r_top,
                r1: r_top * 0.15,
            }));
        }
        axis.push(tip);
        if flags.malformed {
            // Ferning: thin side shoots from the upper body.
            for j in 0..5 {
                let a = azimuth + j as f64 * 1.3;
                let from = base + (p - base) * (0.55 + 0.08 * j as f64);
                let to = from + DVec3::new(a.cos() * 0.06, a.sin() * 0.06, 0.04);
                shapes.push(Shape::Cone(Cone {
                    p0: from,
                    p1: to,
                    r0: r0 * 0.3,
                    r1: r0 * 0.1,
                }));
            }
        }
        let class = if fallen {
            ObjectClass::FallenSpear
        } else {
            ObjectClass::Spear
        };
        let label = self.add(class, Material::Spear { purple: 0.3 }, &shapes);
        let length = axis.windows(2).skip(1).map(|w| (w[1] - w[0]).length()).sum();
        let z_height = tip.z - ground;
        let idx = self.scene.spears.len();
        if let Some(o) = self.scene.objects.last_mut() {
            o.spear = Some(idx);
        }
        let eligible = !fallen && !flags.malformed && z_height >= h_t;
        self.scene.spears.push(Spear {
            label,
            base,
            tip,
            z_height,
            length,
            diameter,
            tilt_deg: if fallen { 88.0 } else { tilt_deg },
            flags,
            eligible,
            axis: axis[1..].to_vec(),
        });
        label
    }

    /// A dowel (thesis section 3.5.4): a flat-topped vertical cylinder standing
    /// on the soil at (x, y), recorded in `spears` (as class `Dowel`) for its truth.
    pub fn dowel(&mut self, x: f64, y: f64, height: f64, diameter: f64) -> u16 {
        let ground = self.scene.bed.height(x, y);
        let base = DVec3::new(x, y, ground);
        let top = base + DVec3::Z * height;
        let r = diameter / 2.0;
        let shapes = [
            Shape::Cone(Cone {
                p0: base - DVec3::Z * 0.01,
                p1: top,
                r0: r,
                r1: r,
            }),
            Shape::Disc(Disc { c: top, n: DVec3::Z, r }),
        ];
        let label = self.add(ObjectClass::Dowel, Material::Matte { grey: 0.6 }, &shapes);
        let idx = self.scene.spears.len();
        if let Some(o) = self.scene.objects.last_mut() {
            o.spear = Some(idx);
        }
        self.scene.spears.push(Spear {
            label,
            base,
            tip: top,
            z_height: height,
            length: height,
            diameter,
            tilt_deg: 0.0,
            flags: SpearFlags::default(),
            eligible: false,
            axis: vec![base, top],
        });
        label
    }

    /// A weed: `blades` thin cone blades from a crown at (x, y).
    pub fn weed(&mut self, seed: u64, x: f64, y: f64, blades: usize, length: (f64, f64), tint: f64) -> u16 {
        let ground = self.scene.bed.height(x, y);
        let mut shapes = Vec::with_capacity(blades);
        for b in 0..blades {
            let u = |j: u64| rng::uniform(seed, b as u64 * 8 + j);
            let az = u(0) * std::f64::consts::TAU;
            let el = (20.0 + 60.0 * u(1)).to_radians();
            let len = length.0 + (length.1 - length.0) * u(2);
            let p0 = DVec3::new(x + 0.01 * (u(3) - 0.5), y + 0.01 * (u(4) - 0.5), ground - 0.005);
            let dir = DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            shapes.push(Shape::Cone(Cone {
                p0,
                p1: p0 + dir * len,
                r0: 0.002 + 0.002 * u(5),
                r1: 0.0004,
            }));
        }
        self.add(ObjectClass::Weed, Material::Leaf { tint }, &shapes)
    }

    /// A clod or stone: a sphere sunk `sink` of its radius into the soil.
    pub fn lump(&mut self, class: ObjectClass, x: f64, y: f64, r: f64, sink: f64, material: Material) -> u16 {
        let ground = self.scene.bed.height(x, y);
        let c = DVec3::new(x, y, ground + r * (1.0 - 2.0 * sink));
        self.add(class, material, &[Shape::Sphere(Sphere { c, r })])
    }
}
