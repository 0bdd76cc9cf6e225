//! Ray casting of a [`Scene`] through a camera: exact ray-primitive hits,
//! Newton's method on the bed heightfield, primitives binned into 16x16-pixel
//! tiles by their bounding spheres in undistorted ray space (so lens
//! distortion never drops a hit). Rows run in parallel with rayon; every
//! random draw is a pure function of (seed, frame, pixel), so output does not
//! depend on thread scheduling.

use std::sync::Arc;

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use super::scene::{Hit, Material, Scene, Shape};
use crate::calib::CameraCalibration;

/// Tile edge in pixels.
const TILE: usize = 16;

/// A posed camera: intrinsics (with distortion) and World ← Camera rotation and position.
#[derive(Clone, Debug)]
pub struct PosedCamera {
    pub calib: CameraCalibration,
    /// Columns are the camera's x (right), y (down), z (forward) axes in the World frame.
    pub world_from_cam: DMat3,
    pub position: DVec3,
    /// Camera-frame ray (x/z, y/z, 1) per pixel, `None` where distortion cannot be inverted.
    rays: Arc<[Option<DVec3>]>,
    /// Per tile: min/max of x/z and y/z over its pixels.
    tile_rect: Arc<[[f64; 4]]>,
    tiles_x: usize,
    tiles_y: usize,
}

/// Rotation of a camera pitched down by `tilt_deg` from horizontal, looking along +x
/// (thesis AHR-1: 45°, 950 mm). Camera x = -World y (right when looking along +x).
pub fn mount_rotation(tilt_deg: f64) -> DMat3 {
    let t = tilt_deg.to_radians();
    let (s, c) = (t.sin(), t.cos());
    DMat3::from_cols(
        DVec3::new(0.0, -1.0, 0.0),
        DVec3::new(-s, 0.0, -c),
        DVec3::new(c, 0.0, -s),
    )
}

impl PosedCamera {
    pub fn new(calib: CameraCalibration, world_from_cam: DMat3, position: DVec3) -> Self {
        let table = calib.ray_table();
        let rays: Arc<[Option<DVec3>]> = table
            .rays
            .iter()
            .map(|r| (r.w > 0.0).then(|| DVec3::new(r.x as f64, r.y as f64, 1.0)))
            .collect();
        let (w, h) = (calib.width as usize, calib.height as usize);
        let (tiles_x, tiles_y) = (w.div_ceil(TILE), h.div_ceil(TILE));
        let mut tile_rect =
            vec![[f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY]; tiles_x * tiles_y];
        for v in 0..h {
            for u in 0..w {
                if let Some(r) = rays[v * w + u] {
                    let t = &mut tile_rect[(v / TILE) * tiles_x + u / TILE];
                    t[0] = t[0].min(r.x);
                    t[1] = t[1].max(r.x);
                    t[2] = t[2].min(r.y);
                    t[3] = t[3].max(r.y);
                }
            }
        }
        PosedCamera {
            calib,
            world_from_cam,
            position,
            rays,
            tile_rect: tile_rect.into(),
            tiles_x,
            tiles_y,
        }
    }

    /// The same camera moved to `position`.
    pub fn moved_to(&self, position: DVec3) -> Self {
        PosedCamera {
            position,
            ..self.clone()
        }
    }

    /// Camera-frame ray of pixel `i` (x/z, y/z, 1).
    pub fn ray(&self, i: usize) -> Option<DVec3> {
        self.rays[i]
    }

    /// A World point in the camera frame.
    pub fn to_camera(&self, p: DVec3) -> DVec3 {
        self.world_from_cam.transpose() * (p - self.position)
    }

    /// A camera-frame point in the World frame.
    pub fn to_world(&self, p: DVec3) -> DVec3 {
        self.world_from_cam * p + self.position
    }

    /// Pixel of a camera-frame point (with distortion), if in front of the camera.
    pub fn project(&self, p: DVec3) -> Option<(f64, f64)> {
        if p.z <= 1e-6 {
            return None;
        }
        Some(self.calib.pixel_of(p.to_array()))
    }

