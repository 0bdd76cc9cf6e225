//! `run`: the whole engine on a source, a live line per second, a summary at the end.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use asparagus_vision::run::{Progress, RunOptions, RunReport};
use asparagus_vision::BackendChoice;

use super::{Ctx, Report};

#[derive(clap::Args)]
pub struct Args {
    /// Frame source: `sim:PROFILE[:overrides]` (e.g. `sim:field-nz:speed=0.5`),
    /// `dir:FOLDER` (depth images, as `sim --out` writes them) or `mcap:FILE`
    /// (a ROS 2 bag, or a recording of `run --record`); with the cargo
    /// features, `genicam:[DEVICE_ID]` (a GenICam ToF camera, `[genicam]`)
    /// and `kinect2:[SERIAL]`.
    #[arg(long, default_value = "sim:field-nz")]
    source: String,
    /// Frames to process.
    #[arg(long, default_value_t = 300)]
    frames: usize,
    /// Motion controller: `sim` (the Galil simulator on loopback, real time),
    /// `model` (the rails' kinematic model on the frames' clock), or HOST:PORT of a Galil DMC (a name or an IP address;
    /// needs `[workspace]` in the configuration). Default: `[galil] address`, else sim.
    #[arg(long)]
    galil: Option<String>,
    /// Wheel encoder: `sim` (the QSB-D simulator fed the source's counts) or
    /// a QSB-D's serial port (`/dev/ttyUSB0`). Default: `[encoder] port`, else sim.
    #[arg(long)]
    encoder: Option<String>,
    /// Record the run as ROS 2 MCAP (open it in Foxglove or rerun; replay it with `--source mcap:FILE`).
    #[arg(long)]
    record: Option<std::path::PathBuf>,
    /// An MCAP source's depth image topic (default: the Image topic named *depth*).
    #[arg(long)]
    depth_topic: Option<String>,
    /// An MCAP source's colour image topic (default: the other Image or CompressedImage topic).
    #[arg(long)]
    rgb_topic: Option<String>,
    /// An MCAP source's CameraInfo topic (default: the one beside the depth topic).
    #[arg(long)]
    info_topic: Option<String>,
    /// An MCAP source's nav_msgs/Odometry topic (counts from its x, when it has no encoder topic).
    #[arg(long)]
    odometry_topic: Option<String>,
    /// Target strategy, thesis or lookahead (default: `[arm] strategy`, thesis).
    #[arg(long)]
    strategy: Option<String>,
    /// auto (a hardware GPU when there is one, else the CPU), cpu, or gpu (any adapter, lavapipe included).
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    backend: BackendChoice,
    /// Detector: thesis, thesis-independent or perfect (simulated boxes
    /// through the homography), truth (the simulator's labels), recorded (a recording's boxes),
    /// onnx:MODEL.onnx, none (no mask: every cluster a candidate), or auto
    /// (recorded boxes when the source has them, else thesis on simulated
    /// sources, else none on a source with no RGB camera).
    #[arg(long, default_value = "auto")]
    detector: String,
    /// Seed of the simulated row.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Replay the source's first N frames without end, its time and encoder
    /// counts running on: a long run fed for free (`scripts/soak`).
    #[arg(long)]
    cycle: Option<usize>,
    /// End the run after this many seconds, if --frames has not ended it.
    #[arg(long)]
    seconds: Option<f64>,
}

