//! Coordinate frames as types (thesis section 4.3.4, Figure 4.13): World,
//! BaseLink, RailSetPoint, CameraMount, DepthCamera, RgbCamera. A
//! [`Point<F>`] lives in frame F; points and vectors of one frame add and
//! subtract, and the only way from one frame to another is a
//! [`Transform<From, To>`]:
//!
//! ```compile_fail
//! use asparagus_vision::track::coords::*;
//! let a = Point::<World>::new(1.0, 0.0, 0.0);
//! let b = Point::<DepthCamera>::new(0.0, 1.0, 0.0);
//! let _ = a - b; // different frames: does not compile
//! ```
//!
//! The hand-eye calibration A_HE (eqs. 4.11-4.14): the rigid transform from
//! the camera mount to the base link, p_base = A_HE p_cam with A_HE = [R_HE
//! T_HE; 0 1] (eq. 4.12, R_HE the rotation of eq. 4.13), fitted by least
//! squares to corresponding points (the thesis used ten dowel tops, eq. 4.14
//! giving each base-link point from the encoders and the rail position).
//! The fit is Horn's closed form (unit quaternion, the largest eigenvector
//! of a symmetric 4x4 matrix), exact for exact pairs.

use std::marker::PhantomData;
use std::ops::{Add, Mul, Sub};

use glam::{DMat3, DQuat, DVec3};

use crate::error::{Error, Result};

