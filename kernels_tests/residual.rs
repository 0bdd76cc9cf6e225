//! residual: GPU (lavapipe in CI) against the CPU twin. Tolerance: the same
//! compacted list in pixel order, except points within 1e-6 m of the band's
//! edges (f32 contraction may round them either way), which must explain
//! every difference; each mask mode, frames above and below 65,535 pixels,
//! boxes of an earlier camera pose (the odometry shift) on 512x424 frames.

use asparagus_vision::cpu;
use asparagus_vision::gpu::kernel::{storage, storage_indirect, storage_init, submit_and_read, uniform};
use asparagus_vision::gpu::residual::Residual;
use asparagus_vision::layout::ResidualParams;
use glam::{Vec2, Vec4};

use crate::common::{gpu, Rng};

#[test]
fn gpu_residual_matches_cpu() {
    let ctx = gpu();
    let k = Residual::new(ctx).unwrap();
    let mut rng = Rng::new(91);
    for (case, &n) in [1usize, 255, 257, 4096, 70_001, 217_088]
        .iter()
        .cycle()
        .take(12)
        .enumerate()
    {
        let pts: Vec<Vec4> = (0..n)
            .map(|_| {
                if rng.range(0.0, 1.0) < 0.2 {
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
        let rgb_of: Vec<Vec2> = (0..n)
            .map(|_| Vec2::new(rng.range(-10.0, 1930.0) as f32, rng.range(-10.0, 1090.0) as f32))
            .collect();
        let boxes: Vec<Vec4> = (0..1 + case % 5)
            .map(|_| {
                let (x, y) = (rng.range(0.0, 1800.0) as f32, rng.range(0.0, 1000.0) as f32);
                Vec4::new(
                    x,
                    y,
                    x + rng.range(-5.0, 300.0) as f32,
                    y + rng.range(0.0, 200.0) as f32,
                )
            })
            .collect();
        let mut bits = Vec::new();
        cpu::residual::pack_bits((0..n).map(|_| rng.range(0.0, 1.0) < 0.5), &mut bits);
        let nrm = glam::Vec3::new(rng.range(-0.3, 0.3) as f32, -0.7, -0.7).normalize();
        let mut params = ResidualParams {
            plane: [nrm.x, nrm.y, nrm.z, 1.0],
            below: 0.02,
            above: rng.range(0.0, 0.2) as f32,
            n_points: n as u32,
            mask: (case % 3) as u32,
            n_boxes: boxes.len() as u32,
            margin: 4.0,
            ..Default::default()
        };
        if n >= 70_001 {
            // Boxes made 5-15 cm of travel ago: looked up where each point was then.
            // Every other case with ROS' rational model (k4..k6) on top.
            let mut calib = asparagus_vision::sim::kinect_v2();
            if case % 2 == 1 {
                calib.distortion.k4 = 0.1;
                calib.distortion.k5 = 0.02;
                calib.distortion.k6 = 0.01;
            }
            params = params.with_camera(&calib);
            let d = rng.range(0.05, 0.15) as f32;
            params.shift = [0.0, -0.7 * d, 0.7 * d, 1.0];
            params.mask = 1;
        }
        let mut want = Vec::new();
        cpu::residual::residual(&params, &pts, &rgb_of, &boxes, &bits, &mut want);
        let bufs = [
            uniform(ctx, "p", &params),
            storage_init(ctx, "pts", &pts),
            storage_init(ctx, "rgb", &rgb_of),
            storage_init(ctx, "boxes", &boxes),
            storage_init(ctx, "bits", &bits),
            storage(ctx, "out", n as u64 * 16),
            storage(ctx, "groups", n.div_ceil(256) as u64 * 4),
            storage_indirect(ctx, "total", 16),
        ];
        let bg = k.kernel.bind_group(ctx, &bufs.iter().collect::<Vec<_>>());
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        k.dispatch(&mut enc, &bg, n as u32).unwrap();
        let t: Vec<u32> = submit_and_read(ctx, enc, &bufs[7], 4).unwrap();
        assert_eq!(
            &t[1..],
            &[t[0].div_ceil(256).max(1), 1, 1],
            "case {case}: indirect arguments"
        );
        let got: Vec<Vec4> = submit_and_read(
            ctx,
            ctx.device.create_command_encoder(&Default::default()),
            &bufs[5],
            t[0] as usize,
        )
        .unwrap();
        if got != want {
            let q = params.plane;
            let edge = |p: &Vec4| {
                let s = (q[0] * p.x + q[1] * p.y + q[2] * p.z + q[3]) as f64;
                (s + params.below as f64).abs() < 1e-6 || (s - params.above as f64).abs() < 1e-6 || s.abs() < 1e-6
            };
            let a: Vec<_> = got.iter().filter(|p| !want.contains(p)).collect();
            let b: Vec<_> = want.iter().filter(|p| !got.contains(p)).collect();
            assert!(
                a.iter().chain(&b).all(|p| edge(p)),
                "case {case} (mask {}): {} points only on the GPU, {} only on the CPU",
                params.mask,
                a.len(),
                b.len()
            );
        }
        assert!(
            n < 4096 || params.mask == 1 || !want.is_empty(),
            "case {case}: something is kept"
        );
    }
}
