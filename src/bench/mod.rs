//! Per-stage timings for `asparagus-vision bench` and `cargo bench`.
//!
//! Times are wall-clock per call, after warm-up: each row gives the median,
//! the 10th and 90th percentiles, the minimum and the maximum of its runs;
//! a report names the machine it ran on ([`Machine`]). A GPU row times upload + dispatch + wait for completion
//! (no readback: the pipeline keeps data on the GPU between stages).

use std::time::Instant;

use serde::Serialize;

mod kernels;
mod pipeline;

pub use kernels::*;
pub use pipeline::*;

use crate::backend::Backend;
use crate::calib::{CameraCalibration, Distortion};
use crate::cloud::CloudConfig;
use crate::cloud::CloudStage;
use crate::error::Result;
use crate::frame::DepthFrame;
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
    pub ms_p10: f64,
    pub ms_p90: f64,
    pub ms_max: f64,
    /// Timed runs behind the figures (after warm-up).
    pub runs: usize,
    /// Frames (or calls) per second at the median.
    pub fps: f64,
}

/// The spread of timed runs, milliseconds (nearest-rank percentiles).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Spread {
    pub median: f64,
    pub p10: f64,
    pub p90: f64,
    pub min: f64,
    pub max: f64,
    pub runs: usize,
}

impl Spread {
    /// The spread of `ms` (sorted in place); all zero for no samples.
    pub fn of(ms: &mut [f64]) -> Self {
        if ms.is_empty() {
            return Spread::default();
        }
        ms.sort_by(f64::total_cmp);
        let at = |q: f64| ms[((q * ms.len() as f64).ceil() as usize).clamp(1, ms.len()) - 1];
        Spread {
            median: ms[ms.len() / 2],
            p10: at(0.1),
            p90: at(0.9),
            min: ms[0],
            max: ms[ms.len() - 1],
            runs: ms.len(),
        }
    }
}

/// Where a bench ran: what a figure quoted elsewhere is checked against.
#[derive(Clone, Debug, Serialize)]
pub struct Machine {
    /// The CPU's model name (/proc/cpuinfo), its logical CPUs, and the
    /// threads the CPU backend used.
    pub cpu: String,
    pub logical_cpus: usize,
    pub threads: usize,
    pub os: String,
    /// Each GPU adapter timed: name, type, Vulkan/Metal/DX backend and driver.
    pub adapters: Vec<String>,
    /// `git describe --always --dirty` of the source tree, when it is one.
    pub commit: String,
    /// UTC, ISO 8601.
    pub date: String,
}

impl Machine {
    /// This machine, with the adapters of `backends`.
    pub fn here(backends: &[Backend]) -> Self {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, v)| v.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".into());
        let commit = std::process::Command::new("git")
            .args([
                "-C",
                env!("CARGO_MANIFEST_DIR"),
                "describe",
                "--always",
                "--dirty",
                "--abbrev=12",
            ])
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_else(|| "unknown".into());
        Machine {
            cpu,
            logical_cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
            threads: rayon::current_num_threads(),
            os: format!("{} {}", std::env::consts::OS, std::env::consts::ARCH),
            adapters: backends
                .iter()
                .filter_map(|b| match b {
                    Backend::Gpu(ctx) => Some(match ctx.info.driver_info.as_str() {
                        "" => crate::gpu::context::describe(&ctx.info),
                        di => format!("{} {di}", crate::gpu::context::describe(&ctx.info)),
                    }),
                    Backend::Cpu => None,
                })
                .collect(),
            commit,
            date: utc_now(),
        }
    }
}

/// The time now in UTC as `YYYY-MM-DDTHH:MM:SSZ` (civil from days: H. Hinnant's algorithm).
fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

impl BenchRow {
    /// A row from its stage, backend, adapter, size and the runs' spread.
    pub fn new(stage: &str, backend: &str, adapter: String, size: (u32, u32), iterations: usize, ms: Spread) -> Self {
        BenchRow {
            stage: stage.into(),
            backend: backend.into(),
            adapter,
            width: size.0,
            height: size.1,
            iterations,
            ms_median: ms.median,
            ms_min: ms.min,
            ms_p10: ms.p10,
            ms_p90: ms.p90,
            ms_max: ms.max,
            runs: ms.runs,
            fps: 1e3 / ms.median,
        }
    }
}

/// The spread of `iters` calls of `f` (at least one), after `warmup` calls.
pub fn time_ms(warmup: usize, iters: usize, mut f: impl FnMut() -> Result<()>) -> Result<Spread> {
    for _ in 0..warmup {
        f()?;
    }
    let mut ms = Vec::with_capacity(iters.max(1));
    for _ in 0..iters.max(1) {
        let t = Instant::now();
        f()?;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    Ok(Spread::of(&mut ms))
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

/// Time the simulator: one 512x424 depth frame (with ToF effects) plus one
/// 576x360 RGB frame of `field-nz` per call (`width`/`height` are ignored).
pub fn bench_sim(iters: usize) -> Result<BenchRow> {
    let profile = crate::sim::Profile::parse("field-nz")?;
    let sim = crate::sim::Simulator::new(profile, crate::sim::TofConfig::default(), 1, iters + 3)?;
    let mut k = 0;
    let ms = time_ms(3, iters, || {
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
        ms,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spread_gives_nearest_rank_percentiles() {
        let mut ms: Vec<f64> = (1..=10).rev().map(f64::from).collect();
        let s = Spread::of(&mut ms);
        assert_eq!(
            (s.min, s.p10, s.median, s.p90, s.max, s.runs),
            (1.0, 1.0, 6.0, 9.0, 10.0, 10)
        );
        let one = Spread::of(&mut [2.5]);
        assert_eq!((one.p10, one.median, one.p90, one.runs), (2.5, 2.5, 2.5, 1));
        assert_eq!(Spread::of(&mut []).runs, 0);
    }

    #[test]
    fn the_date_is_iso_utc() {
        let d = utc_now();
        assert_eq!((d.len(), &d[4..5], &d[10..11], &d[19..]), (20, "-", "T", "Z"), "{d}");
        assert!(d.as_str() >= "2026-01-01", "{d}");
    }
}