impl Report for RunReport {
    fn text(&self) -> String {
        let mut s = format!(
            "ran {} frames ({} dropped, {} skipped to keep up) in {:.1} s: {} detections, {} spears confirmed, {} targets, {} harvested; backend {} ({})\n",
            self.frames, self.dropped, self.skipped, self.seconds, self.detections, self.confirmed, self.targets,
            self.harvested, self.backend, self.perceiver
        );
        let st = &self.stop;
        s += &format!(
            "{}safe stop: axes {}, outputs cleared {:?}{}\n",
            if self.interrupted { "interrupted; " } else { "" },
            if st.aborted {
                "aborted"
            } else if st.stopped {
                "stopped"
            } else {
                "NOT acknowledged"
            },
            st.outputs_cleared,
            if st.errors.is_empty() {
                String::new()
            } else {
                format!(" ({})", st.errors.join("; "))
            }
        );
        let t = &self.time_ms;
        let q = |q: &asparagus_vision::run::Quantiles| format!("{:.2} / {:.2}", q.median, q.p99);
        s += &format!(
            "per frame, median / p99 ms: engine {} (at most {:.0} frames/s), source {}, encoder {}{}\n",
            q(&t.engine),
            if t.engine.median > 0.0 {
                1e3 / t.engine.median
            } else {
                0.0
            },
            q(&t.source),
            q(&t.encoder),
            t.detector
                .as_ref()
                .map(|d| format!(", detector {}", q(d)))
                .unwrap_or_default()
        );
        if let Some(f) = &self.gpu_fault {
            s += &format!("GPU fault at {f}\n");
        }
        if self.unreadable > 0 {
            s += &format!("{} frames unreadable (dropped; see the warnings)\n", self.unreadable);
        }
        if self.source_errors > 0 {
            s += &format!(
                "{} source errors (the source kept trying); last: {}\n",
                self.source_errors,
                self.source_error.as_deref().unwrap_or("")
            );
        }
        if let Some(c) = &self.camera {
            let n = |k: &str| c[k].as_u64().unwrap_or(0);
            s += &format!(
                "camera {}: {} delivered; stream {} completed, {} failed, {} underruns; {} stale, {} lost, {} wrong format; {} disconnects, {} reconnects\n",
                c["device"].as_str().unwrap_or(""),
                n("delivered"),
                n("completed"),
                n("failed"),
                n("underruns"),
                n("stale"),
                n("lost"),
                n("wrong_format"),
                n("disconnects"),
                n("reconnects")
            );
        }
        if let Some(r) = &self.recorded {
            s += &format!(
                "recorded {} messages on {} topics, {:.1} MB, to {}\n",
                r.messages,
                r.topics.len(),
                r.bytes as f64 / 1e6,
                r.path.display()
            );
        }
        if let (Some(now), Some(peak)) = (self.rss_mb, self.peak_rss_mb) {
            s += &format!("resident memory: {now:.1} MB at the end, {peak:.1} MB at the peak\n");
        }
        let b = &self.boxes;
        if b.frames > 0 {
            s += &format!(
                "detector boxes (own thread): {:.1} frames old on average, {} at most; {} frames before the first boxes\n",
                b.age_mean_frames, b.age_max_frames, b.before_first
            );
        }
        s
    }
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let mut cfg = ctx.cfg.clone();
    if let Some(s) = &a.strategy {
        cfg.arm.strategy = s.parse().map_err(anyhow::Error::msg)?;
    }
    let opts = RunOptions {
        source: a.source,
        frames: a.frames,
        galil: a.galil.or(cfg.galil.address.clone()).unwrap_or_else(|| "sim".into()),
        encoder: a.encoder.unwrap_or_else(|| cfg.encoder.port.clone()),
        record: a.record,
        topics: asparagus_vision::io::mcap_source::Topics {
            depth: a.depth_topic.or(cfg.mcap.depth.clone()),
            rgb: a.rgb_topic.or(cfg.mcap.rgb.clone()),
            camera_info: a.info_topic.or(cfg.mcap.camera_info.clone()),
            odometry: a.odometry_topic.or(cfg.mcap.odometry.clone()),
        },
        detector: a.detector,
        seed: a.seed,
        backend: a.backend,
        cycle: a.cycle,
        seconds: a.seconds,
    };
    let live = ctx.progress && !ctx.json;
    // SIGINT and SIGTERM end the run after the frame in hand; the run's safe
    // stop then stops the axes and clears the outputs.
    let halt = Arc::new(AtomicBool::new(false));
    let h = halt.clone();
    ctrlc::set_handler(move || h.store(true, Ordering::Relaxed))?;
    let report = asparagus_vision::run::run(&cfg, &opts, &halt, &mut |p: &Progress| {
        if live {
            eprintln!(
                "t {:6.1} s  {:5.1} fps (engine {:.1} ms a frame)  dropped {}  skipped {}  confirmed {}  targets {}  harvested {}{}{}",
                p.seconds,
                p.frames as f64 / p.seconds,
                p.engine_ms.median,
                p.dropped,
                p.skipped,
                p.confirmed,
                p.targets,
                p.harvested,
                p.rss_mb.map(|m| format!("  rss {m:.0} MB")).unwrap_or_default(),
                p.speed_advice.map(|v| format!("  ground speed advice {v:.2} m/s")).unwrap_or_default()
            );
        }
    })?;
    ctx.emit(&report)?;
    if report.interrupted {
        std::process::exit(130);
    }
    Ok(())
}
