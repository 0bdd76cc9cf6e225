//! plane_filter: GPU (lavapipe in CI) against the CPU twin. Tolerance:
//! identical lists (points and pixel indices, in pixel order), except points
//! within 1e-6 m of the band's edges, which the test counts and which must
//! explain every difference.

use asparagus_vision::cpu;
use asparagus_vision::gpu::kernel::{storage_init, submit_and_read};
use asparagus_vision::gpu::plane_filter::PlaneFilter;
use asparagus_vision::layout::PlaneFilterParams;
use glam::Vec4;

use crate::common::{gpu, Rng};

fn gpu_filter(k: &PlaneFilter, params: &PlaneFilterParams, pts: &[Vec4]) -> (Vec<Vec4>, Vec<u32>) {
    let ctx = gpu();
    let input = storage_init(ctx, "in", pts);
    let b = k.buffers(ctx, params, &input);
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    k.dispatch(&mut enc, &b).unwrap();
    let t = submit_and_read::<u32>(ctx, enc, &b.total, 4).unwrap();
    let n = t[0] as usize;
    assert_eq!(
        &t[1..],
        &[(t[0].div_ceil(256)).max(1), 1, 1],
        "indirect dispatch arguments"
    );
    let enc = ctx.device.create_command_encoder(&Default::default());
    let p = submit_and_read::<Vec4>(ctx, enc, &b.out_points, n).unwrap();
    let enc = ctx.device.create_command_encoder(&Default::default());
    let i = submit_and_read::<u32>(ctx, enc, &b.out_index, n).unwrap();
    (p, i)
}

fn near_band_edge(params: &PlaneFilterParams, p: Vec4) -> bool {
    let q = params.plane;
    let s = (q[0] * p.x + q[1] * p.y + q[2] * p.z + q[3]) as f64;
    (s + params.below as f64).abs() < 1e-6 || (s - params.above as f64).abs() < 1e-6
}

#[test]
fn gpu_compaction_matches_cpu() {
    let k = PlaneFilter::new(gpu()).unwrap();
    let mut rng = Rng::new(77);
    let sizes = [1usize, 255, 256, 257, 1000, 70_001, 217_088];
    for (case, &n) in sizes.iter().cycle().take(21).enumerate() {
        let invalid_rate = [0.0, 0.3, 1.0][case % 3];
        let pts: Vec<Vec4> = (0..n)
            .map(|_| {
                if rng.range(0.0, 1.0) < invalid_rate {
                    Vec4::ZERO
                } else {
                    Vec4::new(
                        rng.range(-1.0, 1.0) as f32,
                        rng.range(-1.0, 1.0) as f32,
                        rng.range(0.5, 2.0) as f32,
                        1.0,
                    )
                }
            })
            .collect();
        let nrm = glam::Vec3::new(rng.range(-0.3, 0.3) as f32, rng.range(-1.0, -0.5) as f32, -0.7).normalize();
        let params = PlaneFilterParams {
            plane: [nrm.x, nrm.y, nrm.z, 1.0],
            below: 0.05,
            above: rng.range(0.01, 0.3) as f32,
            mode: (case % 2) as u32,
            n_points: n as u32,
        };
        let (cp, ci) = {
            let (mut p, mut i) = (Vec::new(), Vec::new());
            cpu::plane_filter::plane_filter(&params, &pts, &mut p, &mut i);
            (p, i)
        };
        let (gp, gi) = gpu_filter(&k, &params, &pts);
        if gi != ci {
            // Every index in one list and not the other must be a point at the band's edge.
            let (a, b): (std::collections::BTreeSet<u32>, std::collections::BTreeSet<u32>) =
                (gi.iter().copied().collect(), ci.iter().copied().collect());
            let diff: Vec<u32> = a.symmetric_difference(&b).copied().collect();
            let near = diff
                .iter()
                .filter(|&&i| near_band_edge(&params, pts[i as usize]))
                .count();
            assert_eq!(
                near,
                diff.len(),
                "case {case}: {} differences, {near} at the band edge",
                diff.len()
            );
        } else {
            assert_eq!(gp, cp, "case {case}");
        }
        if invalid_rate == 1.0 {
            assert!(ci.is_empty());
        }
        assert!(ci.windows(2).all(|w| w[0] < w[1]), "pixel order");
    }
}
