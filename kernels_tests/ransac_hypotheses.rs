//! ransac_hypotheses: GPU hypotheses against the CPU twin's, for the same
//! seeded draws. Tolerance: the same triplets and validity always (integer
//! hashing); the plane terms bit-identical, or within 4 ulp where a GPU
//! fuses a multiply-add (the count of such hypotheses is printed).

use asparagus_vision::cpu;
use asparagus_vision::gpu::kernel::{storage, storage_init, submit_and_read, uniform};
use asparagus_vision::gpu::ransac_hypotheses::RansacHypotheses;
use asparagus_vision::layout::{Hypothesis, RansacParams};
use glam::Vec4;

use crate::common::{gpu, Rng};

pub fn gpu_hypotheses(params: &RansacParams, pts: &[Vec4]) -> Vec<Hypothesis> {
    let ctx = gpu();
    let k = RansacHypotheses::new(ctx).unwrap();
    let p = uniform(ctx, "p", params);
    let b = storage_init(ctx, "pts", pts);
    let h = storage(ctx, "h", params.n_hypotheses as u64 * 48);
    let bg = k.kernel.bind_group(ctx, &[&p, &b, &h]);
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    k.dispatch(&mut enc, &bg, params.n_hypotheses).unwrap();
    submit_and_read(ctx, enc, &h, params.n_hypotheses as usize).unwrap()
}

fn ulps(a: f32, b: f32) -> u32 {
    (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs() as u32
}

#[test]
fn gpu_draws_the_same_hypotheses() {
    let mut rng = Rng::new(5);
    let mut fused = 0;
    for (case, n) in [3usize, 4, 10, 1000, 70_000].into_iter().enumerate() {
        let pts: Vec<Vec4> = (0..n)
            .map(|_| {
                Vec4::new(
                    rng.range(-1.0, 1.0) as f32,
                    rng.range(-1.0, 1.0) as f32,
                    rng.range(0.5, 2.0) as f32,
                    1.0,
                )
            })
            .collect();
        let params = RansacParams {
            n_points: n as u32,
            n_hypotheses: 777,
            n_samples: 0,
            seed: 9 + case as u32,
            threshold: 0.01,
            ..Default::default()
        };
        let mut c = vec![Hypothesis::default(); 777];
        cpu::ransac_hypotheses::ransac_hypotheses(&params, &pts, &mut c);
        let g = gpu_hypotheses(&params, &pts);
        for (h, (a, b)) in g.iter().zip(&c).enumerate() {
            assert_eq!((a.valid, a.p0), (b.valid, b.p0), "case {case} hypothesis {h}");
            let terms = |x: &Hypothesis| [x.n[0], x.n[1], x.n[2], x.t2nn, x.cost_scale];
            let worst = terms(a).iter().zip(terms(b)).map(|(x, y)| ulps(*x, y)).max().unwrap();
            assert!(worst <= 4, "case {case} hypothesis {h}: {a:?} vs {b:?}");
            fused += (worst > 0) as usize;
        }
    }
    println!("hypotheses differing in the last bits (fused multiply-add): {fused}");
}

#[test]
fn degenerate_inputs_give_no_valid_hypothesis() {
    // Fewer than three points, and all points on one line.
    for pts in [
        vec![Vec4::new(0.0, 0.0, 1.0, 1.0); 2],
        (0..50).map(|i| Vec4::new(i as f32 * 0.1, 0.0, 1.0, 1.0)).collect(),
    ] {
        let params = RansacParams {
            n_points: pts.len() as u32,
            n_hypotheses: 64,
            seed: 3,
            threshold: 0.01,
            ..Default::default()
        };
        assert!(gpu_hypotheses(&params, &pts).iter().all(|h| h.valid == 0));
        let mut c = vec![Hypothesis::default(); 64];
        cpu::ransac_hypotheses::ransac_hypotheses(&params, &pts, &mut c);
        assert!(c.iter().all(|h| h.valid == 0));
    }
}
