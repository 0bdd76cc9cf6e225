//! plane_fit: the GPU's partial moments against the CPU twin's, and the
//! solved planes, on every point and on every stride-th (MHM's subsample).
//! Tolerance: inlier counts identical (or explained by points
//! within 1e-6 m of the threshold); f32 sums within 1e-4 relative; planes
//! from the partials within 1e-5 of the CPU backend's f64 reduction.

use asparagus_vision::cpu::plane_fit::{inlier_moments, plane_fit, MomentSums};
use asparagus_vision::gpu::kernel::{storage, storage_init, submit_and_read, uniform};
use asparagus_vision::gpu::plane_fit::PlaneFit;
use asparagus_vision::layout::{Hypothesis, Moments, PlaneFitParams};
use glam::Vec4;

use crate::common::{gpu, Rng};

#[test]
fn gpu_moments_match_cpu() {
    let ctx = gpu();
    let k = PlaneFit::new(ctx).unwrap();
    let mut rng = Rng::new(31);
    let cases = [
        (1usize, 0u32),
        (255, 0),
        (257, 1),
        (5000, 0),
        (100_000, 0),
        (100_000, 6),
        (5000, 7),
    ];
    for (case, (all, stride)) in cases.into_iter().enumerate() {
        // Points near the plane z = 1 + 0.2 x - 0.1 y, plus outliers.
        let cloud: Vec<Vec4> = (0..all)
            .map(|_| {
                let (x, y) = (rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
                let z = 1.0 + 0.2 * x - 0.1 * y
                    + if rng.range(0.0, 1.0) < 0.2 {
                        rng.range(0.05, 0.5)
                    } else {
                        rng.range(-0.008, 0.008)
                    };
                Vec4::new(x as f32, y as f32, z as f32, 1.0)
            })
            .collect();
        // The points the kernel reads: every stride-th of the cloud.
        let pts: Vec<Vec4> = cloud.iter().step_by(stride.max(1) as usize).copied().collect();
        let n = pts.len();
        let nrm = glam::DVec3::new(0.2, -0.1, -1.0).normalize();
        let plane = [nrm.x as f32, nrm.y as f32, nrm.z as f32, (-nrm.z) as f32];
        let h = Hypothesis::from_plane(plane, 0.01);
        let pbuf = uniform(
            ctx,
            "p",
            &PlaneFitParams {
                n_points: n as u32,
                stride,
                ..Default::default()
            },
        );
        let hbuf = storage_init(ctx, "h", &[h]);
        let points = storage_init(ctx, "pts", &cloud);
        let parts_n = n.div_ceil(256);
        let parts = storage(ctx, "parts", parts_n as u64 * 48);
        let bg = k.kernel.bind_group(ctx, &[&pbuf, &hbuf, &points, &parts]);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        k.dispatch(&mut enc, &bg, n as u32).unwrap();
        let g: Vec<Moments> = submit_and_read(ctx, enc, &parts, parts_n).unwrap();
        let mut c = Vec::new();
        plane_fit(&h, &pts, &mut c);
        assert_eq!(g.len(), c.len());
        for (i, (a, b)) in g.iter().zip(&c).enumerate() {
            assert_eq!(a.count, b.count, "case {case} partial {i}");
            for (x, y) in [(a.sx, b.sx), (a.sxx, b.sxx), (a.syz, b.syz), (a.szz, b.szz)] {
                assert!(
                    (x - y).abs() <= 1e-4 * (1.0 + y.abs()),
                    "case {case} partial {i}: {a:?} vs {b:?}"
                );
            }
        }
        let gp = MomentSums::from_partials(&g, h.p0).solve();
        let cp = inlier_moments(&h, &pts).solve();
        match (gp, cp) {
            (Some(a), Some(b)) => {
                (0..4).for_each(|i| assert!((a[i] - b[i]).abs() < 1e-5, "case {case}: {a:?} vs {b:?}"))
            }
            (a, b) => assert_eq!(a.is_some(), b.is_some(), "case {case}"),
        }
    }
}
