//! mhm_select: the GPU's l_max, the state it arms and its members' moments
//! against the CPU twin's, on seeded samples (more than one workgroup and
//! more than 256 samples per invocation's stride), on counts with ties (the
//! first index wins, within one invocation's samples and across them) and
//! with no group of 3. Tolerance: l_max, the state, the origin and every
//! partial's count identical; f32 sums within 1e-4 relative (a tree against
//! a running sum); the members' plane from the partials within 1e-5 of the
//! CPU backend's f64 fit of the same members.

use asparagus_vision::cpu;
use asparagus_vision::cpu::plane_fit::{fit_points, MomentSums};
use asparagus_vision::gpu::kernel::{storage, storage_init, submit_and_read, uniform};
use asparagus_vision::gpu::mhm_select::MhmSelect;
use asparagus_vision::layout::{Hypothesis, MhmParams, Moments, PlaneState};
use glam::Vec4;

use crate::common::{gpu, mhm_grid, mhm_samples, Rng};

type Got = ([u32; 2], Hypothesis, PlaneState, Vec<Moments>);

fn run_gpu(k: &MhmSelect, params: &MhmParams, normals: &[Vec4], samples: &[Vec4], counts: &[u32]) -> Got {
    let ctx = gpu();
    let ns = normals.len();
    // A marker in plane[0] and state: what the kernel does not write stays.
    let marker = Hypothesis {
        t2nn: 7.0,
        ..Default::default()
    };
    let bufs = [
        uniform(ctx, "p", params),
        storage_init(ctx, "n", normals),
        storage_init(ctx, "s", samples),
        storage_init(ctx, "c", counts),
        storage_init(ctx, "best", &[9u32, 9, 0, 0]),
        storage_init(ctx, "plane", &[marker]),
        storage_init(ctx, "state", &[7u32; 8]),
        storage(ctx, "partials", ns.div_ceil(256) as u64 * 48),
    ];
    let bg = k.kernel.bind_group(ctx, &bufs.iter().collect::<Vec<_>>());
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    k.dispatch(&mut enc, &bg, ns as u32).unwrap();
    let parts: Vec<Moments> = submit_and_read(ctx, enc, &bufs[7], ns.div_ceil(256)).unwrap();
    let read = |i: usize, n: usize| -> Vec<u32> {
        submit_and_read(ctx, ctx.device.create_command_encoder(&Default::default()), &bufs[i], n).unwrap()
    };
    let best = read(4, 2);
    let plane: Hypothesis = bytemuck::pod_read_unaligned(bytemuck::cast_slice(&read(5, 12)));
    let state: PlaneState = bytemuck::pod_read_unaligned(bytemuck::cast_slice(&read(6, 8)));
    ([best[0], best[1]], plane, state, parts)
}

fn check(k: &MhmSelect, what: &str, params: &MhmParams, normals: &[Vec4], samples: &[Vec4], counts: &[u32]) {
    let (best, plane, state, parts) = run_gpu(k, params, normals, samples, counts);
    let (want_best, want_origin, want_state) = cpu::mhm_select::start(normals, samples, counts);
    assert_eq!(best, want_best, "{what}: l_max");
    assert_eq!(state, want_state, "{what}: state");
    match want_origin {
        Some(h) => assert_eq!(plane, h, "{what}: origin"),
        None => assert_eq!(plane.t2nn, 7.0, "{what}: plane[0] untouched without an l_max"),
    }
    let mut want = Vec::new();
    cpu::mhm_select::moments(params, normals, samples, best[0], &mut want);
    assert_eq!(parts.len(), want.len(), "{what}");
    for (i, (a, b)) in parts.iter().zip(&want).enumerate() {
        assert_eq!(a.count, b.count, "{what}: partial {i}");
        for (x, y) in [
            (a.sx, b.sx),
            (a.sy, b.sy),
            (a.sz, b.sz),
            (a.sxx, b.sxx),
            (a.sxz, b.sxz),
            (a.szz, b.szz),
        ] {
            assert!(
                (x - y).abs() <= 1e-4 * (1.0 + y.abs()),
                "{what}: partial {i}: {a:?} vs {b:?}"
            );
        }
    }
    if let Some(h) = want_origin {
        let members = cpu::mhm_group::members(params, normals, samples, best[0]);
        assert_eq!(
            parts.iter().map(|m| m.count).sum::<u32>() as usize,
            members.len(),
            "{what}"
        );
        let got = MomentSums::from_partials(&parts, h.p0).solve();
        let f64_fit = fit_points(members.iter().map(|&m| samples[m as usize]), h.p0).solve();
        match (got, f64_fit) {
            (Some(a), Some(b)) => (0..4).for_each(|i| assert!((a[i] - b[i]).abs() < 1e-5, "{what}: {a:?} vs {b:?}")),
            (a, b) => assert_eq!(a.is_some(), b.is_some(), "{what}"),
        }
    }
}

#[test]
fn gpu_select_and_moments_match_cpu() {
    let k = MhmSelect::new(gpu()).unwrap();
    let mut rng = Rng::new(12);
    for (case, (cols, rows)) in [(1u32, 1u32), (7, 3), (32, 27), (300, 200)].into_iter().enumerate() {
        let ns = (cols * rows) as usize;
        let p = mhm_grid(cols, rows);
        let (normals, samples) = mhm_samples(&mut rng, ns);
        let mut counts = vec![0u32; ns];
        cpu::mhm_group::mhm_group(&p, &normals, &samples, &mut counts);
        check(
            &k,
            &format!("case {case} ({ns} samples)"),
            &p,
            &normals,
            &samples,
            &counts,
        );
    }
}

#[test]
fn ties_go_to_the_first_sample_and_groups_under_3_are_none() {
    let k = MhmSelect::new(gpu()).unwrap();
    let mut rng = Rng::new(5);
    let (cols, rows) = (40u32, 20u32);
    let ns = (cols * rows) as usize;
    let p = mhm_grid(cols, rows);
    let (mut normals, samples) = mhm_samples(&mut rng, ns);
    // Samples 5, 261 (the same invocation's stride as 5) and 300 (another
    // invocation's) tie; 700 is one smaller.
    for i in [5, 261, 300, 700] {
        normals[i] = Vec4::new(0.0, 0.7, -0.7, 1.0);
    }
    let mut counts = vec![0u32; ns];
    for (i, c) in [(261, 9), (300, 9), (5, 9), (700, 8), (11, 2)] {
        counts[i] = c;
    }
    check(&k, "ties", &p, &normals, &samples, &counts);
    assert_eq!(cpu::mhm_select::start(&normals, &samples, &counts).0, [5, 9]);
    counts[5] = 0;
    check(&k, "ties across invocations", &p, &normals, &samples, &counts);
    assert_eq!(cpu::mhm_select::start(&normals, &samples, &counts).0, [261, 9]);
    // Groups of fewer than 3: no l_max, nothing armed.
    let small: Vec<u32> = (0..ns as u32).map(|i| i % 3).collect();
    check(&k, "no group of 3", &p, &normals, &samples, &small);
    assert_eq!(cpu::mhm_select::start(&normals, &samples, &small).0, [u32::MAX, 0]);
    let three: Vec<u32> = small.iter().map(|&c| if c == 2 { 3 } else { c }).collect();
    check(&k, "groups of 3", &p, &normals, &samples, &three);
    assert_eq!(cpu::mhm_select::start(&normals, &samples, &three).0, [2, 3]);
}
