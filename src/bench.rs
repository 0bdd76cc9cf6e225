//! Per-stage timings for `asparagus-vision bench` and `cargo bench`.
//!
//! Times are wall-clock per call, median and minimum over the iterations,
//! after warm-up. A GPU row times upload + dispatch + wait for completion
//! (no readback: the pipeline keeps data on the GPU between stages).

use std::time::Instant;

use serde::Serialize;

use crate::calib::{CameraCalibration, Distortion};
use crate::config::CloudConfig;
use crate::error::Result;
use crate::frame::DepthFrame;
use crate::pipeline::{Backend, CloudStage};
use crate::rng;

/// One line of the bench table (the DESIGN.md contract's keys, and the frame size).
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub stage: String,
    pub backend: String,
    pub adapter: String,
    pub width: u32,
    pub height: u32,
    pub iterations: usize,
    pub ms_median: f64,
    pub ms_min: f64,
    pub fps: f64,
}

impl BenchRow {
    /// A row from its stage, backend, adapter, size and (median, min) milliseconds.
    pub fn new(
        stage: &str,
        backend: &str,
        adapter: String,
        size: (u32, u32),
        iterations: usize,
        ms: (f64, f64),
    ) -> Self {
        BenchRow {
            stage: stage.into(),
            backend: backend.into(),
            adapter,
            width: size.0,
            height: size.1,
            iterations,
            ms_median: ms.0,
            ms_min: ms.1,
            fps: 1e3 / ms.0,
        }
    }
}

