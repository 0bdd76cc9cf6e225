//! CPU twin of `shaders/mhm_select.wgsl`: MHM's l_max (the largest group,
//! thesis eq. 3.8) and its members' moments about l_max's sample, as the GPU
//! frame computes them before plane_solve's `solve` — f32 partials of 256
//! samples each. The CPU backend itself fits the members in f64
//! (`soil::mhm_finish`).
//!
//! Argument order = binding order: (params, normals, samples, counts, best,
//! plane, state, partials).

use glam::Vec4;

use crate::cpu::mhm_group::{is_member, select};
use crate::layout::{Hypothesis, MhmParams, Moments, PlaneState, NO_PLANE};

const WG: usize = 256;

/// `select_main`: ([l_max or u32::MAX, its group size], plane[0], state).
/// plane[0] (the solve's origin, l_max's sample) is `None` without an l_max:
/// the shader leaves the buffer as it was.
pub fn start(normals: &[Vec4], samples: &[Vec4], counts: &[u32]) -> ([u32; 2], Option<Hypothesis>, PlaneState) {
    let best = select(counts);
    let size = best.map_or(0, |b| counts[b as usize]);
    let state = PlaneState {
        plane: NO_PLANE,
        has_plane: 0,
        running: best.is_some() as u32,
        inliers: 0,
        hypothesis_inliers: size,
    };
    let origin = best.map(|b| {
        let (n, s) = (normals[b as usize], samples[b as usize]);
        Hypothesis {
            n: [n.x, n.y, n.z],
            valid: 1,
            p0: [s.x, s.y, s.z],
            ..Default::default()
        }
    });
    ([best.unwrap_or(u32::MAX), size], origin, state)
}

/// `moments`: one [`Moments`] per 256 samples, the offsets of l_max's members
/// from its sample (all zero without an l_max).
pub fn moments(params: &MhmParams, normals: &[Vec4], samples: &[Vec4], best: u32, partials: &mut Vec<Moments>) {
    partials.clear();
    let n = params.n_samples() as usize;
    for start in (0..n).step_by(WG) {
        let mut m = Moments::default();
        if best != u32::MAX {
            let (nc, sc) = (normals[best as usize], samples[best as usize]);
            for i in start..(start + WG).min(n) {
                let sm = samples[i];
                if is_member(params, nc, sc, normals[i], sm) {
                    m.count += 1;
                    m.add_offset([sm.x - sc.x, sm.y - sc.y, sm.z - sc.z]);
                }
            }
        }
        partials.push(m);
    }
}
