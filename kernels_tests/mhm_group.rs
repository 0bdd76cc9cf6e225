//! mhm_group: GPU group counts against the CPU twin's on seeded normals,
//! including more samples than one 4096-member chunk and the edge cases.
//! Tolerance: identical counts (the tests are exact products and sums of
//! the same inputs); the same l_max and members.

use asparagus_vision::cpu;
use asparagus_vision::gpu::kernel::{storage, storage_init, submit_and_read, uniform};
use asparagus_vision::gpu::mhm_group::MhmGroup;

use crate::common::{gpu, mhm_grid, mhm_samples, Rng};

#[test]
fn gpu_counts_match_cpu() {
    let ctx = gpu();
    let k = MhmGroup::new(ctx).unwrap();
    let mut rng = Rng::new(8);
    for (case, (cols, rows)) in [(1u32, 1u32), (7, 3), (32, 27), (100, 90)].into_iter().enumerate() {
        let ns = (cols * rows) as usize;
        let params = mhm_grid(cols, rows);
        let (normals, samples) = mhm_samples(&mut rng, ns);
        let p = uniform(ctx, "p", &params);
        let nb = storage_init(ctx, "n", &normals);
        let sb = storage_init(ctx, "s", &samples);
        let cb = storage(ctx, "c", ns as u64 * 4);
        let bg = k.kernel.bind_group(ctx, &[&p, &nb, &sb, &cb]);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        k.dispatch(&mut enc, &bg, ns as u32).unwrap();
        let g: Vec<u32> = submit_and_read(ctx, enc, &cb, ns).unwrap();
        let mut c = vec![0u32; ns];
        cpu::mhm_group::mhm_group(&params, &normals, &samples, &mut c);
        assert_eq!(g, c, "case {case} ({ns} samples)");
        assert_eq!(cpu::mhm_group::select(&g), cpu::mhm_group::select(&c));
        if ns > 100 {
            let best = cpu::mhm_group::select(&c).expect("a dominant plane");
            let m = cpu::mhm_group::members(&params, &normals, &samples, best);
            assert_eq!(m.len() as u32, c[best as usize]);
        }
    }
}