    /// Soil plane z = `height` (World) in this camera's frame, [a, b, c, d] with
    /// a unit normal pointing towards the camera (d > 0 when the camera is above it).
    pub fn plane_in_camera(&self, height: f64) -> [f64; 4] {
        let n = self.world_from_cam.transpose() * DVec3::Z;
        let p = self.to_camera(DVec3::new(self.position.x, self.position.y, height));
        [n.x, n.y, n.z, -n.dot(p)]
    }
}

/// What a ray found.
#[derive(Clone, Copy, Debug)]
pub struct RayHit {
    /// Camera z-depth (the ray parameter, since rays have z = 1).
    pub t: f64,
    pub label: u16,
    pub normal: DVec3,
    pub material: Material,
    pub point: DVec3,
    pub s: f64,
}

/// Per-frame binning of the scene's primitives into the camera's tiles.
pub struct Binned<'a> {
    scene: &'a Scene,
    cam: &'a PosedCamera,
    tiles: Vec<Vec<u32>>,
    t_max: f64,
}

impl<'a> Binned<'a> {
    /// Bin every primitive whose bounding sphere can be seen within `t_max` metres.
    pub fn new(scene: &'a Scene, cam: &'a PosedCamera, t_max: f64) -> Self {
        let mut tiles = vec![Vec::new(); cam.tiles_x * cam.tiles_y];
        let all = [f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY];
        // Ray-space rectangle of a camera-frame sphere; `None` when out of reach.
        let sphere_rect = |cc: DVec3, r: f64| -> Option<[f64; 4]> {
            if cc.z + r < 0.01 || cc.z - r > t_max {
                return None;
            }
            if cc.z - r < 0.02 {
                return Some(all);
            }
            let (z0, z1) = (cc.z - r, cc.z + r);
            let lo = |a: f64| ((a - r) / z0).min((a - r) / z1);
            let hi = |a: f64| ((a + r) / z0).max((a + r) / z1);
            Some([lo(cc.x), hi(cc.x), lo(cc.y), hi(cc.y)])
        };
        let rects: Vec<(u32, [f64; 4])> = scene
            .primitives
            .par_iter()
            .enumerate()
            .filter_map(|(k, prim)| {
                // A cone lies in the convex hull of the spheres at its two ends, so the
                // bounding box of their two rectangles is conservative and tight.
                let rect = match prim.shape {
                    Shape::Cone(c) => {
                        let r = c.r0.max(c.r1);
                        match (sphere_rect(cam.to_camera(c.p0), r), sphere_rect(cam.to_camera(c.p1), r)) {
                            (None, None) => None,
                            (Some(a), None) | (None, Some(a)) => {
                                // One end out of reach: fall back to the whole cone's sphere.
                                let (bc, br) = prim.bounds;
                                sphere_rect(cam.to_camera(bc), br).or(Some(a))
                            }
                            (Some(a), Some(b)) => {
                                Some([a[0].min(b[0]), a[1].max(b[1]), a[2].min(b[2]), a[3].max(b[3])])
                            }
                        }
                    }
                    Shape::Sphere(sp) => sphere_rect(cam.to_camera(sp.c), sp.r),
                    Shape::Disc(sp) => sphere_rect(cam.to_camera(sp.c), sp.r),
                };
                rect.map(|r| (k as u32, r))
            })
            .collect();
        tiles.par_iter_mut().zip(cam.tile_rect.par_iter()).for_each(|(t, tr)| {
            for &(k, rect) in &rects {
                if rect[0] <= tr[1] && rect[1] >= tr[0] && rect[2] <= tr[3] && rect[3] >= tr[2] {
                    t.push(k);
                }
            }
        });
        Binned {
            scene,
            cam,
            tiles,
            t_max,
        }
    }

