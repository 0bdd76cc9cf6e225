//! Host side of `shaders/cp_filter.wgsl` (CPU twin: `src/cpu/cp_filter.rs`).
//! Bindings: 0 params, 1 points, 2 labels, 3 extent, 4 pilots, 5 keep.

use glam::Vec4;

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::kernel::{groups_1d, storage, storage_init, submit_and_read, uniform, Bind, Kernel};
use crate::layout::{CpFilterParams, MAX_SHIFT_STEPS};

/// Words per (cluster, band) in the `pilots` buffer: encoded min z, pilot
/// index, points, points the pilot keeps, gated encoded min z, gated index,
/// kept points' depth sum (i32 bits), kept points, then a depth sum and a
/// count per shift step.
pub const PILOT_WORDS: usize = 8 + 2 * MAX_SHIFT_STEPS as usize;

/// The entry points before the shift steps.
const BEFORE: [&str; 6] = ["extent_pass", "pilot", "choose", "support", "regate", "rechoose"];
/// The shift steps' entry points, one per step.
const SHIFTS: [&str; MAX_SHIFT_STEPS as usize] = ["shift_0", "shift_1", "shift_2", "shift_3"];
/// The entry points after the shift steps.
const AFTER: [&str; 3] = ["keep_pass", "depth_pass", "trim_pass"];

/// The passes after `reset`, in order, for `shift_steps` steps (as many as
/// the uniform's `shift_steps`, at most [`MAX_SHIFT_STEPS`]).
pub fn passes(shift_steps: u32) -> impl Iterator<Item = &'static str> {
    let steps = shift_steps.min(MAX_SHIFT_STEPS) as usize;
    BEFORE.iter().chain(&SHIFTS[..steps]).chain(&AFTER).copied()
}

/// The `pilots` buffer's initial words for `nk` bands (what `reset` writes).
pub fn pilots_init(nk: usize) -> Vec<u32> {
    (0..PILOT_WORDS * nk)
        .map(|i| {
            if matches!(i % PILOT_WORDS, 2 | 3) || i % PILOT_WORDS >= 6 {
                0
            } else {
                u32::MAX
            }
        })
        .collect()
}

pub struct CpFilter {
    pub kernel: Kernel,
}

impl CpFilter {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(CpFilter {
            kernel: Kernel::new(
                ctx,
                "cp_filter",
                &[Uniform, Read, Read, ReadWrite, ReadWrite, ReadWrite],
                &std::iter::once(&"reset")
                    .chain(&BEFORE)
                    .chain(&SHIFTS)
                    .chain(&AFTER)
                    .copied()
                    .collect::<Vec<_>>(),
            )?,
        })
    }

    /// Keep flags of every point (1 = kept, 0 = flying pixel or unclustered).
    pub fn keep(&self, ctx: &GpuContext, params: &CpFilterParams, points: &[Vec4], labels: &[u32]) -> Result<Vec<u32>> {
        let n = params.n_points as usize;
        if n == 0 {
            return Ok(Vec::new());
        }
        let nc = params.n_clusters.max(1) as usize;
        let nk = nc * params.n_bands.max(1) as usize;
        // Minima start at u32::MAX, maxima at 0.
        let ext_init: Vec<u32> = (0..2 * nc).map(|k| if k % 2 == 0 { u32::MAX } else { 0 }).collect();
        let pbuf = uniform(ctx, "cp params", params);
        let pts = storage_init(ctx, "cp points", points);
        let lab = storage_init(ctx, "cp labels", labels);
        let ext = storage_init(ctx, "cp extent", &ext_init);
        let pil = storage_init(ctx, "cp pilots", &pilots_init(nk));
        let keep = storage(ctx, "cp keep", n as u64 * 4);
        let bg = self.kernel.bind_group(ctx, &[&pbuf, &pts, &lab, &ext, &pil, &keep]);
        let g = groups_1d(n as u32);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        ctx.scoped("cp_filter", || -> Result<()> {
            for e in passes(params.shift_steps) {
                self.kernel.dispatch(&mut enc, e, &bg, g)?;
            }
            Ok(())
        })??;
        submit_and_read(ctx, enc, &keep, n)
    }
}
