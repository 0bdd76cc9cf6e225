//! mask_warp: GPU (lavapipe) masked clouds against the CPU twin's, exactly
//! (the kernel only compares the host-made table with the boxes), on 24
//! seeded (homography, boxes, frame) cases: frame sizes not a multiple of
//! the workgroup and over 65,535 pixels, 0 to 80 boxes, boxes partly or
//! wholly outside the RGB image, degenerate boxes, margins, invalid points;
//! plus a hand-checked case and a near-singular homography rejected.

use asparagus_vision::cpu::mask_warp::{mask_warp, rgb_table};
use asparagus_vision::gpu::mask_warp::MaskWarp;
use asparagus_vision::layout::MaskWarpParams;
use glam::{Vec2, Vec4};

use crate::common::{gpu, Rng};

fn case(rng: &mut Rng, k: usize) -> (asparagus_vision::homography::H, Vec<Vec4>, Vec<Vec4>, u32, u32, f32) {
    let sizes = [(512, 424), (640, 480), (300, 301), (257, 3), (1, 1), (7, 513)];
    let (w, h) = sizes[k % sizes.len()];
    // RGB 576x360 → depth: a scale, a shift and a little perspective.
    let s = rng.range(0.6, 1.2);
    let hmat = [
        [s * rng.range(0.9, 1.1), rng.range(-0.05, 0.05), rng.range(-20.0, 40.0)],
        [rng.range(-0.05, 0.05), s * rng.range(0.9, 1.1), rng.range(-20.0, 40.0)],
        [rng.range(-2e-4, 2e-4), rng.range(-2e-4, 2e-4), 1.0],
    ];
    let nb = [0, 1, 3, 17, 64, 80][k % 6];
    let boxes = (0..nb)
        .map(|b| {
            let (x0, y0) = (rng.range(-100.0, 650.0) as f32, rng.range(-80.0, 420.0) as f32);
            let (bw, bh) = (rng.range(-10.0, 120.0) as f32, rng.range(-10.0, 200.0) as f32);
            if b % 7 == 3 {
                Vec4::new(x0, y0, x0 - 5.0, y0 + bh) // degenerate: x1 < x0
            } else {
                Vec4::new(x0, y0, x0 + bw.abs(), y0 + bh.abs())
            }
        })
        .collect();
    let points = (0..w * h)
        .map(|i| {
            if rng.below(10) == 0 {
                Vec4::ZERO
            } else {
                Vec4::new(i as f32 * 1e-4, 0.1, 1.0 + (i % 7) as f32 * 0.01, 1.0)
            }
        })
        .collect();
    (hmat, boxes, points, w, h, [0.0, 2.0, 4.5][k % 3])
}

#[test]
fn gpu_mask_warp_matches_cpu_exactly() {
    let ctx = gpu();
    let k = MaskWarp::new(ctx).unwrap();
    let mut rng = Rng::new(0x3a5c);
    let mut kept_total = 0usize;
    let mut tags = std::collections::HashSet::new();
    for c in 0..24 {
        let (hm, boxes, points, w, h, margin) = case(&mut rng, c);
        let table = rgb_table(&hm, w, h).unwrap();
        let params = MaskWarpParams {
            n_pixels: w * h,
            n_boxes: boxes.len() as u32,
            margin,
            _pad: 0,
        };
        let mut cpu = vec![Vec4::ONE; (w * h) as usize];
        mask_warp(&params, &table, &boxes, &points, &mut cpu).unwrap();
        let gpu = k.run(ctx, &params, &table, &boxes, &points).unwrap();
        assert_eq!(gpu.len(), cpu.len());
        let bad = (0..cpu.len()).find(|&i| gpu[i] != cpu[i]);
        assert!(
            bad.is_none(),
            "case {c} ({w}x{h}, {} boxes): pixel {bad:?} differs",
            boxes.len()
        );
        let kept = cpu.iter().filter(|p| p.w != 0.0).count();
        // Every kept point carries the tag of a box that holds it.
        for (i, p) in cpu.iter().enumerate().filter(|(_, p)| p.w != 0.0) {
            let b = boxes[p.w as usize - 1];
            let (q, m) = (table[i], margin);
            assert!(
                q.x >= b.x - m && q.x <= b.z + m && q.y >= b.y - m && q.y <= b.w + m,
                "case {c}: pixel {i}"
            );
        }
        tags.extend(cpu.iter().filter(|p| p.w != 0.0).map(|p| p.w as u32));
        if boxes.is_empty() {
            assert_eq!(kept, 0, "case {c}: no boxes keep nothing");
        }
        kept_total += kept;
    }
    assert!(kept_total > 20_000, "the cases exercise kept pixels too ({kept_total})");
    assert!(tags.len() > 20, "the cases exercise many box tags ({})", tags.len());
}

