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
    assert!(cases.len() >= 20);
    for (name, pts) in &cases {
        let origin = min_corner(pts);
        let cpu = cluster_voxel(pts, tol, origin);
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
            _ => {}
        }
    }
}