/// Median and minimum milliseconds of `iters` calls of `f`, after `warmup` calls.
pub fn time_ms(warmup: usize, iters: usize, mut f: impl FnMut() -> Result<()>) -> Result<(f64, f64)> {
    for _ in 0..warmup {
        f()?;
    }
    let mut ms = Vec::with_capacity(iters.max(1));
    for _ in 0..iters.max(1) {
        let t = Instant::now();
        f()?;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    Ok((ms[ms.len() / 2], ms[0]))
}

/// A pinhole camera of `width x height` with a ~70° horizontal field of view
/// (Kinect v2-like), for synthetic frames of any size.
pub fn synthetic_camera(width: u32, height: u32) -> CameraCalibration {
    let f = width as f64 / (2.0 * 35f64.to_radians().tan());
    CameraCalibration {
        name: format!("synthetic {width}x{height}, 70° HFOV"),
        width,
        height,
        fx: f,
        fy: f,
        cx: (width as f64 - 1.0) / 2.0,
        cy: (height as f64 - 1.0) / 2.0,
        depth_scale: 0.001,
        distortion: Distortion::default(),
    }
}

/// A seeded synthetic depth frame: a tilted floor 0.6-2 m away, noise of a few
/// millimetres, and about 3 % of pixels without a return.
pub fn synthetic_depth(width: u32, height: u32, seed: u64) -> DepthFrame {
    let n = width as usize * height as usize;
    let data = (0..n)
        .map(|i| {
            let v = (i / width.max(1) as usize) as f64 / height.max(1) as f64;
            if rng::uniform(seed, 2 * i as u64) < 0.03 {
                0
            } else {
                let z = 2000.0 - 1400.0 * v + 6.0 * (rng::uniform(seed, 2 * i as u64 + 1) - 0.5);
                z as u16
            }
        })
        .collect();
    DepthFrame {
        width,
        height,
        data,
        timestamp: 0.0,
    }
}

/// Time `depth_to_points` on one backend.
pub fn bench_depth_to_points(backend: &Backend, width: u32, height: u32, iters: usize) -> Result<BenchRow> {
    let calib = synthetic_camera(width, height);
    let frame = synthetic_depth(width, height, 7);
    let mut stage = CloudStage::new(backend, &calib, &CloudConfig::default())?;
    let (ms_median, ms_min) = time_ms(3, iters, || stage.run_in_place(&frame))?;
    Ok(BenchRow::new(
        "depth_to_points",
        backend.name(),
        backend.adapter(),
        (width, height),
        iters,
        (ms_median, ms_min),
    ))
}

/// Frames for the whole-pipeline bench: `(camera, depth frames, boxes per
/// frame and the depth → RGB table)`. 640x480 is the three
/// vendored OpenNI frames (real data, no RGB boxes: every pixel may hold a
/// spear); any other size is `field-nz` (range noise and flying pixels on)
/// through a Kinect v2 scaled to it, masked by the `thesis` simulated
/// detector's boxes above C_t 0.94 warped through the scene's homography.
#[allow(clippy::type_complexity)]
pub fn pipeline_frames(
    width: u32,
    height: u32,
    n: usize,
) -> Result<(
    CameraCalibration,
    Vec<DepthFrame>,
    Option<(Vec<Vec<glam::Vec4>>, Vec<glam::Vec2>)>,
)> {
    if (width, height) == (640, 480) {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let calib = CameraCalibration::load(&root.join("calibration/openni_525.toml"))?;
        let dir = root.join("data/depth_frames/pcl_openni_2012");
        let mut frames = Vec::new();
        for stamp in ["142255.814212", "142256.068683", "142256.332395"] {
            frames.push(crate::io::depth_image::read_depth_for(
                &dir.join(format!("frame_20121214T{stamp}_depth.tiff")),
                &calib,
            )?);
        }
        return Ok((calib, frames, None));
    }
    let calib = scaled_kinect(width, height);
    let sim = crate::sim::Simulator::with_cameras(
        crate::sim::Profile::parse("field-nz")?,
        crate::sim::TofConfig::default(),
        1,
        n * 10,
        calib.clone(),
        crate::sim::rgb_camera(),
    )?;
    let rgb_of = crate::cpu::mask_warp::rgb_table(&sim.homography, width, height)?;
    let mut det = crate::detect::sim::SimDetector::new("thesis")?;
    let (mut frames, mut boxes) = (Vec::new(), Vec::new());
    for i in 0..n {
        let f = sim.frame(i * 10);
        boxes.push(crate::engine::detector_boxes(&mut det, &f, 1, 0.94)?);
        frames.push(f.depth);
    }
    Ok((calib, frames, Some((boxes, rgb_of))))
}

/// Time the CPU backend's whole frame ([`crate::pipeline::FramePipeline`]:
/// depth → cloud → plane → band, below-soil and mask removal → clusters →
/// CP filter → models; the detector's boxes are made beforehand) with the
/// engine's configuration (`Config::spear_pipeline().for_field()`), cycling
/// through [`pipeline_frames`]. Rows:
/// `pipeline` (the whole frame) and `pipeline/STAGE` (each stage's median).
/// On the GPU backend the frame is [`crate::gpu::frame::GpuFramePipeline`]
/// (upload, one submission, one readback of the spear models): the
/// `pipeline` row is wall clock; the `pipeline/STAGE` rows are GPU
/// timestamps, given where the adapter has timestamp queries.
pub fn bench_pipeline(
    cfg: &crate::config::Config,
    backend: &Backend,
    width: u32,
    height: u32,
    iters: usize,
) -> Result<Vec<BenchRow>> {
    use crate::pipeline::{BoxMask, FramePipeline};
    let (calib, frames, boxes) = pipeline_frames(width, height, 8)?;
    let mut stages: Vec<[f64; 5]> = Vec::with_capacity(iters + 8);
    enum Pipe {
        Cpu(Box<FramePipeline>),
        Gpu(Box<crate::gpu::frame::GpuFramePipeline>),
    }
    let spc = cfg.spear_pipeline().for_field();
    let (mut pipe, per_stage) = match backend {
        Backend::Gpu(ctx) => (
            Pipe::Gpu(Box::new(crate::gpu::frame::GpuFramePipeline::new(
                ctx.clone(),
                &calib,
                &cfg.cloud,
                spc,
                cfg.gpu.max_clusters,
            )?)),
            ctx.timestamps,
        ),
        Backend::Cpu => (Pipe::Cpu(Box::new(FramePipeline::new(&calib, &cfg.cloud, spc)?)), true),
    };
    let mut k = 0;
    let whole = time_ms(frames.len(), iters, || {
        let i = k % frames.len();
        k += 1;
        let mask = match &boxes {
            Some((b, rgb_of)) => BoxMask::Boxes {
                boxes: &b[i],
                rgb_of,
                margin: 4.0,
                shift: [0.0; 3],
            },
            None => BoxMask::None,
        };
        let m = match &mut pipe {
            Pipe::Cpu(p) => p.run(&frames[i], &mask)?.ms,
            Pipe::Gpu(p) => p.run(&frames[i], &mask)?.ms,
        };
        stages.push([m.cloud, m.plane, m.residual, m.cluster, m.models]);
        Ok(())
    })?;
    Ok(stage_rows(
        backend.name(),
        backend.adapter(),
        (width, height),
        iters,
        whole,
        &stages,
        per_stage,
    ))
}

/// The `pipeline` row and, when `per_stage`, a `pipeline/STAGE` row per
/// stage (medians over the timed frames: the warm-up's are dropped).
fn stage_rows(
    backend: &str,
    adapter: String,
    (width, height): (u32, u32),
    iters: usize,
    whole: (f64, f64),
    stages: &[[f64; 5]],
    per_stage: bool,
) -> Vec<BenchRow> {
    let stages = &stages[stages.len().saturating_sub(iters)..];
    let mut rows = vec![BenchRow::new(
        "pipeline",
        backend,
        adapter.clone(),
        (width, height),
        iters,
        whole,
    )];
    if !per_stage {
        return rows;
    }
    for (j, name) in ["cloud", "plane", "residual", "cluster", "models"].iter().enumerate() {
        let mut v: Vec<f64> = stages.iter().map(|s| s[j]).collect();
        v.sort_by(f64::total_cmp);
        if v.is_empty() {
            continue;
        }
        rows.push(BenchRow::new(
            &format!("pipeline/{name}"),
            backend,
            adapter.clone(),
            (width, height),
            iters,
            (v[v.len() / 2], v[0]),
        ));
    }
    rows
}

/// Time the simulator: one 512x424 depth frame (with ToF effects) plus one
/// 576x360 RGB frame of `field-nz` per call (`width`/`height` are ignored).
pub fn bench_sim(iters: usize) -> Result<BenchRow> {
    let profile = crate::sim::Profile::parse("field-nz")?;
    let sim = crate::sim::Simulator::new(profile, crate::sim::TofConfig::default(), 1, iters + 3)?;
    let mut k = 0;
    let (ms_median, ms_min) = time_ms(3, iters, || {
        std::hint::black_box(sim.frame(k));
        k += 1;
        Ok(())
    })?;
    Ok(BenchRow::new(
        "sim",
        "cpu",
        format!("cpu ({} threads)", rayon::current_num_threads()),
        (512, 424),
        iters,
        (ms_median, ms_min),
    ))
}

/// A Kinect v2 with its image scaled to `width x height` (the Kinect itself at 512x424).
pub fn scaled_kinect(width: u32, height: u32) -> CameraCalibration {
    let k = crate::sim::kinect_v2();
    if (width, height) == (k.width, k.height) {
        return k;
    }
    let (sx, sy) = (width as f64 / k.width as f64, height as f64 / k.height as f64);
    CameraCalibration {
        name: format!("Kinect v2 scaled to {width}x{height}"),
        width,
        height,
        fx: k.fx * sx,
        fy: k.fy * sy,
        cx: (k.cx + 0.5) * sx - 0.5,
        cy: (k.cy + 0.5) * sy - 0.5,
        ..k
    }
}

/// The cloud a plane benchmark runs on: 512x424 is a simulated `field-nz`
/// frame (Kinect v2), 640x480 the vendored OpenNI frame (real data), any
/// other size the same `field-nz` scene through a Kinect v2 scaled to it.
pub fn bench_cloud(width: u32, height: u32) -> Result<crate::frame::OrganisedCloud> {
    let (calib, frame) = match (width, height) {
        (512, 424) => {
            let sim = crate::sim::Simulator::new(
                crate::sim::Profile::parse("field-nz")?,
                crate::sim::TofConfig::default(),
                1,
                1,
            )?;
            (crate::sim::kinect_v2(), sim.frame(0).depth)
        }
        (640, 480) => {
            let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
            let calib = CameraCalibration::load(&root.join("calibration/openni_525.toml"))?;
            let f = crate::io::depth_image::read_depth_for(
                &root.join("data/depth_frames/pcl_openni_2012/frame_20121214T142256.332395_depth.tiff"),
                &calib,
            )?;
            (calib, f)
        }
        _ => {
            // The field-nz scene through a Kinect v2 scaled to the size.
            let calib = scaled_kinect(width, height);
            let sim = crate::sim::Simulator::with_cameras(
                crate::sim::Profile::parse("field-nz")?,
                crate::sim::TofConfig::default(),
                1,
                1,
                calib.clone(),
                crate::sim::rgb_camera(),
            )?;
            let f = sim.depth_frame(0);
            (calib, f)
        }
    };
    CloudStage::new(&Backend::Cpu, &calib, &CloudConfig::default())?.run(&frame)
}

/// Time a soil stage: `ransac`, `mhm` (whole finders) or `plane_filter`
/// (remove the band of the RANSAC plane and compact the rest).
pub fn bench_soil(stage: &str, backend: &Backend, width: u32, height: u32, iters: usize) -> Result<BenchRow> {
    bench_soil_on(stage, backend, &bench_cloud(width, height)?, iters)
}

/// [`bench_soil`] on a given cloud (the row's size is the cloud's).
pub fn bench_soil_on(
    stage: &str,
    backend: &Backend,
    cloud: &crate::frame::OrganisedCloud,
    iters: usize,
) -> Result<BenchRow> {
    use crate::soil::{self, PlaneMethod, SoilConfig};
    let (width, height) = (cloud.width, cloud.height);
    let cfg = SoilConfig::default();
    let (ms_median, ms_min) = match stage {
        "ransac" | "mhm" => {
            let m = if stage == "ransac" {
                PlaneMethod::Ransac
            } else {
                PlaneMethod::Mhm
            };
            match backend {
                Backend::Cpu if m == PlaneMethod::Ransac => {
                    // As the frame pipeline runs it: buffers reused frame after frame.
                    let mut w = soil::RansacWork::with_capacity(&cfg.ransac, cloud.points.len());
                    time_ms(2, iters, || {
                        std::hint::black_box(soil::ransac_with(&cfg.ransac, &cloud.points, &mut w));
                        Ok(())
                    })?
                }
                Backend::Cpu => time_ms(2, iters, || soil::fit_plane(backend, m, &cfg, cloud).map(|_| ()))?,
                Backend::Gpu(ctx) => {
                    let k = crate::gpu::soil::SoilKernels::new(ctx)?;
                    time_ms(2, iters, || match m {
                        PlaneMethod::Ransac => k.ransac(ctx, &cfg.ransac, &cloud.points).map(|_| ()),
                        PlaneMethod::Mhm => k
                            .mhm(ctx, &cfg.mhm, cloud.width, cloud.height, &cloud.points)
                            .map(|_| ()),
                    })?
                }
            }
        }
        _ => {
            let plane = soil::ransac_cpu(&cfg.ransac, &cloud.points)
                .plane
                .ok_or_else(|| crate::Error::Frame("bench cloud has no plane".into()))?;
            let params = crate::layout::PlaneFilterParams {
                plane: plane.map(|v| v as f32),
                below: cfg.band_below,
                above: cfg.band_above,
                mode: 1,
                n_points: cloud.points.len() as u32,
            };
            match backend {
                Backend::Cpu => {
                    let (mut p, mut i) = (Vec::new(), Vec::new());
                    time_ms(2, iters, || {
                        crate::cpu::plane_filter::plane_filter(&params, &cloud.points, &mut p, &mut i);
                        Ok(())
                    })?
                }
                Backend::Gpu(ctx) => {
                    let k = crate::gpu::plane_filter::PlaneFilter::new(ctx)?;
                    let input = crate::gpu::kernel::storage_init(ctx, "bench cloud", &cloud.points);
                    let b = k.buffers(ctx, &params, &input);
                    time_ms(2, iters, || {
                        let mut enc = ctx.device.create_command_encoder(&Default::default());
                        k.dispatch(&mut enc, &b)?;
                        ctx.submit(enc.finish());
                        ctx.wait()
                    })?
                }
            }
        }
    };
    Ok(BenchRow::new(
        stage,
        backend.name(),
        backend.adapter(),
        (width, height),
        iters,
        (ms_median, ms_min),
    ))
}

/// Time Euclidean clustering (tolerance 0.02 m, 100..25000) of the points
/// farther than 0.01 m from `plane` (the RANSAC plane when `None`); only the
/// clustering is timed, as PCL's kd-tree build + extraction is in `scripts/peers/run`.
pub fn bench_cluster_on(
    backend: &Backend,
    cloud: &crate::frame::OrganisedCloud,
    plane: Option<[f64; 4]>,
    iters: usize,
) -> Result<BenchRow> {
    let plane = match plane {
        Some(p) => p,
        None => crate::soil::ransac_cpu(&Default::default(), &cloud.points)
            .plane
            .ok_or_else(|| crate::Error::Frame("bench cloud has no plane".into()))?,
    };
    let rest = crate::cluster::outside_plane(&cloud.points, plane, 0.01);
    let cfg = crate::cluster::ClusterConfig::default();
    let mut work = crate::cpu::cluster::VoxelWork::with_capacity(rest.len());
    let (ms_median, ms_min) = time_ms(1, iters, || {
        crate::cluster::extract_with(backend, &cfg, &rest, &mut work).map(|_| ())
    })?;
    Ok(BenchRow::new(
        "cluster",
        backend.name(),
        backend.adapter(),
        (rest.len() as u32, 1),
        iters,
        (ms_median, ms_min),
    ))
}

/// Time one soil kernel alone on the valid points (or the grid) of `cloud`:
/// `ransac_hypotheses`, `ransac_score` (with the selection), `plane_fit`,
/// `mhm_normals` or `mhm_group`. GPU rows time dispatch + wait on inputs
/// already on the GPU; CPU rows time the backend's code for the same step.
pub fn bench_kernel_on(
    stage: &str,
    backend: &Backend,
    cloud: &crate::frame::OrganisedCloud,
    iters: usize,
) -> Result<BenchRow> {
    use crate::cpu;
    use crate::gpu::kernel::{storage, storage_init, uniform};
    use crate::layout::{Hypothesis, PlaneFitParams};
    let cfg = crate::soil::SoilConfig::default();
    let pts = crate::soil::valid_points(&cloud.points);
    let rp = crate::soil::ransac_params(&cfg.ransac, pts.len());
    let h = cfg.ransac.hypotheses as usize;
    let mut hyps = vec![Hypothesis::default(); h];
    cpu::ransac_hypotheses::ransac_hypotheses(&rp, &pts, &mut hyps);
    let best = cpu::ransac_score::score_and_select(&rp, &pts, &hyps).map_or(0, |b| b.0) as usize;
    let mp = crate::soil::mhm_params(&cfg.mhm, cloud.width, cloud.height);
    let ns = mp.n_samples() as usize;
    let (mut normals, mut samples) = (vec![glam::Vec4::ZERO; ns], vec![glam::Vec4::ZERO; ns]);
    cpu::mhm_normals::mhm_normals(&mp, &cloud.points, &mut normals, &mut samples);
    let (ms_median, ms_min) = match backend {
        Backend::Cpu => match stage {
            "ransac_hypotheses" => time_ms(2, iters, || {
                cpu::ransac_hypotheses::ransac_hypotheses(&rp, &pts, &mut hyps);
                Ok(())
            })?,
            "ransac_score" => time_ms(2, iters, || {
                std::hint::black_box(cpu::ransac_score::score_and_select(&rp, &pts, &hyps));
                Ok(())
            })?,
            "plane_fit" => {
                let mut parts = Vec::new();
                time_ms(2, iters, || {
                    cpu::plane_fit::plane_fit(&hyps[best], &pts, &mut parts);
                    Ok(())
                })?
            }
            "mhm_normals" => time_ms(2, iters, || {
                cpu::mhm_normals::mhm_normals(&mp, &cloud.points, &mut normals, &mut samples);
                Ok(())
            })?,
            _ => {
                let mut counts = vec![0u32; ns];
                time_ms(2, iters, || {
                    cpu::mhm_group::mhm_group(&mp, &normals, &samples, &mut counts);
                    Ok(())
                })?
            }
        },
        Backend::Gpu(ctx) => {
            let k = crate::gpu::soil::SoilKernels::new(ctx)?;
            let pb = storage_init(ctx, "bench points", &pts);
            let cb = storage_init(ctx, "bench cloud", &cloud.points);
            let rpu = uniform(ctx, "bench ransac params", &rp);
            let hb = storage_init(ctx, "bench hypotheses", &hyps);
            let counts = storage(ctx, "bench counts", (h.max(ns) * 4) as u64);
            let costs = storage(ctx, "bench costs", (h * 4) as u64);
            let bestb = storage(ctx, "bench best", 16);
            let plane = storage_init(ctx, "bench plane", &[hyps[best]]);
            let fpu = uniform(
                ctx,
                "bench fit params",
                &PlaneFitParams {
                    n_points: pts.len() as u32,
                    ..Default::default()
                },
            );
            let parts = storage(ctx, "bench partials", (pts.len().div_ceil(256) * 48) as u64);
            let mpu = uniform(ctx, "bench mhm params", &mp);
            let nb = storage_init(ctx, "bench normals", &normals);
            let sb = storage_init(ctx, "bench samples", &samples);
            let run = |f: &dyn Fn(&mut wgpu::CommandEncoder) -> Result<()>| -> Result<()> {
                let mut enc = ctx.device.create_command_encoder(&Default::default());
                f(&mut enc)?;
                ctx.submit(enc.finish());
                ctx.wait()
            };
            match stage {
                "ransac_hypotheses" => {
                    let bg = k.hypotheses.kernel.bind_group(ctx, &[&rpu, &pb, &hb]);
                    time_ms(2, iters, || run(&|e| k.hypotheses.dispatch(e, &bg, h as u32)))?
                }
                "ransac_score" => {
                    let bg = k
                        .score
                        .kernel
                        .bind_group(ctx, &[&rpu, &pb, &hb, &counts, &costs, &bestb, &plane]);
                    time_ms(2, iters, || {
                        run(&|e| {
                            e.clear_buffer(&counts, 0, None);
                            e.clear_buffer(&costs, 0, None);
                            k.score.dispatch(e, &bg, rp.scored_points(), h as u32)
                        })
                    })?
                }
                "plane_fit" => {
                    let bg = k.fit.kernel.bind_group(ctx, &[&fpu, &plane, &pb, &parts]);
                    time_ms(2, iters, || run(&|e| k.fit.dispatch(e, &bg, pts.len() as u32)))?
                }
                "mhm_normals" => {
                    let bg = k.normals.kernel.bind_group(ctx, &[&mpu, &cb, &nb, &sb]);
                    time_ms(2, iters, || run(&|e| k.normals.dispatch(e, &bg, ns as u32)))?
                }
                _ => {
                    let bg = k.group.kernel.bind_group(ctx, &[&mpu, &nb, &sb, &counts]);
                    time_ms(2, iters, || {
                        run(&|e| {
                            e.clear_buffer(&counts, 0, None);
                            k.group.dispatch(e, &bg, ns as u32)
                        })
                    })?
                }
            }
        }
    };
    Ok(BenchRow::new(
        stage,
        backend.name(),
        backend.adapter(),
        (cloud.width, cloud.height),
        iters,
        (ms_median, ms_min),
    ))
}

/// The clusters of `cloud` after its RANSAC plane is removed: (plane, points
/// left, cluster label of each, number of clusters).
/// A frame cut into clusters: (soil plane, points left, the clusters'
/// indices, the cluster label of each point, u32::MAX for none).
pub type Clustered = ([f64; 4], Vec<glam::Vec4>, Vec<Vec<u32>>, Vec<u32>);

/// The clusters (at least `min_size` points, tolerance 0.02 m) of `cloud`
/// after its RANSAC plane and everything below a 2 cm band are removed: the
/// input of the spear kernels, for their bench rows and their tests.
pub fn clustered(cloud: &crate::frame::OrganisedCloud, min_size: usize) -> Result<Clustered> {
    let plane = crate::soil::ransac_cpu(&Default::default(), &cloud.points)
        .plane
        .ok_or_else(|| crate::Error::Frame("no soil plane in the frame".into()))?;
    let (rest, _) = crate::soil::remove_plane_cpu(plane, 1.0, 0.02, &cloud.points);
    let cfg = crate::cluster::ClusterConfig {
        tolerance: 0.02,
        min_size,
        max_size: 1_000_000,
    };
    let clusters = crate::cluster::extract(&Backend::Cpu, &cfg, &rest)?;
    let mut labels = vec![u32::MAX; rest.len()];
    for (c, idx) in clusters.iter().enumerate() {
        for &i in idx {
            labels[i as usize] = c as u32;
        }
    }
    Ok((plane, rest, clusters, labels))
}

/// Time `cp_filter` or `spear_model` over every cluster of `cloud` at once
/// (the kernels and their f32 CPU twins).
pub fn bench_spear_kernel_on(
    stage: &str,
    backend: &Backend,
    cloud: &crate::frame::OrganisedCloud,
    iters: usize,
) -> Result<BenchRow> {
    let (plane, rest, clusters, labels) = clustered(cloud, 15)?;
    let nc = clusters.len();
    let cp = crate::spear::CpFilterConfig::default();
    let cpp = cp.params(plane, rest.len(), nc);
    let smp = crate::spear::SpearModelConfig::default().params(plane, rest.len(), nc);
    let ms = match (backend, stage) {
        (Backend::Cpu, "cp_filter") => {
            let mut keep = vec![0u32; rest.len()];
            time_ms(2, iters, || {
                crate::cpu::cp_filter::cp_filter(&cpp, &rest, &labels, &mut keep);
                Ok(())
            })?
        }
        (Backend::Cpu, _) => {
            let mut out = vec![crate::layout::SpearOut::default(); nc];
            time_ms(2, iters, || {
                crate::cpu::spear_model::spear_model(&smp, &rest, &labels, &mut out);
                Ok(())
            })?
        }
        (Backend::Gpu(ctx), "cp_filter") => {
            let k = crate::gpu::cp_filter::CpFilter::new(ctx)?;
            time_ms(2, iters, || k.keep(ctx, &cpp, &rest, &labels).map(|_| ()))?
        }
        (Backend::Gpu(ctx), _) => {
            let k = crate::gpu::spear_model::SpearModel::new(ctx)?;
            time_ms(2, iters, || k.models(ctx, &smp, &rest, &labels).map(|_| ()))?
        }
    };
    Ok(BenchRow::new(
        stage,
        backend.name(),
        backend.adapter(),
        (cloud.width, cloud.height),
        iters,
        ms,
    ))
}

/// Time `mask_warp` on a `width x height` frame with 24 boxes.
pub fn bench_mask_warp(backend: &Backend, width: u32, height: u32, iters: usize) -> Result<BenchRow> {
    let cloud = CloudStage::new(&Backend::Cpu, &synthetic_camera(width, height), &CloudConfig::default())?
        .run(&synthetic_depth(width, height, 7))?;
    let h = [[0.9, 0.02, 10.0], [-0.01, 0.9, 12.0], [1e-5, 2e-5, 1.0]];
    let table = crate::cpu::mask_warp::rgb_table(&h, width, height)?;
    let boxes: Vec<glam::Vec4> = (0..24)
        .map(|k| {
            let (x, y) = (
                rng::uniform(3, 2 * k) as f32 * width as f32,
                rng::uniform(3, 2 * k + 1) as f32 * height as f32,
            );
            glam::Vec4::new(x, y, x + 20.0, y + 80.0)
        })
        .collect();
    let params = crate::layout::MaskWarpParams {
        n_pixels: width * height,
        n_boxes: boxes.len() as u32,
        margin: 4.0,
        _pad: 0,
    };
    let ms = match backend {
        Backend::Cpu => {
            let mut out = vec![glam::Vec4::ZERO; cloud.points.len()];
            time_ms(3, iters, || {
                crate::cpu::mask_warp::mask_warp(&params, &table, &boxes, &cloud.points, &mut out)
            })?
        }
        Backend::Gpu(ctx) => {
            let k = crate::gpu::mask_warp::MaskWarp::new(ctx)?;
            time_ms(3, iters, || {
                k.run(ctx, &params, &table, &boxes, &cloud.points).map(|_| ())
            })?
        }
    };
    Ok(BenchRow::new(
        "mask_warp",
        backend.name(),
        backend.adapter(),
        (width, height),
        iters,
        ms,
    ))
}

/// Time the ONNX detector on one simulated RGB frame (CPU execution
/// provider). `model` defaults to the committed test model, which measures
/// the ONNX Runtime path (resize, tensor, run, parse), not a Faster R-CNN.
pub fn bench_detector(model: Option<&std::path::Path>, iters: usize) -> Result<BenchRow> {
    use crate::detect::BoxSource;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let path = model.map_or_else(|| root.join("models/test_detector.onnx"), |p| p.to_path_buf());
    let mut det = crate::detect::onnx::OnnxDetector::new(crate::detect::onnx::OnnxConfig {
        model: path.clone(),
        ..Default::default()
    })?;
    let sim = crate::sim::Simulator::new(
        crate::sim::Profile::parse("field-nz")?,
        crate::sim::TofConfig::default(),
        1,
        1,
    )?;
    let rgb = sim.frame(0).rgb;
    let ms = time_ms(2, iters, || det.detect(&rgb, None).map(|_| ()))?;
    Ok(BenchRow::new(
        "detector",
        "cpu",
        format!("onnxruntime ({})", path.display()),
        (rgb.width, rgb.height),
        iters,
        ms,
    ))
}

/// The per-kernel stages of the soil plane.
pub const SOIL_KERNELS: &[&str] = &[
    "ransac_hypotheses",
    "ransac_score",
    "plane_fit",
    "mhm_normals",
    "mhm_group",
];

/// The stages `bench --stage` knows.
pub const STAGES: &[&str] = &[
    "pipeline",
    "depth_to_points",
    "sim",
    "ransac",
    "mhm",
    "plane_filter",
    "cluster",
    "ransac_hypotheses",
    "ransac_score",
    "plane_fit",
    "mhm_normals",
    "mhm_group",
    "cp_filter",
    "spear_model",
    "mask_warp",
    "detector",
];

/// Run one named stage.
pub fn bench_stage(stage: &str, backend: &Backend, width: u32, height: u32, iters: usize) -> Result<BenchRow> {
    match stage {
        "depth_to_points" => bench_depth_to_points(backend, width, height, iters),
        "sim" => bench_sim(iters),
        "ransac" | "mhm" | "plane_filter" => bench_soil(stage, backend, width, height, iters),
        "cluster" => bench_cluster_on(backend, &bench_cloud(width, height)?, None, iters),
        s if SOIL_KERNELS.contains(&s) => bench_kernel_on(s, backend, &bench_cloud(width, height)?, iters),
        "cp_filter" | "spear_model" => bench_spear_kernel_on(stage, backend, &bench_cloud(width, height)?, iters),
        "mask_warp" => bench_mask_warp(backend, width, height, iters),
        "detector" => bench_detector(None, iters),
        other => Err(crate::Error::Config(format!(
            "unknown stage {other:?}; known stages: {}",
            STAGES.join(", ")
        ))),
    }
}
