//! cluster_select: GPU (lavapipe in CI) against the CPU twin, exactly: the
//! dense cluster ids (root order), the (root, size) table, the labels of
//! every point, the cap on kept clusters, flying pixels dropped, the lowest
//! corner, and the link grid; on clouds above and below 65,535 points.

use asparagus_vision::cpu;
use asparagus_vision::gpu::cluster_select::{ClusterSelect, INFO_WORDS};
use asparagus_vision::gpu::kernel::{groups_1d, storage, storage_indirect, storage_init, submit_and_read, uniform};
use asparagus_vision::layout::ClusterSelectParams;
use glam::Vec4;

use crate::common::{gpu, Rng};

#[test]
fn gpu_selection_matches_cpu() {
    let ctx = gpu();
    let k = ClusterSelect::new(ctx).unwrap();
    let mut rng = Rng::new(5);
    for (case, &n) in [0usize, 1, 300, 5_000, 70_000, 120_001].iter().enumerate() {
        // Blobs of various sizes: the voxel twin labels them.
        let mut pts = Vec::with_capacity(n);
        while pts.len() < n {
            let c = [rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), rng.range(0.5, 4.0)];
            let m = (1 + rng.below(400)).min((n - pts.len()) as u64);
            for _ in 0..m {
                pts.push(Vec4::new(
                    (c[0] + rng.range(-0.03, 0.03)) as f32,
                    (c[1] + rng.range(-0.03, 0.03)) as f32,
                    (c[2] + rng.range(-0.03, 0.03)) as f32,
                    1.0,
                ));
            }
        }
        let roots = cpu::cluster::cluster_voxel(&pts, 0.02, cpu::cluster::min_corner(&pts)).unwrap();
        let mut sizes = vec![0u32; n];
        for &r in &roots {
            sizes[r as usize] += 1;
        }
        let params = ClusterSelectParams {
            n_points: n as u32,
            min_size: 10,
            max_size: 300,
            max_clusters: [4096, 7][case % 2],
            table_capacity: [1 << 20, 4096][case % 2],
            ..Default::default()
        };
        let (mut table, mut labels) = (Vec::new(), Vec::new());
        let sel = cpu::cluster_select::select(&params, &roots, &sizes, &mut table, &mut labels);
        let keep: Vec<u32> = (0..n).map(|_| (rng.range(0.0, 1.0) < 0.9) as u32).collect();
        let mut dropped = labels.clone();
        cpu::cluster_select::drop_flying(&mut dropped, &keep);
        let uf: Vec<u32> = roots.iter().copied().chain(sizes.iter().copied()).collect();
        let cap = params.max_clusters as usize;
        let bufs = [
            uniform(ctx, "p", &params),
            storage_init(ctx, "pts", &pts),
            storage_init(ctx, "uf", &uf),
            storage(ctx, "groups", n.div_ceil(256) as u64 * 4),
            storage(ctx, "clusters", cap as u64 * 8),
            storage(ctx, "labels", n as u64 * 4),
            storage_init(ctx, "keep", &keep),
            storage_indirect(ctx, "info", INFO_WORDS * 4),
        ];
        let stats = storage_init(ctx, "stats", &[123u32, 0, 0, 0]);
        let bg = k.kernel.bind_group(ctx, &bufs.iter().collect::<Vec<_>>());
        let g = groups_1d(n as u32);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        for (e, grid) in [("reset", (1, 1, 1)), ("bounds", g), ("origin", (1, 1, 1))] {
            k.kernel.dispatch(&mut enc, e, &bg, grid).unwrap();
        }
        enc.copy_buffer_to_buffer(&stats, 0, &bufs[7], 64, 8);
        for (e, grid) in [
            ("link_args", (1, 1, 1)),
            ("count", g),
            ("scan", (1, 1, 1)),
            ("assign", g),
            ("relabel", g),
        ] {
            k.kernel.dispatch(&mut enc, e, &bg, grid).unwrap();
        }
        let info: Vec<u32> = submit_and_read(ctx, enc, &bufs[7], INFO_WORDS as usize).unwrap();
        let read = |b: &wgpu::Buffer, len: usize| -> Vec<u32> {
            submit_and_read(ctx, ctx.device.create_command_encoder(&Default::default()), b, len).unwrap()
        };
        assert_eq!((info[0], info[1]), (sel.total, sel.kept), "case {case}: cluster counts");
        assert!(sel.total > 0 || n < 300, "case {case}: clusters to select");
        assert_eq!(&info[5..8], &[sel.kept, 1, 1], "case {case}: spear_model grid");
        assert_eq!(
            &info[2..5],
            &[
                (n as u32).div_ceil(256),
                asparagus_vision::gpu::cluster::LINK_OFFSETS,
                1
            ],
            "case {case}: link grid (largest voxel 123)"
        );
        let o = cpu::cluster_select::origin(&pts);
        let go = [
            f32::from_bits(info[12]),
            f32::from_bits(info[13]),
            f32::from_bits(info[14]),
        ];
        assert_eq!(go, o, "case {case}: origin");
        assert_eq!(
            info[15],
            cpu::cluster_select::table_size(n as u32, params.table_capacity),
            "case {case}: hash-table slots"
        );
        let gt = read(&bufs[4], 2 * sel.kept as usize);
        let want_t: Vec<u32> = table.iter().flatten().copied().collect();
        assert_eq!(gt, want_t, "case {case}: (root, size) table");
        assert_eq!(read(&bufs[5], n), labels, "case {case}: labels");
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        k.kernel.dispatch(&mut enc, "drop_flying", &bg, g).unwrap();
        let got = submit_and_read::<u32>(ctx, enc, &bufs[5], n).unwrap();
        assert_eq!(got, dropped, "case {case}: flying pixels dropped");
    }
}
