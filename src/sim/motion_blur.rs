//! What each depth pixel saw at the start of the sensor's integration while
//! the camera moved: the input of `tof::apply`'s motion blur. A ToF camera
//! integrates its phase images over a span; a pixel whose surface changes
//! within it (a spear's edge sweeping past) returns a mix of the two depths,
//! as a flying pixel does (thesis Figure 3.7, and the motion errors its
//! section 3.2 lists).
//!
//! The start view is approximated from the end view by the flow each pixel's
//! own point has: pixel i at the start saw what pixel i − flow(i) sees at the
//! end (exact where the depth is locally constant, which is all a smear needs).

use glam::DVec3;
use rayon::prelude::*;

use super::render::{CleanDepth, PosedCamera};

/// Clean z-depth each pixel of `clean` (rendered from `cam`) saw when the
/// camera was `travel` (World, metres) behind where it is now; 0 where
/// nothing or no pixel maps.
pub fn start_depth(clean: &CleanDepth, cam: &PosedCamera, travel: DVec3) -> Vec<f32> {
    let (w, h) = (cam.calib.width as usize, cam.calib.height as usize);
    // A camera-frame point p now was at p + d in the camera frame at the start.
    let d = cam.world_from_cam.transpose() * travel;
    let mut out = vec![0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        for (u, o) in row.iter_mut().enumerate() {
            let i = v * w + u;
            let z = clean.z[i] as f64;
            let Some(ray) = cam.ray(i).filter(|_| z > 0.0) else {
                continue;
            };
            let Some((us, vs)) = cam.project(ray * z + d) else {
                continue;
            };
            // The flow of pixel i's point, reversed.
            let (ub, vb) = (2.0 * u as f64 - us, 2.0 * v as f64 - vs);
            let (ub, vb) = (ub.round(), vb.round());
            if !(ub >= 0.0 && vb >= 0.0 && ub < w as f64 && vb < h as f64) {
                continue;
            }
            let zb = clean.z[vb as usize * w + ub as usize] as f64;
            if zb > 0.0 {
                *o = (zb + d.z) as f32;
            }
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::render::mount_rotation;

    fn camera() -> PosedCamera {
        PosedCamera::new(
            crate::sim::kinect_v2(),
            mount_rotation(45.0),
            DVec3::new(0.0, 0.0, 0.95),
        )
    }

    /// A step in depth: columns left of `edge` at `near`, the rest at `far`.
    fn step(cam: &PosedCamera, edge: usize, near: f32, far: f32) -> CleanDepth {
        let (w, h) = (cam.calib.width as usize, cam.calib.height as usize);
        let z = (0..w * h).map(|i| if i % w < edge { near } else { far }).collect();
        CleanDepth {
            z,
            label: vec![1; w * h],
            cos_inc: vec![1.0; w * h],
            albedo: vec![0.5; w * h],
        }
    }

    #[test]
    fn no_travel_sees_the_same_depth() {
        let cam = camera();
        let c = step(&cam, 200, 1.0, 1.5);
        let s = start_depth(&c, &cam, DVec3::ZERO);
        let w = cam.calib.width as usize;
        for i in [0, 199, 200, 201, 212 * w + 100, 212 * w + 300] {
            assert!((s[i] - c.z[i]).abs() < 1e-6, "pixel {i}: {} against {}", s[i], c.z[i]);
        }
    }

    #[test]
    fn sideways_travel_moves_the_edge_by_its_flow() {
        // At the start the camera was 2 cm to its own left, so the scene sat
        // f · 0.02 / z px further right: the pixels just right of the edge
        // (the far side now) saw the near side then.
        let cam = camera();
        let c = step(&cam, 200, 1.0, 1.5);
        let travel = cam.world_from_cam * DVec3::new(0.02, 0.0, 0.0);
        let s = start_depth(&c, &cam, travel);
        let w = cam.calib.width as usize;
        let row = 212 * w;
        let flow_far = cam.calib.fx * 0.02 / 1.5;
        assert!(flow_far > 3.0, "flow {flow_far}");
        for u in [190, 199, 200, 200 + flow_far as usize - 1] {
            assert!((s[row + u] - 1.0).abs() < 1e-3, "pixel {u}: {}", s[row + u]);
        }
        for u in [200 + flow_far as usize + 2, 230] {
            assert!((s[row + u] - 1.5).abs() < 1e-3, "pixel {u}: {}", s[row + u]);
        }
    }

    #[test]
    fn travel_along_the_axis_changes_depth_by_it() {
        // Moving 1 cm back along the optical axis: every point is 1 cm farther.
        let cam = camera();
        let c = step(&cam, 0, 1.2, 1.2);
        let travel = cam.world_from_cam * DVec3::new(0.0, 0.0, 0.01);
        let s = start_depth(&c, &cam, travel);
        let w = cam.calib.width as usize;
        let centre = 212 * w + 256;
        assert!((s[centre] - 1.21).abs() < 1e-5, "{}", s[centre]);
    }
}
