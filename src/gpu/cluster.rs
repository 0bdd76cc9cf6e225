//! Host side of `shaders/cluster.wgsl` (CPU twin: `src/cpu/cluster.rs::cluster_voxel`).
//! Bindings: 0 params, 1 points, 2 keys, 3 slots, 4 aux, 5 uf, 6 stats.

use glam::Vec4;

use crate::cpu::cluster::VOXEL_FRACTION;
use crate::error::{Error, Result};
use crate::gpu::context::{GpuContext, MAX_GROUPS_PER_DIM, WG_SIZE};
use crate::gpu::kernel::{groups_1d, storage, storage_init, submit_and_read, uniform, Bind, Kernel};
use crate::layout::ClusterParams;

/// Members each `link` invocation scans (keep in sync with the shader).
pub const CHUNK: u32 = 16384;

/// `link`'s y grid: the point's own voxel and the 62 forward offsets (keep in
/// sync with both shaders' `link` grids).
pub const LINK_OFFSETS: u32 = 63;

/// The largest voxel coordinate a key holds per axis (11, 11 and 10 bits).
pub const MAX_CELL: [f32; 3] = [2047.0, 2047.0, 1023.0];

/// The grid's size, for messages.
pub const GRID: &str = "2048 x 2048 x 1024";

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
        let edge = tolerance * VOXEL_FRACTION;
        let inv = 1.0 / edge;
        let far = points.iter().fold([0f32; 3], |m, p| {
            [
                m[0].max((p.x - origin[0]) * inv),
                m[1].max((p.y - origin[1]) * inv),
                m[2].max((p.z - origin[2]) * inv),
            ]
        });
        if (0..3).any(|k| !(far[k].floor() <= MAX_CELL[k])) {
            let far = far
                .map(|f| if f < 1e6 { format!("{f:.0}") } else { format!("{f:.1e}") })
                .join(" x ");
            return Err(Error::Frame(format!(
                "cluster: the cloud spans {far} voxels of κr·{VOXEL_FRACTION} = {edge:e} m (κr = {tolerance:e} m); \
                 the GPU grid holds {GRID}"
            )));
        }
        let table = (2 * n).max(1024).next_power_of_two();
        let params = ClusterParams {
            n_points: n,
            table_size: table,
            origin: [origin[0], origin[1], origin[2], 0.0],
            r2: tolerance * tolerance,
            inv_edge: inv,
            ..Default::default()
        };
        let pbuf = uniform(ctx, "cluster params", &params);
        let pts = storage_init(ctx, "cluster points", points);
        let keys = storage(ctx, "cluster keys", table as u64 * 4);
        let slots = storage(ctx, "cluster slots", 4 * table as u64 * 4);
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
            return Err(Error::Frame(format!(
                "cluster: {} points fell outside the voxel key range",
                st[1]
            )));
        }
        let chunks = st[0].div_ceil(CHUNK).max(1);
        let x = n.div_ceil(WG_SIZE);
        if x > MAX_GROUPS_PER_DIM || chunks > MAX_GROUPS_PER_DIM {
            return Err(Error::Frame(format!("cluster: {n} points exceed one dispatch")));
        }
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        ctx.scoped("cluster: linking", || -> Result<()> {
            self.kernel.dispatch(&mut enc, "link", &bg, (x, LINK_OFFSETS, chunks))?;
            self.kernel.dispatch(&mut enc, "compress", &bg, g)
        })??;
        submit_and_read(ctx, enc, &uf, n as usize)
    }
}
