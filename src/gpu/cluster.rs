//! Host side of `shaders/cluster.wgsl` (CPU twin: `src/cpu/cluster.rs::cluster_voxel`).
//! Bindings: 0 params, 1 points, 2 keys, 3 slots, 4 aux, 5 uf, 6 stats.

use glam::Vec4;

use crate::error::{Error, Result};
use crate::gpu::context::{GpuContext, MAX_GROUPS_PER_DIM, WG_SIZE};
use crate::gpu::kernel::{groups_1d, storage, storage_init, submit_and_read, uniform, Bind, Kernel};
use crate::layout::ClusterParams;

/// Members each `link` invocation scans (keep in sync with the shader).
pub const CHUNK: u32 = 2048;

/// The largest voxel coordinate a key can hold (10 bits per axis, one spare for neighbours).
pub const MAX_CELL: f32 = 1022.0;

pub struct Cluster {
    pub kernel: Kernel,
}

impl Cluster {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(Cluster {
            kernel: Kernel::new(
                ctx,
                "cluster",
                &[Uniform, Read, ReadWrite, ReadWrite, ReadWrite, ReadWrite, ReadWrite],
                &["init", "insert", "scan", "scatter", "link", "compress"],
            )?,
        })
    }

    /// Label of every point: the smallest index of its cluster (as the CPU twin).
    pub fn labels(&self, ctx: &GpuContext, points: &[Vec4], tolerance: f32, origin: [f32; 3]) -> Result<Vec<u32>> {
        let n = points.len() as u32;
        if n == 0 {
            return Ok(Vec::new());
        }
        if !(tolerance > 0.0) {
            return Err(Error::Config(format!("cluster tolerance {tolerance} must be positive")));
        }
        let inv = 1.0 / tolerance;
        let far = points.iter().fold(0f32, |m, p| {
            m.max((p.x - origin[0]) * inv)
                .max((p.y - origin[1]) * inv)
                .max((p.z - origin[2]) * inv)
        });
        if far.floor() > MAX_CELL {
            return Err(Error::Gpu(format!(
                "cluster: the cloud spans {far:.0} voxels of {tolerance} m; the GPU voxel keys hold {MAX_CELL}"
            )));
        }
        let table = (2 * n).max(1024).next_power_of_two();
        let params = ClusterParams {
            n_points: n,
            table_size: table,
            origin: [origin[0], origin[1], origin[2], 0.0],
            r2: tolerance * tolerance,
            inv_tol: inv,
            ..Default::default()
        };
        let pbuf = uniform(ctx, "cluster params", &params);
        let pts = storage_init(ctx, "cluster points", points);
        let keys = storage(ctx, "cluster keys", table as u64 * 4);
        let slots = storage(ctx, "cluster slots", 3 * table as u64 * 4);
        let aux = storage(ctx, "cluster aux", 2 * n as u64 * 4);
        let uf = storage(ctx, "cluster uf", 2 * n as u64 * 4);
        let stats = storage(ctx, "cluster stats", 16);
        let bg = self
            .kernel
            .bind_group(ctx, &[&pbuf, &pts, &keys, &slots, &aux, &uf, &stats]);
        let g = groups_1d(n);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        ctx.scoped("cluster: hashing", || -> Result<()> {
            self.kernel.dispatch(&mut enc, "init", &bg, g)?;
            self.kernel.dispatch(&mut enc, "insert", &bg, g)?;
            self.kernel.dispatch(&mut enc, "scan", &bg, (1, 1, 1))?;
            self.kernel.dispatch(&mut enc, "scatter", &bg, g)
        })??;
        let st: Vec<u32> = submit_and_read(ctx, enc, &stats, 2)?;
        if st[1] > 0 {
            return Err(Error::Gpu(format!(
                "cluster: {} points fell outside the voxel key range",
                st[1]
            )));
        }
        let chunks = st[0].div_ceil(CHUNK).max(1);
        let x = n.div_ceil(WG_SIZE);
        if x > MAX_GROUPS_PER_DIM || chunks > MAX_GROUPS_PER_DIM {
            return Err(Error::Gpu(format!("cluster: {n} points exceed one dispatch")));
        }
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        ctx.scoped("cluster: linking", || -> Result<()> {
            self.kernel.dispatch(&mut enc, "link", &bg, (x, 27, chunks))?;
            self.kernel.dispatch(&mut enc, "compress", &bg, g)
        })??;
        submit_and_read(ctx, enc, &uf, n as usize)
    }
}
