//! cluster: GPU (lavapipe) labels against the CPU twin's (identical: the
//! smallest index of each cluster) and the partition against the kd-tree
//! oracle (identical sets of point indices) on seeded clouds and edge cases,
//! box tags (w) among them.

use asparagus_vision::cpu::cluster::{cluster_kdtree, cluster_voxel, clusters_from_labels, min_corner};
use asparagus_vision::gpu::cluster::Cluster;
use glam::Vec4;

use crate::common::{gpu, Rng};

fn blobs(rng: &mut Rng, n: usize, spread: f64, blobs: usize) -> Vec<Vec4> {
    let centres: Vec<[f64; 3]> = (0..blobs)
        .map(|_| [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(0.5, 2.0)])
        .collect();
    (0..n)
        .map(|i| {
            let c = centres[i % blobs];
            Vec4::new(
                (c[0] + rng.range(-spread, spread)) as f32,
                (c[1] + rng.range(-spread, spread)) as f32,
                (c[2] + rng.range(-spread, spread)) as f32,
                1.0,
            )
        })
        .collect()
}

#[test]
fn gpu_and_cpu_partitions_equal_the_kdtree_oracle() {
    let ctx = gpu();
    let k = Cluster::new(ctx).unwrap();
    let mut rng = Rng::new(404);
    let tol = 0.02f32;
    let mut cases: Vec<(String, Vec<Vec4>)> = Vec::new();
    // Cases clustered at another tolerance than κr = 0.02.
    let mut other_tol: Vec<(String, Vec<Vec4>, f32)> = Vec::new();
    for i in 0..16 {
        let n = [1usize, 2, 255, 257, 1000, 3001, 10_000, 70_001][i % 8];
        let spread = [0.01, 0.05, 0.2, 0.6][i % 4];
        cases.push((format!("seeded_{i}_{n}"), blobs(&mut rng, n, spread, 1 + i % 5)));
    }
    cases.push(("no points".into(), vec![]));
    cases.push(("one point".into(), vec![Vec4::new(0.1, 0.2, 1.0, 1.0)]));
    // All points in one voxel (and close): one cluster of all.
    cases.push((
        "one voxel".into(),
        (0..3000)
            .map(|i| {
                Vec4::new(
                    0.001 * (i % 10) as f32,
                    0.001 * ((i / 10) % 10) as f32,
                    1.0 + 0.0001 * (i / 100) as f32,
                    1.0,
                )
            })
            .collect(),
    ));
    // Chains spaced exactly κr ± 1e-6: the first links, the second does not.
    for (name, gap) in [
        ("spacing below tolerance", tol - 1e-6),
        ("spacing above tolerance", tol + 1e-6),
    ] {
        cases.push((
            name.into(),
            (0..300).map(|i| Vec4::new(i as f32 * gap, 0.0, 1.0, 1.0)).collect(),
        ));
    }
    // Dense and sparse in one cloud.
    let mut mixed = blobs(&mut rng, 20_000, 0.03, 3);
    mixed.extend(blobs(&mut rng, 2_000, 1.0, 1));
    cases.push(("dense and sparse".into(), mixed));
    // Box tags (w, after the detector's mask): two dense chains, 5 mm apart,
    // one per tag, and a third tag's points threaded between them. Each tag
    // is its own cluster, however close the others come.
    cases.push((
        "box tags".into(),
        (0..3000)
            .map(|i| {
                let t = (i % 3) as f32;
                Vec4::new(0.002 * (i / 3) as f32, 0.005 * t, 1.0, 1.0 + t)
            })
            .collect(),
    ));
    // Tags mixed inside every voxel (points with a tag other than their
    // voxel's lead's take the exhaustive path), on a dense surface.
    cases.push((
        "tags mixed in each voxel".into(),
        (0..20_000)
            .map(|i| {
                Vec4::new(
                    0.001 * (i % 200) as f32,
                    0.001 * (i / 200) as f32,
                    1.0 + 0.0002 * rng.range(-1.0, 1.0) as f32,
                    1.0 + rng.below(3) as f32,
                )
            })
            .collect(),
    ));
    // A dense surface (1 mm grid, a hundred points per 2 cm of it) with a gap
    // of exactly κr + 1 mm between two halves.
    cases.push((
        "dense surface, split".into(),
        (0..40_000)
            .map(|i| {
                let x = 0.001 * (i % 200) as f32;
                Vec4::new(if x < 0.1 { x } else { x + 0.021 }, 0.001 * (i / 200) as f32, 1.0, 1.0)
            })
            .collect(),
    ));
    // Points on the voxel faces: multiples of the voxel edge.
    let edge = tol * asparagus_vision::cpu::cluster::VOXEL_FRACTION;
    cases.push((
        "points on voxel faces".into(),
        (0..4096)
            .map(|i| {
                Vec4::new(
                    edge * (i % 16) as f32,
                    edge * ((i / 16) % 16) as f32,
                    edge * (i / 256) as f32,
                    1.0,
                )
            })
            .collect(),
    ));
    for (t, spread) in [(0.5f32, 0.6), (0.002, 0.05), (0.05, 0.2)] {
        other_tol.push((format!("κr {t}"), blobs(&mut rng, 5000, spread, 4), t));
    }
    assert!(cases.len() >= 20);
    let cases = cases
        .into_iter()
        .map(|(n, p)| (n, p, tol))
        .chain(other_tol)
        .collect::<Vec<_>>();
    for (name, pts, tol) in &cases {
        let (pts, tol) = (pts, *tol);
        let origin = min_corner(pts);
        let cpu = cluster_voxel(pts, tol, origin).unwrap();
        let gpu_labels = k.labels(ctx, pts, tol, origin).unwrap();
        assert_eq!(gpu_labels, cpu, "{name}: GPU and CPU labels");
        let oracle = cluster_kdtree(pts, tol, 1, usize::MAX);
        assert_eq!(
            clusters_from_labels(&cpu, 1, usize::MAX),
            oracle,
            "{name}: voxel hash vs kd-tree"
        );
        match name.as_str() {
            "one voxel" => assert_eq!(oracle.len(), 1),
            "spacing below tolerance" => assert_eq!(oracle.len(), 1, "a chain closer than κr links"),
            "spacing above tolerance" => assert_eq!(oracle.len(), 300, "a chain farther than κr does not"),
            "box tags" => assert_eq!(oracle.len(), 3, "a cluster never spans two tags"),
            "tags mixed in each voxel" => assert_eq!(oracle.len(), 3, "one cluster per tag"),
            "dense surface, split" => assert_eq!(oracle.len(), 2, "a gap wider than κr splits"),
            "points on voxel faces" => assert_eq!(oracle.len(), 1),
            _ => {}
        }
    }
}