    /// Cast pixel (u, v).
    #[inline]
    pub fn cast(&self, u: usize, v: usize) -> Option<RayHit> {
        let w = self.cam.calib.width as usize;
        let ray = self.cam.rays[v * w + u]?;
        let o = self.cam.position;
        let d = self.cam.world_from_cam * ray;
        let mut best: Option<RayHit> = bed_hit(self.scene, o, d, self.t_max);
        let mut t_best = best.map_or(self.t_max, |b| b.t);
        let dd = d.length_squared();
        let (inv_dd, inv_len) = (1.0 / dd, 1.0 / dd.sqrt());
        for &k in &self.tiles[(v / TILE) * self.cam.tiles_x + u / TILE] {
            let prim = &self.scene.primitives[k as usize];
            // Cheap rejection by the bounding sphere before the exact test.
            let (c, r) = prim.bounds;
            let w = c - o;
            let tc = w.dot(d) * inv_dd;
            if w.length_squared() - tc * tc * dd > r * r || (tc - r * inv_len) > t_best {
                continue;
            }
            if let Some(Hit { t, normal, s }) = prim.shape.intersect(o, d, 1e-3, t_best) {
                t_best = t;
                best = Some(RayHit {
                    t,
                    label: prim.label,
                    normal,
                    material: prim.material,
                    point: o + d * t,
                    s,
                });
            }
        }
        best
    }
}

/// Intersection with the bed z = h(x, y) by Newton's method from the ray's
/// crossing of the bed's reference height; `None` for rays that miss it.
#[inline]
fn bed_hit(scene: &Scene, o: DVec3, d: DVec3, t_max: f64) -> Option<RayHit> {
    if d.z >= -1e-9 {
        return None;
    }
    let bed = &scene.bed;
    let mut t = -o.z / d.z;
    if t <= 0.0 {
        return None;
    }
    // Safeguarded Newton: keep a bracket [lo, hi] with f(lo) > 0 > f(hi) once
    // found, and bisect whenever a Newton step leaves it (a bilinear bed has
    // kinks at cell edges where plain Newton can ping-pong).
    let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
    let mut found = None;
    for _ in 0..40 {
        let p = o + d * t;
        let (h, hx, hy) = bed.sample(p.x, p.y);
        let f = p.z - h;
        if f.abs() < 2e-5 {
            found = Some((t, hx, hy));
            break;
        }
        if f > 0.0 {
            lo = lo.max(t);
        } else {
            hi = hi.min(t);
        }
        let df = d.z - hx * d.x - hy * d.y;
        let newton = if df.abs() > 1e-12 { t - f / df } else { f64::NAN };
        t = if newton.is_finite() && newton > lo && newton < hi {
            newton
        } else if hi.is_finite() {
            0.5 * (lo + hi)
        } else {
            // No point below the bed seen yet: step further along the ray.
            lo + (lo.max(0.05)) * 0.5
        };
        if t > t_max * 2.0 {
            return None;
        }
    }
    let (t, hx, hy) = found?;
    let p = o + d * t;
    if !(t > 0.0 && t < t_max) {
        return None;
    }
    Some(RayHit {
        t,
        label: 1,
        normal: DVec3::new(-hx, -hy, 1.0).normalize(),
        material: scene.soil_material,
        point: p,
        s: 0.0,
    })
}

/// The clean (noise-free) depth render.
pub struct CleanDepth {
    /// Camera z-depth per pixel, metres; 0 = no return.
    pub z: Vec<f32>,
    pub label: Vec<u16>,
    /// Cosine of the incidence angle between ray and surface normal.
    pub cos_inc: Vec<f32>,
    pub albedo: Vec<f32>,
}

/// Render depth, labels, incidence and NIR albedo.
pub fn render_depth(binned: &Binned) -> CleanDepth {
    let cam = binned.cam;
    let (w, h) = (cam.calib.width as usize, cam.calib.height as usize);
    let mut z = vec![0f32; w * h];
    let mut label = vec![0u16; w * h];
    let mut cos_inc = vec![0f32; w * h];
    let mut albedo = vec![0f32; w * h];
    z.par_chunks_mut(w)
        .zip(label.par_chunks_mut(w))
        .zip(cos_inc.par_chunks_mut(w).zip(albedo.par_chunks_mut(w)))
        .enumerate()
        .for_each(|(v, ((zr, lr), (cr, ar)))| {
            for u in 0..w {
                if let Some(hit) = binned.cast(u, v) {
                    let d = cam.world_from_cam * cam.rays[v * w + u].unwrap_or(DVec3::Z);
                    zr[u] = hit.t as f32;
                    lr[u] = hit.label;
                    cr[u] = (hit.normal.dot(d).abs() / d.length()) as f32;
                    ar[u] = hit.material.nir_albedo() as f32;
                }
            }
        });
    CleanDepth {
        z,
        label,
        cos_inc,
        albedo,
    }
}
