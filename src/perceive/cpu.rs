//! The CPU backend's whole frame (thesis Figure 3.14), one stage per line:
//! depth → organised cloud → soil plane → soil band, points below it and
//! points outside the CNN's boxes removed in one pass → Euclidean clusters →
//! CP filter → spear models. Every buffer is allocated when the pipeline is
//! built, for the camera's frame size, and reused: in the steady state a
//! frame allocates nothing (`tests/alloc.rs` counts). Its results are the
//! staged reference's ([`super::staged::observe`]) exactly (`tests/pipeline.rs`).

use super::{FrameOutput, PerceiveConfig, StageTimes};
use crate::backend::Backend;
use crate::calib::CameraCalibration;
use crate::cloud::{CloudConfig, CloudStage};
use crate::cpu;
use crate::error::{Error, Result};
use crate::frame::{DepthFrame, OrganisedCloud};
use crate::layout::{PlaneFilterParams, ResidualParams};
use crate::mask::{truth_label_mask, BoxMask};
use crate::soil::{PlaneMethod, RansacWork};
use crate::spear::SpearScratch;

/// The CPU backend's whole frame, allocation-free in the steady state.
pub struct FramePipeline {
    pub cfg: PerceiveConfig,
    cloud: CloudStage,
    ransac: RansacWork,
    /// The residual pass's kept points, each chunk's from the chunk's start
    /// (w: the box tag with a detector's boxes, 1 otherwise), and how many
    /// each chunk kept with their minimum corner.
    staged: Vec<glam::Vec4>,
    counts: Vec<(usize, glam::Vec3A)>,
    rest: Vec<glam::Vec4>,
    /// The kept points' minimum corner (`cpu::cluster::min_corner`).
    origin: [f32; 3],
    /// The detector's boxes by region of the RGB image (`box_tag`'s lookup).
    box_grid: cpu::mask_warp::BoxGrid,
    voxels: cpu::cluster::VoxelWork,
    size: Vec<u32>,
    slot: Vec<u32>,
    /// The kept clusters' (root, size), in cluster order.
    roots: Vec<(u32, u32)>,
    offsets: Vec<u32>,
    members: Vec<u32>,
    /// Per worker thread: the CP filter's kept points and the bands'
    /// scratch (clusters are modelled in parallel, each by one thread).
    workers: Vec<std::sync::Mutex<(Vec<u32>, SpearScratch)>>,
    models: Vec<Option<crate::spear::SpearObservation>>,
    truth_mask: Option<OrganisedCloud>,
    /// The depth camera, for boxes made at an earlier pose (`cpu::residual::mask_pixel`).
    mask_params: ResidualParams,
    out: FrameOutput,
}

impl FramePipeline {
    /// A pipeline for `calib`'s camera, every buffer sized for its frames.
    pub fn new(calib: &CameraCalibration, cloud: &CloudConfig, cfg: PerceiveConfig) -> Result<Self> {
        let n = calib.width as usize * calib.height as usize;
        let c = cfg.cluster.max_size.min(n);
        Ok(FramePipeline {
            cloud: CloudStage::new(&Backend::Cpu, calib, cloud)?,
            ransac: RansacWork::with_capacity(&cfg.soil.ransac, n, false),
            staged: vec![glam::Vec4::ZERO; n],
            counts: Vec::with_capacity(n.div_ceil(32_768)),
            rest: Vec::with_capacity(n),
            origin: [0.0; 3],
            box_grid: cpu::mask_warp::BoxGrid::with_capacity(),
            voxels: cpu::cluster::VoxelWork::with_capacity(n),
            size: Vec::with_capacity(n),
            slot: Vec::with_capacity(n),
            roots: Vec::with_capacity(n / cfg.cluster.min_size.max(1) + 1),
            offsets: Vec::with_capacity(n / cfg.cluster.min_size.max(1) + 2),
            members: Vec::with_capacity(n),
            workers: (0..rayon::current_num_threads().max(1))
                .map(|_| std::sync::Mutex::new((Vec::with_capacity(c), SpearScratch::with_capacity(c))))
                .collect(),
            models: Vec::with_capacity(n / cfg.cluster.min_size.max(1) + 1),
            truth_mask: None,
            mask_params: ResidualParams::default().with_camera(calib),
            out: FrameOutput {
                spears: Vec::with_capacity(n / cfg.cluster.min_size.max(1) + 1),
                ..Default::default()
            },
            cfg,
        })
    }

