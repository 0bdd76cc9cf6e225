//! The simulator's exact ray-cast primitives (truncated cones, spheres,
//! discs), in the World frame, metres: each returns the nearest hit along a
//! ray with its outward normal.

use glam::DVec3;

/// A truncated cone from `p0` (radius `r0`) to `p1` (radius `r1`), side surface only.
#[derive(Clone, Copy, Debug)]
pub struct Cone {
    pub p0: DVec3,
    pub p1: DVec3,
    pub r0: f64,
    pub r1: f64,
}

/// Ray hit: parameter t along the (unnormalised) ray, outward unit normal,
/// and the axial coordinate s in [0, 1] for texturing.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f64,
    pub normal: DVec3,
    pub s: f64,
}

impl Cone {
    /// Nearest intersection with t in (t_min, t_max).
    #[inline]
    pub fn intersect(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Option<Hit> {
        let axis = self.p1 - self.p0;
        let len = axis.length();
        if len <= 0.0 {
            return None;
        }
        let a = axis / len;
        let k = (self.r1 - self.r0) / len;
        let w = o - self.p0;
        let (wa, da) = (w.dot(a), d.dot(a));
        let wp = w - a * wa;
        let dp = d - a * da;
        let rw = self.r0 + k * wa;
        let qa = dp.dot(dp) - k * k * da * da;
        let qb = 2.0 * (wp.dot(dp) - k * da * rw);
        let qc = wp.dot(wp) - rw * rw;
        let roots = if qa.abs() < 1e-18 {
            if qb.abs() < 1e-18 {
                return None;
            }
            [-qc / qb, f64::INFINITY]
        } else {
            let disc = qb * qb - 4.0 * qa * qc;
            if disc < 0.0 {
                return None;
            }
            let sq = disc.sqrt();
            // Numerically stable pair of roots.
            let q = -0.5 * (qb + qb.signum() * sq);
            let (t1, t2) = if q != 0.0 { (q / qa, qc / q) } else { (0.0, 0.0) };
            if t1 < t2 {
                [t1, t2]
            } else {
                [t2, t1]
            }
        };
        for t in roots {
            if t <= t_min || t >= t_max || !t.is_finite() {
                continue;
            }
            let s = wa + t * da;
            let r = self.r0 + k * s;
            if s < 0.0 || s > len || r < 0.0 {
                continue;
            }
            let x = o + d * t;
            let radial = x - self.p0 - a * s;
            let rl = radial.length();
            if rl <= 0.0 {
                continue;
            }
            // Cone normal: radial direction tilted by the taper.
            let normal = (radial / rl - a * k).normalize();
            return Some(Hit { t, normal, s: s / len });
        }
        None
    }

    /// Distance from a point to the cone's axis segment and the radius there.
    pub fn axis_distance(&self, p: DVec3) -> (f64, f64) {
        let axis = self.p1 - self.p0;
        let len2 = axis.length_squared();
        let s = if len2 > 0.0 {
            ((p - self.p0).dot(axis) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = self.p0 + axis * s;
        ((p - q).length(), self.r0 + (self.r1 - self.r0) * s)
    }
}

/// A sphere (side of a clod or stone).
#[derive(Clone, Copy, Debug)]
pub struct Sphere {
    pub c: DVec3,
    pub r: f64,
}

impl Sphere {
    #[inline]
    pub fn intersect(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Option<Hit> {
        let w = o - self.c;
        let a = d.dot(d);
        let b = w.dot(d);
        let c = w.dot(w) - self.r * self.r;
        let disc = b * b - a * c;
        if disc < 0.0 {
            return None;
        }
        let sq = disc.sqrt();
        for t in [(-b - sq) / a, (-b + sq) / a] {
            if t > t_min && t < t_max {
                let n = (o + d * t - self.c) / self.r;
                return Some(Hit {
                    t,
                    normal: n,
                    s: n.z * 0.5 + 0.5,
                });
            }
        }
        None
    }
}

/// A flat disc (the cap of a cylinder).
#[derive(Clone, Copy, Debug)]
pub struct Disc {
    pub c: DVec3,
    /// Unit normal.
    pub n: DVec3,
    pub r: f64,
}

impl Disc {
    #[inline]
    pub fn intersect(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Option<Hit> {
        let dn = d.dot(self.n);
        if dn.abs() < 1e-15 {
            return None;
        }
        let t = (self.c - o).dot(self.n) / dn;
        if t <= t_min || t >= t_max || (o + d * t - self.c).length_squared() > self.r * self.r {
            return None;
        }
        Some(Hit {
            t,
            normal: if dn < 0.0 { self.n } else { -self.n },
            s: 1.0,
        })
    }
}

/// One exact primitive of an object.
#[derive(Clone, Copy, Debug)]
pub enum Shape {
    Cone(Cone),
    Sphere(Sphere),
    Disc(Disc),
}

impl Shape {
    #[inline]
    pub fn intersect(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Option<Hit> {
        match self {
            Shape::Cone(c) => c.intersect(o, d, t_min, t_max),
            Shape::Sphere(s) => s.intersect(o, d, t_min, t_max),
            Shape::Disc(s) => s.intersect(o, d, t_min, t_max),
        }
    }

    /// A sphere enclosing the primitive (centre, radius).
    pub fn bounds(&self) -> (DVec3, f64) {
        match self {
            Shape::Cone(c) => {
                let m = (c.p0 + c.p1) * 0.5;
                (m, (c.p1 - c.p0).length() * 0.5 + c.r0.max(c.r1))
            }
            Shape::Sphere(s) => (s.c, s.r),
            Shape::Disc(s) => (s.c, s.r),
        }
    }
}
