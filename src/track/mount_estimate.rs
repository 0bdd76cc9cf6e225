//! The camera's tilt and height above the soil, tracked from the soil plane
//! every frame fits (thesis section 3.3) rather than taken from the
//! configured mount alone: a mount measured by hand is off by some tenths
//! of a degree and some millimetres, and a tilt error of 1° moves a base
//! point about 2 cm at 1.3 m. The plane n·p + d = 0 (camera frame, |n| = 1,
//! d > 0 on the camera's side) gives the height d and, for a camera
//! pitched down by t along the row (`sim::render::mount_rotation`), the
//! soil's normal n = (0, −cos t, −sin t). Each frame's pair moves the
//! estimate by `mount_smoothing` of the difference (bumps and furrows
//! average out over frames); a pair farther than the gate from the
//! configured mount is not soil the camera stands over, and is refused.

/// The tracked mount.
#[derive(Clone, Debug, PartialEq)]
pub struct MountEstimate {
    /// The configured tilt (degrees) and height (metres).
    configured: (f64, f64),
    pub tilt_deg: f64,
    pub height: f64,
    /// Planes taken and refused (outside the gate).
    pub updates: u64,
    pub refused: u64,
}

/// How the estimate follows the planes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MountTracking {
    /// Weight of a frame's plane, 0 (the configured mount, the thesis) to 1.
    pub smoothing: f64,
    /// Planes whose tilt or height is farther than these from the configured mount are refused.
    pub gate_deg: f64,
    pub gate_m: f64,
}

impl MountEstimate {
    /// From the configured tilt (degrees) and height (metres).
    pub fn new(tilt_deg: f64, height: f64) -> Self {
        MountEstimate {
            configured: (tilt_deg, height),
            tilt_deg,
            height,
            updates: 0,
            refused: 0,
        }
    }

    /// The tilt (degrees) and height (metres) the plane `[a, b, c, d]`
    /// (camera frame) puts the camera at; `None` for a degenerate plane.
    pub fn of_plane(plane: [f64; 4]) -> Option<(f64, f64)> {
        let [a, b, c, d] = plane;
        let norm = (a * a + b * b + c * c).sqrt();
        if !(norm > 1e-12) || !d.is_finite() {
            return None;
        }
        // Orient the normal towards the camera (the origin).
        let s = if d >= 0.0 { 1.0 / norm } else { -1.0 / norm };
        let (ny, nz, height) = (b * s, c * s, d * s);
        Some(((-nz).atan2(-ny).to_degrees(), height))
    }

    /// Take a frame's plane (none: no change).
    pub fn update(&mut self, cfg: &MountTracking, plane: Option<[f64; 4]>) {
        if cfg.smoothing <= 0.0 {
            return;
        }
        let Some((tilt, height)) = plane.and_then(Self::of_plane) else {
            return;
        };
        if !((tilt - self.configured.0).abs() <= cfg.gate_deg && (height - self.configured.1).abs() <= cfg.gate_m) {
            self.refused += 1;
            return;
        }
        self.updates += 1;
        // The first planes weigh more, so the estimate leaves the configured
        // mount within a few frames rather than 1 / smoothing of them.
        let w = cfg.smoothing.max(1.0 / self.updates as f64);
        self.tilt_deg += w * (tilt - self.tilt_deg);
        self.height += w * (height - self.height);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    /// The soil z = 0 in the camera frame of a camera at height `h`, tilted `t`.
    fn soil_plane(t: f64, h: f64, flip: bool) -> [f64; 4] {
        let r = crate::sim::render::mount_rotation(t);
        // World up in the camera frame; the camera at world (0, 0, h).
        let n = r.transpose() * DVec3::Z;
        // A point p (camera) is at world z = (r p).z + h = n·p + h.
        let p = [n.x, n.y, n.z, h];
        if flip {
            p.map(|v| -2.0 * v)
        } else {
            p
        }
    }

    fn configured() -> MountEstimate {
        MountEstimate::new(45.0, 0.95)
    }

    const TRACK: MountTracking = MountTracking {
        smoothing: 0.1,
        gate_deg: 2.0,
        gate_m: 0.05,
    };

    #[test]
    fn the_plane_gives_the_tilt_and_height_either_way_round() {
        for (t, h) in [(45.0, 0.95), (30.0, 1.2), (62.5, 0.8)] {
            for flip in [false, true] {
                let (tilt, height) = MountEstimate::of_plane(soil_plane(t, h, flip)).unwrap();
                assert!((tilt - t).abs() < 1e-9 && (height - h).abs() < 1e-12, "{tilt} {height}");
            }
        }
        assert!(MountEstimate::of_plane([0.0, 0.0, 0.0, 1.0]).is_none());
    }

    #[test]
    fn the_estimate_converges_and_refuses_what_is_outside_the_gate() {
        let mut e = configured();
        // The true mount is 0.4° steeper and 8 mm lower than configured.
        for _ in 0..200 {
            e.update(&TRACK, Some(soil_plane(45.4, 0.942, false)));
        }
        assert!(
            (e.tilt_deg - 45.4).abs() < 1e-6 && (e.height - 0.942).abs() < 1e-6,
            "{e:?}"
        );
        assert_eq!((e.updates, e.refused), (200, 0));
        // A plane 2.1° or 5.1 cm off the configured mount is not the soil under the camera.
        let before = e.clone();
        e.update(&TRACK, Some(soil_plane(47.1, 0.95, false)));
        e.update(&TRACK, Some(soil_plane(45.0, 0.95 + 0.051, false)));
        e.update(&TRACK, None);
        assert_eq!((e.tilt_deg, e.height, e.refused), (before.tilt_deg, before.height, 2));
        // Just inside the gate is taken.
        e.update(&TRACK, Some(soil_plane(46.9, 0.95 - 0.049, false)));
        assert_eq!(e.updates, 201);
    }

    #[test]
    fn a_steady_estimate_moves_by_the_smoothing_weight() {
        let mut e = configured();
        for _ in 0..20 {
            e.update(&TRACK, Some(soil_plane(45.0, 0.95, false)));
        }
        e.update(&TRACK, Some(soil_plane(46.0, 0.95, false)));
        assert!((e.tilt_deg - 45.1).abs() < 1e-9, "{}", e.tilt_deg);
    }

    #[test]
    fn no_smoothing_keeps_the_configured_mount() {
        let mut e = configured();
        let off = MountTracking {
            smoothing: 0.0,
            ..TRACK
        };
        e.update(&off, Some(soil_plane(45.4, 0.942, false)));
        assert_eq!(e, configured());
    }
}
