//! CPU twin of `shaders/mhm_group.wgsl`: MHM's grouping (thesis eqs. 3.7-3.8).
//!
//! For every sample ξ with a normal, its group L_ξ is the set of samples ‡
//! whose normals are parallel to n_ξ within ψ1 (n_ξ·n_‡ ≥ ψ1 |n_ξ||n_‡|,
//! tested squared with a positive dot) and which lie on ξ's plane within ψ2
//! (|(s_‡ − s_ξ)·n_ξ| ≤ ψ2 |n_ξ|, tested squared). The largest group is
//! l_max (ties to the lowest ξ); its members' least-squares plane is the
//! soil plane (section 3.3.4).
//!
//! Argument order = binding order: (params, normals, samples, counts).

use glam::Vec4;
use rayon::prelude::*;

use crate::layout::MhmParams;

/// Is sample `m` a member of candidate `c`'s group?
#[inline]
pub fn is_member(params: &MhmParams, nc: Vec4, sc: Vec4, nm: Vec4, sm: Vec4) -> bool {
    if nc.w <= 0.0 || nm.w <= 0.0 {
        return false;
    }
    let dot = nc.x * nm.x + nc.y * nm.y + nc.z * nm.z;
    let ncc = nc.x * nc.x + nc.y * nc.y + nc.z * nc.z;
    let nmm = nm.x * nm.x + nm.y * nm.y + nm.z * nm.z;
    if !(dot > 0.0 && dot * dot >= params.psi1 * params.psi1 * ncc * nmm) {
        return false;
    }
    let e = nc.x * (sm.x - sc.x) + nc.y * (sm.y - sc.y) + nc.z * (sm.z - sc.z);
    e * e <= params.psi2 * params.psi2 * ncc
}

/// Group sizes of every candidate (0 for samples without a normal): the
/// same tests as [`is_member`], over structure-of-arrays copies so the inner
/// loop vectorises.
pub fn mhm_group(params: &MhmParams, normals: &[Vec4], samples: &[Vec4], counts: &mut [u32]) {
    let col = |f: fn(&Vec4) -> f32, v: &[Vec4]| v.iter().map(f).collect::<Vec<f32>>();
    let (nx, ny, nz, nw) = (
        col(|v| v.x, normals),
        col(|v| v.y, normals),
        col(|v| v.z, normals),
        col(|v| v.w, normals),
    );
    let nn: Vec<f32> = normals.iter().map(|n| n.x * n.x + n.y * n.y + n.z * n.z).collect();
    let (sx, sy, sz) = (col(|v| v.x, samples), col(|v| v.y, samples), col(|v| v.z, samples));
    let (p1, p2) = (params.psi1 * params.psi1, params.psi2 * params.psi2);
    counts.par_iter_mut().enumerate().for_each(|(c, out)| {
        let nc = normals[c];
        if nc.w <= 0.0 {
            *out = 0;
            return;
        }
        let sc = samples[c];
        let ncc = nn[c];
        let (k1, k2) = (p1 * ncc, p2 * ncc);
        let mut k = 0u32;
        for m in 0..nx.len() {
            let dp = nc.x * nx[m] + nc.y * ny[m] + nc.z * nz[m];
            let e = nc.x * (sx[m] - sc.x) + nc.y * (sy[m] - sc.y) + nc.z * (sz[m] - sc.z);
            let parallel = (dp > 0.0) & (dp * dp >= k1 * nn[m]);
            k += (parallel & (e * e <= k2) & (nw[m] > 0.0)) as u32;
        }
        *out = k;
    });
}

/// l_max: the largest group, ties to the lowest index; `None` when no group has 3 members.
pub fn select(counts: &[u32]) -> Option<u32> {
    let mut best: Option<u32> = None;
    for (i, &c) in counts.iter().enumerate() {
        if c >= 3 && best.is_none_or(|b| c > counts[b as usize]) {
            best = Some(i as u32);
        }
    }
    best
}

/// Indices of the members of candidate `c`'s group.
pub fn members(params: &MhmParams, normals: &[Vec4], samples: &[Vec4], c: u32) -> Vec<u32> {
    let (nc, sc) = (normals[c as usize], samples[c as usize]);
    (0..normals.len() as u32)
        .filter(|&m| is_member(params, nc, sc, normals[m as usize], samples[m as usize]))
        .collect()
}
