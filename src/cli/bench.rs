//! `bench`: per-stage timings on the CPU and GPU backends, frames per second.

use std::path::PathBuf;

use anyhow::{bail, Context};
use asparagus_vision::bench::{self, BenchRow};
use asparagus_vision::{Backend, BackendChoice};
use serde::Serialize;

use super::{load_cloud, progress, Ctx, Report};

#[derive(clap::Args)]
pub struct Args {
    /// Stages to time, comma-separated (default: all but `detector`, which needs ONNX Runtime).
    #[arg(long, value_delimiter = ',')]
    stage: Vec<String>,
    /// Backends, comma-separated: cpu, gpu.
    #[arg(long, default_value = "cpu,gpu", value_delimiter = ',')]
    backend: Vec<String>,
    /// Frame sizes WxH in pixels, comma-separated.
    #[arg(long, default_value = "512x424", value_delimiter = ',')]
    size: Vec<String>,
    /// Timed iterations per row (after warm-up).
    #[arg(long, default_value_t = 50)]
    iterations: usize,
    /// Run the soil and cluster stages on this cloud (PCD, or depth image with --calib), and the
    /// whole frame (`pipeline`) on this depth image, instead of the size's frame.
    #[arg(long)]
    input: Option<PathBuf>,
    /// Calibration of a depth-image --input (TOML).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// The plane the cluster stage removes, a,b,c,d (default: the RANSAC plane).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    plane: Vec<f64>,
    /// The ONNX model the `detector` stage times (default: the committed test model).
    #[arg(long)]
    model: Option<PathBuf>,
}

#[derive(Serialize)]
struct BenchReport {
    /// Where the rows were timed (CPU, threads, adapters, commit, date).
    machine: bench::Machine,
    rows: Vec<BenchRow>,
}

impl Report for BenchReport {
    fn text(&self) -> String {
        let m = &self.machine;
        let mut s = format!(
            "{} ({} logical CPUs, {} threads), {}; commit {}, {}\n",
            m.cpu, m.logical_cpus, m.threads, m.os, m.commit, m.date
        );
        for a in &m.adapters {
            s += &format!("adapter: {a}\n");
        }
        s += &format!(
            "{:<18} {:<7} {:<34} {:>10} {:>10} {:>9} {:>9} {:>9} {:>5} {:>9}\n",
            "stage", "backend", "adapter", "size", "ms_median", "ms_p10", "ms_p90", "ms_min", "runs", "fps"
        );
        for r in &self.rows {
            s += &format!(
                "{:<18} {:<7} {:<34} {:>10} {:>10.3} {:>9.3} {:>9.3} {:>9.3} {:>5} {:>9.1}\n",
                r.stage,
                r.backend,
                r.adapter,
                format!("{}x{}", r.width, r.height),
                r.ms_median,
                r.ms_p10,
                r.ms_p90,
                r.ms_min,
                r.runs,
                r.fps
            );
        }
        s
    }
}

/// `WxH` in pixels, both positive.
fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--size {s:?} is not WxH"))?;
    let (w, h): (u32, u32) = (
        w.parse().with_context(|| format!("--size {s:?}: width"))?,
        h.parse().with_context(|| format!("--size {s:?}: height"))?,
    );
    if w == 0 || h == 0 {
        bail!("--size {s:?} must be positive");
    }
    let limit = asparagus_vision::io::depth_image::max_pixels();
    if w as u64 * h as u64 > limit {
        bail!("--size {s:?} is more than {limit} pixels (set ASPARAGUS_MAX_PIXELS to raise it)");
    }
    Ok((w, h))
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let cfg = &ctx.cfg;
    let given_plane = match a.plane.len() {
        0 => None,
        4 => Some([a.plane[0], a.plane[1], a.plane[2], a.plane[3]]),
        _ => bail!("--plane takes four numbers a,b,c,d"),
    };
    let input_cloud = match &a.input {
        Some(p) => Some(load_cloud(p, a.calib.as_deref(), &Backend::Cpu, cfg)?),
        None => None,
    };
    // The whole frame needs a depth image and its camera, not a cloud.
    let input_frame = match (&a.input, &a.calib) {
        (Some(p), Some(c)) => {
            let calib = asparagus_vision::CameraCalibration::load(c)?;
            let frame = asparagus_vision::io::depth_image::read_depth_for(p, &calib)?;
            Some((calib, frame))
        }
        (Some(p), None) if a.stage.iter().any(|s| s == "pipeline") => {
            bail!(
                "{}: bench --stage pipeline --input times a whole frame: a depth image with --calib",
                p.display()
            )
        }
        _ => None,
    };
    let stages: Vec<String> = if a.stage.is_empty() {
        bench::STAGES
            .iter()
            .filter(|s| **s != "detector")
            .map(|s| s.to_string())
            .collect()
    } else {
        a.stage
    };
    let sizes = a
        .size
        .iter()
        .map(|s| parse_size(s))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut backends = Vec::new();
    for b in &a.backend {
        let choice = match b.as_str() {
            "cpu" => BackendChoice::Cpu,
            "gpu" => BackendChoice::Gpu,
            other => bail!("unknown backend {other:?} (cpu, gpu)"),
        };
        backends.push(Backend::select(choice, &cfg.gpu)?);
    }
    let pb = progress::bar(
        ctx.progress,
        (stages.len() * sizes.len() * backends.len()) as u64,
        "bench",
    );
    let mut rows = Vec::new();
    for st in &stages {
        for &(w, h) in &sizes {
            for b in &backends {
                pb.set_message(format!("{st} {w}x{h} on {} ({})", b.name(), b.adapter()));
                pb.inc(1);
                if st == "detector" && !matches!(b, Backend::Cpu) {
                    continue; // ONNX Runtime's CPU provider only
                }
                if st == "pipeline" {
                    rows.extend(match &input_frame {
                        Some((calib, frame)) => {
                            bench::bench_pipeline_on(cfg, b, calib, std::slice::from_ref(frame), None, a.iterations)?
                        }
                        None => bench::bench_pipeline(cfg, b, w, h, a.iterations)?,
                    });
                    continue;
                }
                let row = match (&input_cloud, st.as_str()) {
                    (Some(c), "ransac" | "mhm" | "plane_filter") => bench::bench_soil_on(st, b, c, a.iterations)?,
                    (Some(c), "cluster") => bench::bench_cluster_on(b, c, given_plane, a.iterations)?,
                    (_, "detector") => bench::bench_detector(a.model.as_deref(), a.iterations)?,
                    (None, "cluster") => {
                        bench::bench_cluster_on(b, &bench::bench_cloud(w, h)?, given_plane, a.iterations)?
                    }
                    _ => bench::bench_stage(st, b, w, h, a.iterations)?,
                };
                rows.push(row);
            }
        }
    }
    pb.finish_and_clear();
    ctx.emit(&BenchReport {
        machine: bench::Machine::here(&backends),
        rows,
    })
}
