//! plane_solve: GPU (lavapipe in CI) against the CPU twin (same f32
//! operations; WGSL's sqrt and division may differ by an ulp, so planes are
//! held to 1e-5) and against the CPU backend's f64 solve (1e-4: the f32
//! covariance about the centroid). Consensus, degenerate inliers and tiny
//! point counts give the twin's decisions exactly.

use asparagus_vision::cpu;
use asparagus_vision::gpu::kernel::{storage, storage_indirect, storage_init, submit_and_read, uniform};
use asparagus_vision::gpu::plane_solve::PlaneSolve;
use asparagus_vision::layout::{Hypothesis, Moments, PlaneSolveParams, PlaneState, NO_PLANE};
use glam::Vec4;

use crate::common::{gpu, Rng};

fn run_gpu(
    k: &PlaneSolve,
    params: &PlaneSolveParams,
    best: [u32; 3],
    partials: &[Moments],
    start: Hypothesis,
) -> ([u32; 3], PlaneState, PlaneState, Hypothesis) {
    let ctx = gpu();
    let none = [Moments::default()];
    let bufs = [
        uniform(ctx, "p", params),
        storage_init(ctx, "best", &[best[0], best[1], best[2], 0]),
        storage_init(ctx, "partials", if partials.is_empty() { &none[..] } else { partials }),
        storage_init(ctx, "plane", &[start]),
        storage(ctx, "state", 32),
        storage_indirect(ctx, "args", 16),
    ];
    let bg = k.kernel.bind_group(ctx, &bufs.iter().collect::<Vec<_>>());
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    for e in ["args_main", "start", "solve"] {
        k.kernel.dispatch(&mut enc, e, &bg, (1, 1, 1)).unwrap();
    }
    let solved: Vec<PlaneState> = submit_and_read(ctx, enc, &bufs[4], 1).unwrap();
    let hyp: Vec<Hypothesis> =
        submit_and_read(ctx, ctx.device.create_command_encoder(&Default::default()), &bufs[3], 1).unwrap();
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    k.kernel.dispatch(&mut enc, "finish", &bg, (1, 1, 1)).unwrap();
    let done: Vec<PlaneState> = submit_and_read(ctx, enc, &bufs[4], 1).unwrap();
    let args: Vec<u32> =
        submit_and_read(ctx, ctx.device.create_command_encoder(&Default::default()), &bufs[5], 3).unwrap();
    ([args[0], args[1], args[2]], solved[0], done[0], hyp[0])
}

fn close(a: [f32; 4], b: [f32; 4], tol: f32) -> bool {
    a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= tol)
}

#[test]
fn gpu_solve_matches_cpu() {
    let k = PlaneSolve::new(gpu()).unwrap();
    let mut rng = Rng::new(31);
    let mut solved = 0;
    for (case, &n) in [2usize, 3, 50, 1000, 70_000, 217_088, 30_000, 8_000].iter().enumerate() {
        // A tilted soil plane with noise, a third of the points off it.
        let nrm = glam::Vec3::new(rng.range(-0.2, 0.2) as f32, -0.7, -0.7).normalize();
        let d = rng.range(0.8, 1.5) as f32;
        let collinear = case == 6;
        let pts: Vec<Vec4> = (0..n)
            .map(|i| {
                let (x, z) = if collinear {
                    let t = rng.range(-1.0, 1.0) as f32;
                    (t, 1.5 + 0.5 * t)
                } else {
                    (rng.range(-1.5, 1.5) as f32, rng.range(0.5, 3.0) as f32)
                };
                let off = if collinear {
                    0.0
                } else if i % 3 == 0 {
                    rng.range(0.05, 0.5) as f32
                } else {
                    rng.range(-0.004, 0.004) as f32
                };
                let y = -(nrm.x * x + nrm.z * z + d - off) / nrm.y;
                Vec4::new(x, y, z, 1.0)
            })
            .collect();
        let start = Hypothesis::from_plane([nrm.x, nrm.y, nrm.z, d + 0.001], 0.01);
        let mut partials = Vec::new();
        cpu::plane_fit::plane_fit(&start, &pts, &mut partials);
        let inliers: u32 = partials.iter().map(|m| m.count).sum();
        let params = PlaneSolveParams {
            n_points: n as u32,
            n_samples: 8192,
            n_hypotheses: 1024,
            threshold: 0.01,
            min_inlier_fraction: 0.05,
            ..Default::default()
        };
        // Case 7: a winner without consensus.
        let best = if case == 7 {
            [5, 3, 0]
        } else {
            [0, inliers.min(8192), 0]
        };
        let want_args = cpu::plane_solve::args(&params);
        let mut want = cpu::plane_solve::start(&params, &best);
        let mut want_h = start;
        cpu::plane_solve::solve(&params, &partials, &mut want_h, &mut want);
        let mut want_done = want;
        cpu::plane_solve::finish(&params, &partials, &mut want_done);
        let (args, got, got_done, got_h) = run_gpu(&k, &params, best, &partials, start);
        assert_eq!(args, want_args, "case {case}: scoring grid");
        assert_eq!(
            (got.has_plane, got.running, got.hypothesis_inliers),
            (want.has_plane, want.running, want.hypothesis_inliers),
            "case {case}: decisions"
        );
        assert!(close(got.plane, want.plane, 1e-5), "case {case}: {got:?} / {want:?}");
        assert!(
            close(got_h.n.extend_arr(got_h.p0), want_h.n.extend_arr(want_h.p0), 1e-5),
            "case {case}: next hypothesis"
        );
        assert_eq!(got_done.inliers, want_done.inliers, "case {case}: inliers");
        assert_eq!(got_done.has_plane, want_done.has_plane, "case {case}");
        if want.has_plane == 1 {
            solved += 1;
            // The f64 solve of the same partials.
            let f64_plane = cpu::plane_fit::MomentSums::from_partials(&partials, start.p0)
                .solve()
                .unwrap();
            let p = f64_plane.map(|v| v as f32);
            assert!(
                close(got.plane, p, 1e-4),
                "case {case}: GPU {:?} / f64 {p:?}",
                got.plane
            );
            assert_eq!(got_done.inliers, inliers, "case {case}");
        } else {
            assert_eq!(got_done.plane, NO_PLANE, "case {case}: the no-plane sentinel");
        }
        match case {
            0 => assert_eq!(args[1], 0, "fewer than 3 points: no scoring"),
            6 => assert_eq!(got.has_plane, 0, "collinear inliers are degenerate"),
            7 => assert_eq!(got.running, 0, "no consensus"),
            _ => {}
        }
    }
    assert!(solved >= 4, "{solved} planes solved");
}

trait Extend {
    fn extend_arr(self, p0: [f32; 3]) -> [f32; 4];
}

impl Extend for [f32; 3] {
    /// The normal and the offset n·p0, for comparing hypotheses.
    fn extend_arr(self, p0: [f32; 3]) -> [f32; 4] {
        [
            self[0],
            self[1],
            self[2],
            self[0] * p0[0] + self[1] * p0[1] + self[2] * p0[2],
        ]
    }
}
