//! Timings of the whole frame, and of each of its stages, on either backend.

use super::{scaled_kinect, time_ms, BenchRow};
use crate::backend::Backend;
use crate::calib::CameraCalibration;
use crate::config::Config;
use crate::error::Result;
use crate::frame::DepthFrame;
use crate::mask::BoxMask;
use crate::perceive::gpu::GpuFramePipeline;
use crate::perceive::Perceiver;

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
        boxes.push(crate::detect::sim::detector_boxes(&mut det, &f, 1, 0.94)?);
        frames.push(f.depth);
    }
    Ok((calib, frames, Some((boxes, rgb_of))))
}

/// Time the CPU backend's whole frame (`perceive::cpu::FramePipeline`:
/// depth → cloud → plane → band, below-soil and mask removal → clusters →
/// CP filter → models; the detector's boxes are made beforehand) with the
/// engine's configuration (`Config::engine()`), cycling
/// through [`pipeline_frames`]. Rows:
/// `pipeline` (the whole frame) and `pipeline/STAGE` (each stage's median).
/// On the GPU backend the frame is `perceive::gpu::GpuFramePipeline`
/// (upload, one submission, one readback of the spear models): the
/// `pipeline` row is the latency, wall clock from upload to decoded
/// readback, one frame at a time; `pipeline/in_flight_3` is the throughput,
/// the wall clock between frames with three in flight; the
/// `pipeline/STAGE` rows are GPU timestamps, given where the adapter has
/// timestamp queries.
pub fn bench_pipeline(cfg: &Config, backend: &Backend, width: u32, height: u32, iters: usize) -> Result<Vec<BenchRow>> {
    let (calib, frames, boxes) = pipeline_frames(width, height, 8)?;
    bench_pipeline_on(cfg, backend, &calib, &frames, boxes.as_ref(), iters)
}

/// [`bench_pipeline`] on given depth frames of `calib`'s camera (a real
/// frame: `bench --stage pipeline --input FRAME --calib CALIB`), masked by
/// `boxes` (per frame, with the depth → RGB table) or by nothing.
#[allow(clippy::type_complexity)]
pub fn bench_pipeline_on(
    cfg: &Config,
    backend: &Backend,
    calib: &CameraCalibration,
    frames: &[DepthFrame],
    boxes: Option<&(Vec<Vec<glam::Vec4>>, Vec<glam::Vec2>)>,
    iters: usize,
) -> Result<Vec<BenchRow>> {
    let (width, height) = (calib.width, calib.height);
    if frames.is_empty() {
        return Err(crate::Error::Frame("bench: no frames to time".into()));
    }
    let mut stages: Vec<[f64; 5]> = Vec::with_capacity(iters + 8);
    let ecfg = cfg.engine();
    let mut pipe = Perceiver::new(
        backend,
        calib,
        &ecfg.cloud,
        ecfg.perceive.clone(),
        ecfg.engine.gpu_max_clusters,
    )?;
    let per_stage = match (&pipe, backend) {
        (Perceiver::Cpu(_), _) => true,
        (Perceiver::Gpu(_), Backend::Gpu(ctx)) => ctx.timestamps,
        _ => false,
    };
    let mut k = 0;
    let whole = time_ms(frames.len(), iters, || {
        let i = k % frames.len();
        k += 1;
        let m = pipe.run(&frames[i], &mask_of(boxes, i))?.ms;
        stages.push([m.cloud, m.plane, m.residual, m.cluster, m.models]);
        Ok(())
    })?;
    let mut rows = stage_rows(
        backend.name(),
        backend.adapter(),
        (width, height),
        iters,
        whole,
        &stages,
        per_stage,
    );
    drop(pipe);
    if let Backend::Gpu(ctx) = backend {
        // Throughput: frames submitted while the two before still compute.
        let mut pipe = GpuFramePipeline::with_frames_in_flight(
            ctx.clone(),
            calib,
            &ecfg.cloud,
            ecfg.perceive,
            ecfg.engine.gpu_max_clusters,
            IN_FLIGHT,
        )?;
        let mut k = 0;
        let spread = time_ms(frames.len(), iters, || {
            let i = k % frames.len();
            k += 1;
            pipe.submit(&frames[i], &mask_of(boxes, i))?;
            if pipe.in_flight() == IN_FLIGHT {
                pipe.collect()?;
            }
            Ok(())
        })?;
        while pipe.collect()?.is_some() {}
        rows.push(BenchRow::new(
            &format!("pipeline/in_flight_{IN_FLIGHT}"),
            backend.name(),
            backend.adapter(),
            (width, height),
            iters,
            spread,
        ));
    }
    Ok(rows)
}

/// Frames in flight for the GPU's throughput row.
const IN_FLIGHT: usize = 3;

/// Frame `i`'s mask: its detector boxes, or none.
fn mask_of<'a>(boxes: Option<&'a (Vec<Vec<glam::Vec4>>, Vec<glam::Vec2>)>, i: usize) -> BoxMask<'a> {
    match boxes {
        Some((b, rgb_of)) => BoxMask::Boxes {
            boxes: &b[i],
            rgb_of,
            margin: 4.0,
            shift: [0.0; 3],
        },
        None => BoxMask::None,
    }
}

/// The `pipeline` row and, when `per_stage`, a `pipeline/STAGE` row per
/// stage (medians over the timed frames: the warm-up's are dropped).
fn stage_rows(
    backend: &str,
    adapter: String,
    (width, height): (u32, u32),
    iters: usize,
    whole: super::Spread,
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
        if v.is_empty() {
            continue;
        }
        rows.push(BenchRow::new(
            &format!("pipeline/{name}"),
            backend,
            adapter.clone(),
            (width, height),
            iters,
            super::Spread::of(&mut v),
        ));
    }
    rows
}
