//! ransac_score and the whole RANSAC chain: GPU (lavapipe) against the CPU
//! backend on seeded simulated frames. Tolerance: the same winning
//! hypothesis with the same inlier count; per-hypothesis counts equal except
//! for points within 1e-6 m of the threshold, which the test counts and
//! which must explain every difference; refined planes within 1e-5 in the
//! normal and 1e-5 m in offset; repeated runs identical.

use asparagus_vision::cpu;
use asparagus_vision::layout::Hypothesis;
use asparagus_vision::soil::gpu::SoilKernels;
use asparagus_vision::soil::{self, RansacConfig};
use glam::Vec4;

use crate::common::{gpu, sim_clouds};

/// Scored points of `params` within 1e-6 m of hypothesis h's threshold.
fn near_threshold(h: &Hypothesis, params: &asparagus_vision::layout::RansacParams, pts: &[Vec4]) -> u32 {
    let nlen = (h.n[0] as f64).hypot(h.n[1] as f64).hypot(h.n[2] as f64);
    let t = (h.t2nn as f64).sqrt() / nlen;
    (0..params.scored_points())
        .filter(|&j| {
            let p = pts[cpu::ransac_score::sample_index(params, j) as usize];
            let e = (h.n[0] as f64 * (p.x - h.p0[0]) as f64
                + h.n[1] as f64 * (p.y - h.p0[1]) as f64
                + h.n[2] as f64 * (p.z - h.p0[2]) as f64)
                .abs()
                / nlen;
            (e - t).abs() <= 1e-6
        })
        .count() as u32
}

#[test]
fn gpu_ransac_matches_cpu_on_seeded_frames() {
    let ctx = gpu();
    let k = SoilKernels::new(ctx).unwrap();
    let clouds = sim_clouds(20, 100);
    let cfg = RansacConfig {
        hypotheses: 192,
        sample_points: 4000, // not a multiple of a workgroup's block of points
        ..Default::default()
    };
    let mut explained = 0;
    for (f, cloud) in clouds.iter().enumerate() {
        let (g, trace) = k.ransac_traced(ctx, &cfg, &cloud.points, true).unwrap();
        let c = soil::ransac_cpu(&cfg, &cloud.points);
        // The CPU twin's per-hypothesis scores, on the GPU's hypotheses.
        let pts = soil::valid_points(&cloud.points);
        assert_eq!(trace.n_points as usize, pts.len(), "frame {f}: compaction");
        let params = soil::ransac_params(&cfg, pts.len());
        let (mut counts, mut costs) = (vec![0; trace.hypotheses.len()], vec![0; trace.hypotheses.len()]);
        cpu::ransac_score::ransac_score(&params, &pts, &trace.hypotheses, &mut counts, &mut costs);
        for h in 0..counts.len() {
            if counts[h] != trace.counts[h] {
                let near = near_threshold(&trace.hypotheses[h], &params, &pts);
                let diff = counts[h].abs_diff(trace.counts[h]);
                assert!(
                    diff <= near,
                    "frame {f} hypothesis {h}: counts {} vs {}, {near} points at the threshold",
                    trace.counts[h],
                    counts[h]
                );
                explained += diff;
            }
        }
        assert_eq!(g.hypothesis, c.hypothesis, "frame {f}: winner");
        assert_eq!(
            g.hypothesis_inliers, c.hypothesis_inliers,
            "frame {f}: winner's inliers"
        );
        match (g.plane, c.plane) {
            (Some(a), Some(b)) => {
                for i in 0..3 {
                    assert!((a[i] - b[i]).abs() < 1e-5, "frame {f}: normal {a:?} vs {b:?}");
                }
                assert!((a[3] - b[3]).abs() < 1e-5, "frame {f}: offset {a:?} vs {b:?}");
                let rel = (g.inliers as f64 - c.inliers as f64).abs() / c.inliers as f64;
                assert!(rel < 1e-3, "frame {f}: inliers {} vs {}", g.inliers, c.inliers);
            }
            (a, b) => assert_eq!(a.is_some(), b.is_some(), "frame {f}: plane {a:?} vs {b:?}"),
        }
        if f < 2 {
            let again = k.ransac(ctx, &cfg, &cloud.points).unwrap();
            assert_eq!(again, g, "frame {f}: a repeated GPU run is identical");
            assert_eq!(
                soil::ransac_cpu(&cfg, &cloud.points),
                c,
                "frame {f}: a repeated CPU run is identical"
            );
        }
    }
    println!("count differences explained by points within 1e-6 m of the threshold: {explained}");
}

#[test]
fn no_plane_for_degenerate_clouds() {
    let ctx = gpu();
    let k = SoilKernels::new(ctx).unwrap();
    let cfg = RansacConfig::default();
    let line: Vec<Vec4> = (0..500).map(|i| Vec4::new(i as f32 * 0.01, 0.5, 1.0, 1.0)).collect();
    let cube: Vec<Vec4> = (0..4000u32)
        .map(|i| {
            let h = |k: u32| asparagus_vision::rng::hash3(1, i, k) as f32 / u32::MAX as f32;
            Vec4::new(h(0), h(1), 1.0 + h(2), 1.0)
        })
        .collect();
    for (name, pts) in [
        ("all invalid", vec![Vec4::ZERO; 1000]),
        (
            "two points",
            vec![Vec4::new(0.0, 0.0, 1.0, 1.0), Vec4::new(1.0, 0.0, 1.0, 1.0)],
        ),
        ("collinear", line),
        ("no plane (uniform cube)", cube),
        ("empty", vec![]),
    ] {
        let c = soil::ransac_cpu(&cfg, &pts);
        assert!(c.plane.is_none(), "{name}: CPU found {c:?}");
        if !pts.is_empty() {
            let g = k.ransac(ctx, &cfg, &pts).unwrap();
            assert!(g.plane.is_none(), "{name}: GPU found {g:?}");
        }
    }
}