#[test]
fn a_hand_checked_box_and_a_singular_homography() {
    // Identity homography on a 100x1 strip; one box over x 10..=19 (margin 1 → 9..=20).
    let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let table = rgb_table(&id, 100, 1).unwrap();
    assert_eq!(table[42], Vec2::new(42.0, 0.0));
    let mut points = vec![Vec4::new(0.0, 0.0, 1.0, 1.0); 100];
    points[15] = Vec4::ZERO; // invalid stays out
    let params = MaskWarpParams {
        n_pixels: 100,
        n_boxes: 1,
        margin: 1.0,
        _pad: 0,
    };
    let boxes = [Vec4::new(10.0, -1.0, 19.0, 1.0)];
    let mut out = vec![Vec4::ZERO; 100];
    mask_warp(&params, &table, &boxes, &points, &mut out).unwrap();
    let kept: Vec<usize> = (0..100).filter(|&i| out[i].w != 0.0).collect();
    assert_eq!(kept, [9, 10, 11, 12, 13, 14, 16, 17, 18, 19, 20]);
    assert!(kept.iter().all(|&i| out[i].w == 1.0), "the one box's tag is 1");
    let g = MaskWarp::new(gpu())
        .unwrap()
        .run(gpu(), &params, &table, &boxes, &points)
        .unwrap();
    assert_eq!(g, out);
    // Too few boxes or table entries for what the params ask: errors, not panics.
    let short = MaskWarpParams { n_boxes: 2, ..params };
    assert!(mask_warp(&short, &table, &boxes, &points, &mut out).is_err());
    assert!(MaskWarp::new(gpu())
        .unwrap()
        .run(gpu(), &short, &table, &boxes, &points)
        .is_err());
    assert!(mask_warp(&params, &table[..50], &boxes, &points, &mut out).is_err());
    // Two overlapping boxes, centres x = 14.5 and 24: the overlap 18..=20
    // (margin 1) splits at the midpoint 19.25; a third box inside the first
    // (centre 12, margin 10..=14) takes what lies nearer its centre.
    let two = [
        Vec4::new(10.0, -1.0, 19.0, 1.0),
        Vec4::new(18.0, -1.0, 30.0, 1.0),
        Vec4::new(11.0, -1.0, 13.0, 1.0),
    ];
    let p3 = MaskWarpParams { n_boxes: 3, ..params };
    mask_warp(&p3, &table, &two, &points, &mut out).unwrap();
    let tag = |i: usize| out[i].w as u32;
    assert_eq!(
        (9..=31).map(tag).collect::<Vec<_>>(),
        [1, 3, 3, 3, 3, 1, 0, 1, 1, 1, 1, 2, 2, 2, 2, 2, 2, 2, 2, 2, 2, 2, 2]
    );
    let g = MaskWarp::new(gpu())
        .unwrap()
        .run(gpu(), &p3, &table, &two, &points)
        .unwrap();
    assert_eq!(g, out);
    let singular = [[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 1.0]];
    let e = rgb_table(&singular, 10, 10).unwrap_err().to_string();
    assert!(e.contains("singular"), "{e}");
}
