//! Timings of single stages and kernels, on either backend.

use super::{bench_cloud, synthetic_camera, synthetic_depth, time_ms, BenchRow};
use crate::backend::Backend;
use crate::cloud::{CloudConfig, CloudStage};
use crate::error::Result;
use crate::rng;

/// Time `depth_to_points` on one backend.
pub fn bench_depth_to_points(backend: &Backend, width: u32, height: u32, iters: usize) -> Result<BenchRow> {
    let calib = synthetic_camera(width, height);
    let frame = synthetic_depth(width, height, 7);
    let mut stage = CloudStage::new(backend, &calib, &CloudConfig::default())?;
    let ms = time_ms(3, iters, || stage.run_in_place(&frame))?;
    Ok(BenchRow::new(
        "depth_to_points",
        backend.name(),
        backend.adapter(),
        (width, height),
        iters,
        ms,
    ))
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
    let ms = match stage {
        "ransac" | "mhm" => {
            let m = if stage == "ransac" {
                PlaneMethod::Ransac
            } else {
                PlaneMethod::Mhm
            };
            match backend {
                Backend::Cpu if m == PlaneMethod::Ransac => {
                    // As the frame pipeline runs it: buffers reused frame after frame.
                    let mut w = soil::RansacWork::with_capacity(&cfg.ransac, cloud.points.len(), true);
                    time_ms(2, iters, || {
                        std::hint::black_box(soil::ransac_with(&cfg.ransac, &cloud.points, &mut w));
                        Ok(())
                    })?
                }
                Backend::Cpu => time_ms(2, iters, || soil::fit_plane(backend, m, &cfg, cloud).map(|_| ()))?,
                Backend::Gpu(ctx) => {
                    let k = crate::soil::gpu::SoilKernels::new(ctx)?;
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
        ms,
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
    let ms = time_ms(1, iters, || {
        crate::cluster::extract_with(backend, &cfg, &rest, &mut work).map(|_| ())
    })?;
    Ok(BenchRow::new(
        "cluster",
        backend.name(),
        backend.adapter(),
        (rest.len() as u32, 1),
        iters,
        ms,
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
    let ms = match backend {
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
            let k = crate::soil::gpu::SoilKernels::new(ctx)?;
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
        ms,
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