macro_rules! frames {
    ($($(#[$m:meta])* $name:ident),*) => {$(
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub struct $name;
    )*};
}
frames!(
    /// The ground and the row, fixed.
    World,
    /// The robot's origin at the end-effector's home.
    BaseLink,
    /// The desired end-effector pose.
    RailSetPoint,
    /// The mount both cameras sit on.
    CameraMount,
    /// The depth camera's optical frame.
    DepthCamera,
    /// The RGB camera's optical frame.
    RgbCamera
);

/// A point in frame F, metres.
#[derive(Debug, PartialEq)]
pub struct Point<F> {
    pub v: DVec3,
    frame: PhantomData<F>,
}

/// A displacement in frame F, metres.
#[derive(Debug, PartialEq)]
pub struct Vector<F> {
    pub v: DVec3,
    frame: PhantomData<F>,
}

// Copy whatever the frame marker is (derive would ask the marker to be Copy).
impl<F> Clone for Point<F> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<F> Copy for Point<F> {}
impl<F> Clone for Vector<F> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<F> Copy for Vector<F> {}
impl<A, B> Clone for Transform<A, B> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<A, B> Copy for Transform<A, B> {}

impl<F> Point<F> {
    pub fn new(x: f64, y: f64, z: f64) -> Self {
        Self::from(DVec3::new(x, y, z))
    }
    pub fn from(v: DVec3) -> Self {
        Point { v, frame: PhantomData }
    }
    pub fn distance(self, o: Point<F>) -> f64 {
        self.v.distance(o.v)
    }
}

impl<F> Vector<F> {
    pub fn from(v: DVec3) -> Self {
        Vector { v, frame: PhantomData }
    }
}

impl<F> Sub for Point<F> {
    type Output = Vector<F>;
    fn sub(self, o: Self) -> Vector<F> {
        Vector::from(self.v - o.v)
    }
}

impl<F> Add<Vector<F>> for Point<F> {
    type Output = Point<F>;
    fn add(self, o: Vector<F>) -> Point<F> {
        Point::from(self.v + o.v)
    }
}

/// A rigid transform taking points of `From` into `To`: p_to = R p_from + T.
#[derive(Debug, PartialEq)]
pub struct Transform<From, To> {
    pub rotation: DMat3,
    pub translation: DVec3,
    frames: PhantomData<(From, To)>,
}

impl<A, B> Transform<A, B> {
    pub fn new(rotation: DMat3, translation: DVec3) -> Self {
        Transform {
            rotation,
            translation,
            frames: PhantomData,
        }
    }

    /// The rotation of eq. 4.13, R = R_x(θ) R_y(β) R_z(γ), and a translation.
    pub fn from_angles(theta: f64, beta: f64, gamma: f64, translation: DVec3) -> Self {
        Self::new(
            DMat3::from_rotation_x(theta) * DMat3::from_rotation_y(beta) * DMat3::from_rotation_z(gamma),
            translation,
        )
    }

    pub fn inverse(&self) -> Transform<B, A> {
        let rt = self.rotation.transpose();
        Transform::new(rt, -(rt * self.translation))
    }

    /// A then B→C.
    pub fn then<C>(&self, next: &Transform<B, C>) -> Transform<A, C> {
        Transform::new(
            next.rotation * self.rotation,
            next.rotation * self.translation + next.translation,
        )
    }
}

impl<A, B> Mul<Point<A>> for Transform<A, B> {
    type Output = Point<B>;
    fn mul(self, p: Point<A>) -> Point<B> {
        Point::from(self.rotation * p.v + self.translation)
    }
}

impl<A, B> Mul<Vector<A>> for Transform<A, B> {
    type Output = Vector<B>;
    fn mul(self, p: Vector<A>) -> Vector<B> {
        Vector::from(self.rotation * p.v)
    }
}

/// Eigenvector of the largest eigenvalue of a symmetric 4x4 matrix.
fn largest_eigenvector(a: [[f64; 4]; 4]) -> [f64; 4] {
    crate::cpu::plane_fit::sym_eigen(a).1[3]
}

/// The least-squares rigid transform mapping `from[i]` onto `to[i]`
/// (at least three pairs, not all on one line).
pub fn fit_rigid<A, B>(from: &[Point<A>], to: &[Point<B>]) -> Result<Transform<A, B>> {
    if from.len() != to.len() || from.len() < 3 {
        return Err(Error::Config(format!(
            "hand-eye fit needs at least 3 point pairs, got {} and {}",
            from.len(),
            to.len()
        )));
    }
    if from.iter().any(|p| !p.v.is_finite()) || to.iter().any(|p| !p.v.is_finite()) {
        return Err(Error::Config("hand-eye fit: a point is not finite".into()));
    }
    let n = from.len() as f64;
    let ca = from.iter().map(|p| p.v).sum::<DVec3>() / n;
    let cb = to.iter().map(|p| p.v).sum::<DVec3>() / n;
    // Cross-covariance S = Σ (a - ca)(b - cb)^T.
    let mut s = [[0.0; 3]; 3];
    let mut spread = 0.0;
    for (a, b) in from.iter().zip(to) {
        let (a, b) = (a.v - ca, b.v - cb);
        spread += a.length_squared();
        for i in 0..3 {
            for j in 0..3 {
                s[i][j] += a[i] * b[j];
            }
        }
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
    let nm = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let q = largest_eigenvector(nm);
    let rot = DMat3::from_quat(DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize());
    let mut pts: Vec<DVec3> = from.iter().map(|p| p.v - ca).collect();
    pts.retain(|p| p.length() > 1e-9);
    // Collinear sets leave the rotation about their line free.
    let collinear = pts
        .windows(2)
        .all(|w| w[0].cross(w[1]).length() < 1e-9 * (1.0 + spread));
    if collinear {
        return Err(Error::Config(
            "hand-eye fit: the points lie on one line; the rotation is not determined".into(),
        ));
    }
    Ok(Transform::new(rot, cb - rot * ca))
}

/// Root-mean-square residual of `t` on the pairs, metres.
pub fn rms<A, B>(t: &Transform<A, B>, from: &[Point<A>], to: &[Point<B>]) -> f64 {
    let s: f64 = from.iter().zip(to).map(|(a, b)| (*t * *a).distance(*b).powi(2)).sum();
    (s / from.len().max(1) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transforms_compose_and_invert() {
        let a: Transform<DepthCamera, CameraMount> = Transform::from_angles(0.3, -0.2, 1.1, DVec3::new(0.1, 0.2, 0.3));
        let b: Transform<CameraMount, BaseLink> = Transform::from_angles(0.0, 0.0, 0.5, DVec3::new(1.2, 0.0, 0.9));
        let p = Point::<DepthCamera>::new(0.4, -0.1, 1.5);
        let q = b * (a * p);
        assert!((a.then(&b) * p).distance(q) < 1e-12);
        assert!((a.inverse() * (a * p)).distance(p) < 1e-12);
        let d = Point::<DepthCamera>::new(0.0, 0.0, 1.0) - p;
        assert!(((a * p) + a * d).distance(a * Point::new(0.0, 0.0, 1.0)) < 1e-12);
    }

    #[test]
    fn hand_eye_fit_recovers_the_transform() {
        let truth: Transform<CameraMount, BaseLink> =
            Transform::from_angles(0.785, 0.05, -0.1, DVec3::new(1.2, -0.05, 0.95));
        // Ten dowel tops of varying heights, as the thesis used.
        let cam: Vec<Point<CameraMount>> = (0..10)
            .map(|k| {
                let k = k as f64;
                Point::new(0.1 * (k % 3.0) - 0.1, 0.05 * k - 0.2, 1.0 + 0.07 * (k % 4.0))
            })
            .collect();
        let base: Vec<Point<BaseLink>> = cam.iter().map(|&p| truth * p).collect();
        let fit = fit_rigid(&cam, &base).unwrap();
        assert!(rms(&fit, &cam, &base) < 1e-9);
        assert!((fit.translation - truth.translation).length() < 1e-9);
        // With 2 mm of noise per coordinate the residual stays near the noise.
        let noisy: Vec<Point<BaseLink>> = base
            .iter()
            .enumerate()
            .map(|(i, p)| {
                Point::from(
                    p.v + 0.002 * DVec3::new((i as f64 * 1.7).sin(), (i as f64 * 2.3).cos(), (i as f64 * 0.7).sin()),
                )
            })
            .collect();
        let f2 = fit_rigid(&cam, &noisy).unwrap();
        assert!(rms(&f2, &cam, &noisy) < 0.003);
        assert!(fit_rigid(&cam[..2], &base[..2]).is_err());
        let line: Vec<Point<CameraMount>> = (0..5).map(|k| Point::new(k as f64, 0.0, 0.0)).collect();
        let lb: Vec<Point<BaseLink>> = line.iter().map(|&p| truth * p).collect();
        assert!(fit_rigid(&line, &lb).is_err());
    }
}