    /// The last frame's residual points (camera frame, metres), each with
    /// its cluster: 1 + its index in cluster order, 0 outside every kept one.
    pub fn residual_cloud(&self) -> Vec<([f32; 3], u32)> {
        let labels = &self.voxels.labels;
        self.rest
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let slot = labels.get(i).and_then(|&l| self.slot.get(l as usize)).map_or(0, |&s| {
                    if s == u32::MAX {
                        0
                    } else {
                        s + 1
                    }
                });
                ([p.x, p.y, p.z], slot)
            })
            .collect()
    }

    /// What the last frame gave.
    pub fn output(&self) -> &FrameOutput {
        &self.out
    }

    /// One frame, Figure 3.14 top to bottom. The frame runs on one of the
    /// thread pool's workers (one hand-over per frame), so that its stages'
    /// parallel loops split work among the workers without each handing
    /// its work over from outside the pool.
    pub fn run(&mut self, depth: &DepthFrame, mask: &BoxMask) -> Result<&FrameOutput> {
        rayon::scope(|_| self.run_here(depth, mask))?;
        Ok(&self.out)
    }

    fn run_here(&mut self, depth: &DepthFrame, mask: &BoxMask) -> Result<()> {
        let t = std::time::Instant::now();
        self.out.spears.clear();
        (self.out.residual, self.out.clusters) = (0, 0);
        self.out.ms = StageTimes::default();
        // Section 3.2: depth image → organised cloud (camera frame, metres);
        // RANSAC and the residual pass read only its valid points' columns,
        // MHM and the truth's labels the organised cloud.
        let organised = self.cfg.soil.method == PlaneMethod::Mhm || matches!(mask, BoxMask::Labels { .. });
        self.cloud.run_in_place_with(depth, organised)?;
        let t1 = lap(&mut self.out.ms.cloud, t);
        // Sections 3.3.4-3.3.5: the soil plane.
        self.out.plane = self.soil_plane()?;
        let t2 = lap(&mut self.out.ms.plane, t1);
        let Some(plane) = self.out.plane else {
            return Ok(());
        };
        // Sections 3.3 and 3.4: the soil band and what lies below it removed,
        // and everything outside the CNN's boxes (warped into depth space by
        // the homography), in one pass: the thesis' early removal of points.
        self.residual(plane, mask)?;
        let t3 = lap(&mut self.out.ms.residual, t2);
        // Section 3.6: Euclidean clusters.
        self.clusters()?;
        let t4 = lap(&mut self.out.ms.cluster, t3);
        // Sections 3.5.3 and 3.6.1: the CP filter, then a spear model per cluster.
        self.models(plane);
        lap(&mut self.out.ms.models, t4);
        Ok(())
    }

    fn points(&self) -> &[glam::Vec4] {
        self.cloud.cpu_points().unwrap_or(&[])
    }

    fn soil_plane(&mut self) -> Result<Option<[f64; 4]>> {
        let soil = &self.cfg.soil;
        let points = self.cloud.cpu_points().unwrap_or(&[]);
        Ok(match soil.method {
            PlaneMethod::Ransac => {
                let Some(cols) = self.cloud.cpu_valid() else {
                    return Ok(None);
                };
                crate::soil::ransac_columns(&soil.ransac, cols, &mut self.ransac, false).plane
            }
            PlaneMethod::Mhm => {
                crate::soil::mhm_cpu(&soil.mhm, self.cloud.size().0, self.cloud.size().1, points)?.plane
            }
        })
    }

    /// Keep a point when it is valid, outside the soil band and above the
    /// soil (`plane_filter`'s test, then a positive f64 height: the reference's
    /// two steps) and inside the mask (`mask_warp`'s test).
    fn residual(&mut self, plane: [f64; 4], mask: &BoxMask) -> Result<()> {
        use rayon::prelude::*;
        if let BoxMask::Labels { labels, spears } = mask {
            let mut m = self.truth_mask.take().unwrap_or_else(|| OrganisedCloud {
                width: self.cloud.size().0,
                height: self.cloud.size().1,
                points: Vec::new(),
            });
            m.points.clear();
            m.points.extend_from_slice(self.points());
            truth_label_mask(labels, spears, &mut m);
            self.truth_mask = Some(m);
        }
        let band = PlaneFilterParams {
            plane: plane.map(|v| v as f32),
            below: self.cfg.soil.band_below,
            above: self.cfg.soil.band_above,
            mode: 1,
            n_points: 0,
        };
        let n = self.cloud.size().0 as usize * self.cloud.size().1 as usize;
        mask.check(n)?;
        let boxes = match mask {
            BoxMask::Boxes {
                boxes,
                rgb_of,
                margin,
                shift,
            } => {
                self.mask_params.set_shift(*shift);
                self.box_grid.build(boxes, *margin);
                Some((*boxes, *rgb_of))
            }
            _ => None,
        };
        let (mask_params, grid) = (&self.mask_params, &self.box_grid);
        let truth = self
            .truth_mask
            .as_ref()
            .filter(|_| matches!(mask, BoxMask::Labels { .. }));
        // Each run of the cloud's valid points (its columns) writes the
        // points it keeps (w: the tag) from its own start in `staged`, in
        // parallel, with their minimum corner; the runs' kept points are
        // then appended to `rest` in order.
        const CHUNK: usize = crate::compact::CHUNK;
        let Some(cols) = self.cloud.cpu_valid().filter(|c| c.runs() == n.div_ceil(CHUNK)) else {
            return Err(Error::Frame(format!(
                "the CPU frame's valid points are not its cloud's {n}"
            )));
        };
        self.staged[..n]
            .par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, out)| {
                let (mut kept, mut lo) = (0, glam::Vec3A::INFINITY);
                let (xs, ys, zs, idx) = cols.run(c);
                // Valid point k of the run, outside the band.
                let mut visit = |k: usize, p: glam::Vec4| {
                    if !(crate::spear::height_above(&plane, p) > 0.0) {
                        return;
                    }
                    let i = idx[k] as usize;
                    let mut tag = 1;
                    if let Some((boxes, rgb_of)) = boxes {
                        tag = cpu::residual::box_tag_by(mask_params, p, i, rgb_of, |q| grid.tag(boxes, q));
                    } else if let Some(t) = truth {
                        tag = (t.points[i].w != 0.0) as u32;
                    }
                    if tag != 0 {
                        out[kept] = p.truncate().extend(tag as f32);
                        kept += 1;
                        lo = cpu::cluster::corner_min(lo, glam::Vec3A::from_vec4(p));
                    }
                };
                // Four points a test: most are soil, rejected without a
                // branch per point.
                cpu::plane_filter::for_each_outside_band_columns(&band, xs, ys, zs, &mut visit);
                (kept, lo)
            })
            .collect_into_vec(&mut self.counts);
        self.rest.clear();
        let mut lo = glam::Vec3A::INFINITY;
        for (c, &(kept, l)) in self.counts.iter().enumerate() {
            self.rest.extend_from_slice(&self.staged[c * CHUNK..c * CHUNK + kept]);
            lo = cpu::cluster::corner_min(lo, l);
        }
        self.origin = if self.rest.is_empty() { [0.0; 3] } else { lo.to_array() };
        self.out.residual = self.rest.len();
        Ok(())
    }

    /// Label the residual points, keep the clusters within the size limits
    /// and lay their members out cluster by cluster (largest first, ties by
    /// smallest index; members ascending: `clusters_from_labels`' order).
    fn clusters(&mut self) -> Result<()> {
        let cfg = &self.cfg.cluster;
        let n = self.rest.len();
        let origin = self.origin;
        debug_assert_eq!(origin, cpu::cluster::min_corner(&self.rest));
        self.voxels.run(&self.rest, cfg.tolerance, origin)?;
        // The components within the size limits, largest first (ties:
        // smallest root); `slot` is written at every root (every label is
        // one), so it needs no reset.
        self.roots.clear();
        self.roots.extend(
            self.voxels
                .components()
                .iter()
                .filter(|&&(_, size)| (cfg.min_size..=cfg.max_size).contains(&(size as usize))),
        );
        self.roots
            .sort_unstable_by_key(|&(r, size)| (std::cmp::Reverse(size), r));
        if self.slot.len() < n {
            self.slot.resize(n, u32::MAX);
        }
        if self.size.len() < n {
            self.size.resize(n, 0);
        }
        for &(r, _) in self.voxels.components() {
            self.slot[r as usize] = u32::MAX;
        }
        self.offsets.clear();
        let mut acc = 0u32;
        for (k, &(r, size)) in self.roots.iter().enumerate() {
            self.slot[r as usize] = k as u32;
            // Fill cursors start at each cluster's offset (in `size`).
            self.size[r as usize] = acc;
            self.offsets.push(acc);
            acc += size;
        }
        self.offsets.push(acc);
        self.members.clear();
        self.members.resize(acc as usize, 0);
        for (i, &l) in self.voxels.labels.iter().enumerate() {
            if self.slot[l as usize] != u32::MAX {
                let c = &mut self.size[l as usize];
                self.members[*c as usize] = i as u32;
                *c += 1;
            }
        }
        self.out.clusters = self.roots.len();
        Ok(())
    }

    /// The CP filter, then a spear model, per cluster: clusters in
    /// parallel, each on one thread with that thread's buffers; the models
    /// kept in cluster order.
    fn models(&mut self, plane: [f64; 4]) {
        use rayon::prelude::*;
        let (cfg, rest, members, offsets, workers) =
            (&self.cfg, &self.rest, &self.members, &self.offsets, &self.workers);
        (0..self.roots.len())
            .into_par_iter()
            .with_max_len(1)
            .map(|k| {
                let members = &members[offsets[k] as usize..offsets[k + 1] as usize];
                let slot = rayon::current_thread_index().unwrap_or(0) % workers.len();
                // Each thread locks its own slot: never contended, never
                // poisoned but by a panic, whose buffers are reset anyway.
                // What runs under the lock has no parallel loop of its own
                // (one could steal another cluster onto this thread while
                // the slot is held, and wait on it for ever).
                let mut guard = workers[slot].lock().unwrap_or_else(|e| e.into_inner());
                let (kept, scratch) = &mut *guard;
                let kept: &[u32] = if cfg.no_cp_filter {
                    members
                } else {
                    crate::spear::cp_filter_with(&cfg.cp_filter, plane, rest, members, scratch, kept);
                    kept
                };
                crate::spear::spear_model_with(&cfg.model, plane, rest, kept, k, scratch)
            })
            .collect_into_vec(&mut self.models);
        self.out.spears.extend(self.models.drain(..).flatten());
        crate::spear::stack_fragments(&cfg.model, &mut self.out.spears);
    }
}

/// Store the milliseconds since `t` in `slot`; return now.
fn lap(slot: &mut f64, t: std::time::Instant) -> std::time::Instant {
    let now = std::time::Instant::now();
    *slot = (now - t).as_secs_f64() * 1e3;
    now
}
