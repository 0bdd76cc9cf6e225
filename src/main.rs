//! The `asparagus-vision` command line: every figure a user or a check needs.
//! Each command takes `--json` for one JSON object on stdout.

use std::path::PathBuf;

use anyhow::{bail, Context};
use asparagus_vision::{
    bench,
    config::Config,
    gpu::context::{describe, list_adapters},
    io::{depth_image, pcd},
    sim::{self, Profile, Simulator, TofConfig},
    soil::{self, PlaneMethod},
    Backend, BackendChoice, CameraCalibration, CloudStage,
};
use clap::{Parser, Subcommand};
use serde_json::json;

#[derive(Parser)]
#[command(
    name = "asparagus-vision",
    version,
    about = "Perception engine for selective asparagus harvesting"
)]
struct Cli {
    /// Configuration file (TOML); every field has a default.
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Depth image (16-bit PNG/TIFF) → organised point cloud.
    Cloud {
        #[arg(long)]
        depth: PathBuf,
        #[arg(long)]
        calib: PathBuf,
        #[arg(long, value_enum, default_value = "auto")]
        backend: BackendChoice,
        /// Write the cloud as binary PCD.
        #[arg(long)]
        out: Option<PathBuf>,
        /// With --out: write only the valid points, as an unorganised cloud.
        #[arg(long)]
        dense: bool,
        /// Override the valid range, metres.
        #[arg(long)]
        z_min: Option<f32>,
        #[arg(long)]
        z_max: Option<f32>,
        #[arg(long)]
        json: bool,
    },
    /// Per-stage timings on the CPU and GPU backends.
    Bench {
        /// Stages to time, comma-separated (default: all but `detector`, which needs ONNX Runtime).
        #[arg(long, value_delimiter = ',')]
        stage: Vec<String>,
        /// Comma-separated backends.
        #[arg(long, default_value = "cpu,gpu", value_delimiter = ',')]
        backend: Vec<String>,
        /// Frame size WxH (repeatable, comma-separated).
        #[arg(long, default_value = "512x424", value_delimiter = ',')]
        size: Vec<String>,
        /// Timed iterations per row.
        #[arg(long, default_value_t = 50)]
        iterations: usize,
        /// Run the soil and cluster stages on this cloud (PCD, or depth image with --calib) instead of the size's frame.
        #[arg(long)]
        input: Option<PathBuf>,
        #[arg(long)]
        calib: Option<PathBuf>,
        /// The plane the cluster stage removes (a,b,c,d); default: the RANSAC plane.
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        plane: Vec<f64>,
        /// The ONNX model the `detector` stage times (default: the committed test model).
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Dominant plane of a cloud (PCD) or depth image (with --calib).
    Plane {
        #[arg(long)]
        input: PathBuf,
        /// Calibration of a depth-image input.
        #[arg(long)]
        calib: Option<PathBuf>,
        #[arg(long, value_enum, default_value = "ransac")]
        method: PlaneMethod,
        /// Inlier distance, metres (RANSAC ψ5; MHM's inlier count).
        #[arg(long)]
        threshold: Option<f32>,
        /// RANSAC hypotheses.
        #[arg(long)]
        iterations: Option<u32>,
        #[arg(long)]
        seed: Option<u32>,
        #[arg(long, value_enum, default_value = "cpu")]
        backend: BackendChoice,
        #[arg(long)]
        json: bool,
    },
    /// Plane removal, then Euclidean clusters (PCL's EuclideanClusterExtraction semantics).
    Cluster {
        #[arg(long)]
        input: PathBuf,
        #[arg(long)]
        calib: Option<PathBuf>,
        /// ransac, mhm, none, or given:a,b,c,d.
        #[arg(long, default_value = "ransac")]
        remove_plane: String,
        /// Plane inlier distance, metres: a point is removed when |a x + b y + c z + d| / |(a,b,c)| <= this.
        #[arg(long, default_value_t = 0.01)]
        threshold: f64,
        #[arg(long, default_value_t = 0.02)]
        tolerance: f32,
        #[arg(long, default_value_t = 100)]
        min: usize,
        #[arg(long, default_value_t = 25000)]
        max: usize,
        #[arg(long, value_enum, default_value = "cpu")]
        backend: BackendChoice,
        /// Use the kd-tree oracle (the thesis' algorithm) instead of the backend.
        #[arg(long)]
        oracle: bool,
        #[arg(long)]
        json: bool,
    },
    /// Render simulated frames with ground truth.
    Sim {
        /// Profile, with optional overrides: `field-nz`, `field-ca`,
        /// `lab-sandbox:theta=45,cl=6`, `dowel-grid:pos=12`.
        #[arg(long, default_value = "field-nz")]
        profile: String,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, default_value_t = 1)]
        frames: usize,
        #[arg(long)]
        out: PathBuf,
        /// Also write DIR/preview.png (frame 0: false-colour depth beside RGB with boxes).
        #[arg(long)]
        preview: bool,
        /// Render without ToF effects (clean, quantised depth); same as `--tof off`.
        #[arg(long)]
        clean: bool,
        /// ToF effects: `default` or `off`, then overrides, e.g. `default:sigma_1m=0.004`.
        #[arg(long, default_value = "default")]
        tof: String,
        #[arg(long)]
        json: bool,
    },
    /// The thesis' experiments on simulated scenes.
    Eval {
        #[command(subcommand)]
        what: EvalCmd,
    },
    /// The whole engine on a source, live: a line per second, a summary at the end.
    Run {
        /// Frame source: `sim:PROFILE[:overrides]`.
        #[arg(long, default_value = "sim:field-nz")]
        source: String,
        /// Frames to process.
        #[arg(long, default_value_t = 300)]
        frames: usize,
        /// Motion controller: `sim` (the Galil simulator on loopback, real time),
        /// `model` (the rails' kinematic model on the frames' clock), or HOST:PORT of a Galil DMC.
        #[arg(long, default_value = "sim")]
        galil: String,
        /// Target strategy: thesis or lookahead.
        #[arg(long, default_value = "thesis")]
        strategy: String,
        /// auto (a hardware GPU when there is one, else the CPU), cpu, or gpu (any adapter, lavapipe included).
        #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
        backend: BackendChoice,
        /// Detector: thesis or perfect (simulated boxes through the homography), or truth.
        #[arg(long, default_value = "thesis")]
        detector: String,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        json: bool,
    },
    /// A Galil DMC simulator on 127.0.0.1:PORT (runs until stopped).
    GalilSim {
        #[arg(long, default_value_t = 2323)]
        port: u16,
    },
    /// Calibrations from measurements.
    Calibrate {
        #[command(subcommand)]
        what: CalibrateCmd,
    },
    /// List the GPU adapters wgpu can see.
    Adapters {
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum CalibrateCmd {
    /// RGB → depth homography H_p (eqs. 4.7-4.9): normalised DLT then Levenberg-Marquardt,
    /// from a CSV of `rgb_u,rgb_v,depth_u,depth_v` rows (a header line is allowed).
    Homography {
        #[arg(long)]
        pairs: PathBuf,
        /// Write the result here (TOML), e.g. calibration/homography.toml.
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Hand-eye A_HE (eqs. 4.11-4.14) from a CSV of `cam_x,cam_y,cam_z,base_x,base_y,base_z` rows
    /// (camera-mount point, base-link point, metres; a header line is allowed).
    HandEye {
        #[arg(long)]
        pairs: PathBuf,
        /// Write the transform here (TOML: rotation rows, translation).
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Encoder λ (eq. 4.10) from a CSV of `distance_m,counts` rows (a header line is allowed).
    Encoder {
        #[arg(long)]
        pairs: PathBuf,
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum EvalCmd {
    /// Section 4.3.2.2: the detector's precision-recall over C_t and its maximum F1.
    Detector {
        /// Simulated detector profile on simulated field-nz frames: thesis or perfect.
        #[arg(long)]
        sim_profile: Option<String>,
        /// Simulated frames (0.3 m apart).
        #[arg(long, default_value_t = 500)]
        frames: usize,
        /// A folder of RGB PNG images (with --labels and --model).
        #[arg(long)]
        images: Option<PathBuf>,
        /// Their PASCAL VOC XML labels.
        #[arg(long)]
        labels: Option<PathBuf>,
        /// The ONNX model (Faster R-CNN signature).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Minimum IOU of a match.
        #[arg(long, default_value_t = 0.5)]
        min_iou: f64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Write the PR curve here.
        #[arg(long)]
        plot: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Section 5.4.2: the field trial, Table 5.4's three perspectives per ground speed.
    Harvest {
        #[arg(long, default_value = "0.3,0.5,0.7", value_delimiter = ',')]
        speeds: Vec<f64>,
        /// Test sections per speed (the thesis: two).
        #[arg(long, default_value_t = 6)]
        sections: usize,
        /// Section length, metres.
        #[arg(long, default_value_t = 10.0)]
        length: f64,
        /// Spears are cleared from this many metres before each section (the
        /// thesis' "small zone", line ~7691, so that the arm is idle when the
        /// section begins; its size is not given). Default: the rails'
        /// workspace length along the row, the arm's reach.
        #[arg(long)]
        cleared: Option<f64>,
        /// More `field-nz` overrides for the rows, e.g. `eligible=0.37,density=10`.
        #[arg(long, default_value = "")]
        row: String,
        /// Camera frame rate, frames/s (the thesis' pipeline delivered fewer than its Kinect's 30).
        #[arg(long, default_value_t = 10.0)]
        fps: f64,
        /// Target strategy: thesis or lookahead.
        #[arg(long, default_value = "thesis")]
        strategy: String,
        /// Detector: thesis or perfect (simulated boxes through the homography), or truth.
        #[arg(long, default_value = "thesis")]
        detector: String,
        /// C_t for the detector's boxes (where `eval detector --sim-profile thesis` measures its max F1).
        #[arg(long, default_value_t = 0.94)]
        confidence: f32,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Write recall and precision against speed here.
        #[arg(long)]
        plot: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Section 3.5.4: the dowel-grid experiment, before and after the CP filter (Table 3.2).
    CpFilter {
        /// ToF effects: `default` or `off`, then overrides, e.g. `default:sigma_1m=0.004`.
        #[arg(long, default_value = "default")]
        tof: String,
        /// Frames per dowel position (the thesis recorded 20 s of each).
        #[arg(long, default_value_t = 30)]
        frames: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        json: bool,
    },
    /// Single-frame spear models on field-nz against truth: base-point and z-height errors.
    Spears {
        /// ToF effects: `default` or `off`, then overrides, e.g. `default:sigma_1m=0.004`.
        #[arg(long, default_value = "default")]
        tof: String,
        #[arg(long, default_value_t = 20)]
        frames: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Largest lean of a qualifying spear, degrees.
        #[arg(long, default_value_t = 10.0)]
        max_tilt: f64,
        /// Farthest qualifying spear base along the optical axis, metres.
        #[arg(long, default_value_t = 8.0)]
        max_range: f64,
        /// Skip the CP filter.
        #[arg(long)]
        no_cp_filter: bool,
        #[arg(long)]
        json: bool,
    },
    /// Section 3.4: plane RMSE against clutter and camera angle, RANSAC and MHM (Table 3.1, Figure 3.5).
    Plane {
        /// Trials (frames) per angle and clutter level.
        #[arg(long, default_value_t = 100)]
        trials: usize,
        /// Camera angles, degrees.
        #[arg(long, default_value = "25,35,45,55,65", value_delimiter = ',')]
        angles: Vec<f64>,
        /// Clutter levels.
        #[arg(long, default_value = "0,1,2,3,4,5,6", value_delimiter = ',')]
        clutter: Vec<u32>,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Write the figure here.
        #[arg(long)]
        plot: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
}

fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("size {s:?} is not WxH"))?;
    let (w, h): (u32, u32) = (w.parse()?, h.parse()?);
    if w == 0 || h == 0 {
        bail!("size {s:?} must be positive");
    }
    Ok((w, h))
}

/// A cloud from a PCD file, or from a depth image with its calibration.
fn load_cloud(
    input: &std::path::Path,
    calib: Option<&std::path::Path>,
    backend: &Backend,
    cfg: &Config,
) -> anyhow::Result<asparagus_vision::OrganisedCloud> {
    if input.extension().is_some_and(|e| e.eq_ignore_ascii_case("pcd")) {
        return Ok(pcd::read_pcd(input)?.into_cloud());
    }
    let calib = calib.with_context(|| format!("{}: a depth image needs --calib", input.display()))?;
    let calib = CameraCalibration::load(calib)?;
    let frame = depth_image::read_depth_for(input, &calib)?;
    Ok(CloudStage::new(backend, &calib, &cfg.cloud)?.run(&frame)?)
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()))
        .with_writer(std::io::stderr)
        .init();
    // The main thread is worker 0 of rayon's pool, so the parallel sections
    // of a frame it starts are local jobs (nothing injected, nothing
    // allocated per frame; see tests/alloc.rs).
    if let Err(e) = rayon::ThreadPoolBuilder::new().use_current_thread().build_global() {
        tracing::warn!("rayon's pool: {e}");
    }
    let cli = Cli::parse();
    let cfg = match &cli.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    match cli.cmd {
        Cmd::Cloud {
            depth,
            calib,
            backend,
            out,
            dense,
            z_min,
            z_max,
            json,
        } => {
            let calib = CameraCalibration::load(&calib)?;
            let frame = depth_image::read_depth_for(&depth, &calib)?;
            let mut cloud_cfg = cfg.cloud.clone();
            if let Some(z) = z_min {
                cloud_cfg.z_min = z;
            }
            if let Some(z) = z_max {
                cloud_cfg.z_max = z;
            }
            let backend = Backend::select(backend, &cfg.gpu)?;
            let mut stage = CloudStage::new(&backend, &calib, &cloud_cfg)?;
            let cloud = stage.run(&frame)?;
            if let Some(out) = &out {
                if dense {
                    let pts: Vec<_> = cloud.points.iter().copied().filter(|p| p.w > 0.0).collect();
                    let dense = asparagus_vision::OrganisedCloud {
                        width: pts.len() as u32,
                        height: 1,
                        points: pts,
                    };
                    pcd::write_pcd_binary(out, &dense)?;
                } else {
                    pcd::write_pcd_binary(out, &cloud)?;
                }
            }
            let (lo, hi) = cloud.bbox().map_or((None, None), |(a, b)| (Some(a), Some(b)));
            let report = json!({
                "depth": depth,
                "width": cloud.width,
                "height": cloud.height,
                "valid_points": cloud.valid_count(),
                "bbox_min": lo,
                "bbox_max": hi,
                "backend": backend.name(),
                "adapter": backend.adapter(),
                "out": out,
            });
            if json {
                println!("{report}");
            } else {
                println!(
                    "{}x{} depth → {} valid points",
                    cloud.width,
                    cloud.height,
                    cloud.valid_count()
                );
                println!("bbox min {:?}  max {:?} (m, camera frame)", lo, hi);
                println!("backend {} on {}", backend.name(), backend.adapter());
            }
        }
        Cmd::Bench {
            stage,
            backend,
            size,
            iterations,
            input,
            calib,
            plane,
            model,
            json,
        } => {
            let given_plane = match plane.len() {
                0 => None,
                4 => Some([plane[0], plane[1], plane[2], plane[3]]),
                _ => bail!("--plane takes four numbers a,b,c,d"),
            };
            let input_cloud = match &input {
                Some(p) => Some(load_cloud(p, calib.as_deref(), &Backend::Cpu, &cfg)?),
                None => None,
            };
            let stages: Vec<String> = if stage.is_empty() {
                bench::STAGES
                    .iter()
                    .filter(|s| **s != "detector")
                    .map(|s| s.to_string())
                    .collect()
            } else {
                stage
            };
            let sizes = size.iter().map(|s| parse_size(s)).collect::<anyhow::Result<Vec<_>>>()?;
            let mut backends = Vec::new();
            for b in &backend {
                let choice = match b.as_str() {
                    "cpu" => BackendChoice::Cpu,
                    "gpu" => BackendChoice::Gpu,
                    other => bail!("unknown backend {other:?} (cpu, gpu)"),
                };
                backends.push(Backend::select(choice, &cfg.gpu)?);
            }
            let mut rows = Vec::new();
            for st in &stages {
                for &(w, h) in &sizes {
                    for b in &backends {
                        if st == "detector" && !matches!(b, Backend::Cpu) {
                            continue; // ONNX Runtime's CPU provider only
                        }
                        if st == "pipeline" {
                            eprintln!("bench pipeline {w}x{h} on {} ({})…", b.name(), b.adapter());
                            rows.extend(bench::bench_pipeline(&cfg, b, w, h, iterations)?);
                            continue;
                        }
                        eprintln!("bench {st} {w}x{h} on {} ({})…", b.name(), b.adapter());
                        let row = match (&input_cloud, st.as_str()) {
                            (Some(c), "ransac" | "mhm" | "plane_filter") => bench::bench_soil_on(st, b, c, iterations)?,
                            (Some(c), "cluster") => bench::bench_cluster_on(b, c, given_plane, iterations)?,
                            (_, "detector") => bench::bench_detector(model.as_deref(), iterations)?,
                            (None, "cluster") => {
                                bench::bench_cluster_on(b, &bench::bench_cloud(w, h)?, given_plane, iterations)?
                            }
                            _ => bench::bench_stage(st, b, w, h, iterations)?,
                        };
                        rows.push(row);
                    }
                }
            }
            if json {
                println!("{}", json!({ "rows": rows }));
            } else {
                println!(
                    "{:<18} {:<7} {:<34} {:>10} {:>10} {:>10} {:>10}",
                    "stage", "backend", "adapter", "size", "ms_median", "ms_min", "fps"
                );
                for r in &rows {
                    println!(
                        "{:<18} {:<7} {:<34} {:>10} {:>10.3} {:>10.3} {:>10.1}",
                        r.stage,
                        r.backend,
                        r.adapter,
                        format!("{}x{}", r.width, r.height),
                        r.ms_median,
                        r.ms_min,
                        r.fps
                    );
                }
            }
        }
        Cmd::Plane {
            input,
            calib,
            method,
            threshold,
            iterations,
            seed,
            backend,
            json,
        } => {
            let backend = Backend::select(backend, &cfg.gpu)?;
            let cloud = load_cloud(&input, calib.as_deref(), &backend, &cfg)?;
            let mut soil = cfg.soil.clone();
            if let Some(t) = threshold {
                soil.ransac.threshold = t;
                soil.mhm.threshold = t;
            }
            if let Some(n) = iterations {
                soil.ransac.hypotheses = n;
            }
            if let Some(s) = seed {
                soil.ransac.seed = s;
            }
            let t0 = std::time::Instant::now();
            let fit = soil::fit_plane(&backend, method, &soil, &cloud)?;
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            let report = json!({
                "input": input,
                "method": method,
                "plane": fit.plane,
                "inliers": fit.inliers,
                "points": cloud.valid_count(),
                "hypothesis": fit.hypothesis,
                "group_size": fit.group_size,
                "ms": ms,
                "backend": backend.name(),
                "adapter": backend.adapter(),
                "convention": "a x + b y + c z + d = 0, unit normal towards the sensor origin (d >= 0)",
            });
            if json {
                println!("{report}");
            } else {
                match fit.plane {
                    Some(p) => println!(
                        "plane {:.5} {:.5} {:.5} {:.5}  inliers {} of {}  ({ms:.1} ms, {} on {})",
                        p[0],
                        p[1],
                        p[2],
                        p[3],
                        fit.inliers,
                        cloud.valid_count(),
                        backend.name(),
                        backend.adapter()
                    ),
                    None => println!("no plane ({} valid points)", cloud.valid_count()),
                }
            }
        }
        Cmd::Cluster {
            input,
            calib,
            remove_plane,
            threshold,
            tolerance,
            min,
            max,
            backend,
            oracle,
            json,
        } => {
            let backend = Backend::select(backend, &cfg.gpu)?;
            let cloud = load_cloud(&input, calib.as_deref(), &backend, &cfg)?;
            let valid: Vec<_> = cloud.points.iter().copied().filter(|p| p.w > 0.0).collect();
            let plane = match remove_plane.as_str() {
                "none" => None,
                "ransac" | "mhm" => {
                    let mut soil = cfg.soil.clone();
                    soil.ransac.threshold = threshold as f32;
                    soil.mhm.threshold = threshold as f32;
                    let m = if remove_plane == "ransac" {
                        PlaneMethod::Ransac
                    } else {
                        PlaneMethod::Mhm
                    };
                    Some(
                        soil::fit_plane(&backend, m, &soil, &cloud)?
                            .plane
                            .context("no plane found to remove")?,
                    )
                }
                g => {
                    let v: Vec<f64> = g
                        .strip_prefix("given:")
                        .with_context(|| format!("--remove-plane {g:?}: expected ransac, mhm, none or given:a,b,c,d"))?
                        .split(',')
                        .map(|x| x.trim().parse::<f64>())
                        .collect::<Result<_, _>>()
                        .with_context(|| format!("--remove-plane {g:?}: four numbers expected"))?;
                    if v.len() != 4 {
                        bail!("--remove-plane {g:?}: four numbers expected");
                    }
                    Some([v[0], v[1], v[2], v[3]])
                }
            };
            let rest = match plane {
                Some(p) => asparagus_vision::cluster::outside_plane(&valid, p, threshold),
                None => valid.clone(),
            };
            let ccfg = asparagus_vision::cluster::ClusterConfig {
                tolerance,
                min_size: min,
                max_size: max,
            };
            let t0 = std::time::Instant::now();
            let clusters = if oracle {
                asparagus_vision::cpu::cluster::cluster_kdtree(&rest, tolerance, min, max)
            } else {
                asparagus_vision::cluster::extract(&backend, &ccfg, &rest)?
            };
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            let sizes: Vec<usize> = clusters.iter().map(|c| c.len()).collect();
            let report = json!({
                "input": input,
                "plane": plane,
                "points_in": valid.len(),
                "points_after_plane": rest.len(),
                "clusters": sizes,
                "ms": ms,
                "backend": if oracle { "cpu (kd-tree oracle)" } else { backend.name() },
                "adapter": backend.adapter(),
            });
            if json {
                println!("{report}");
            } else {
                println!(
                    "{} points, {} after the plane; clusters {:?} ({ms:.1} ms)",
                    valid.len(),
                    rest.len(),
                    sizes
                );
            }
        }
        Cmd::Sim {
            profile,
            seed,
            frames,
            out,
            preview,
            clean,
            tof,
            json,
        } => {
            let tof = if clean {
                TofConfig::off()
            } else {
                TofConfig::parse(&tof)?
            };
            let sim = Simulator::new(Profile::parse(&profile)?, tof, seed, frames)?;
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let mut spears = 0;
            for k in 0..frames {
                let f = sim.frame(k);
                sim::truth::write_frame(&out, &f)?;
                if preview && k == 0 {
                    sim::truth::write_preview(&out.join("preview.png"), &f)?;
                }
                spears += f.truth.spears.len();
                if frames > 1 {
                    eprint!("\rsim {profile}: frame {}/{frames}", k + 1);
                }
            }
            if frames > 1 {
                eprintln!();
            }
            let report =
                json!({"frames": frames, "out": out, "profile": profile, "seed": seed, "spears_in_view": spears});
            if json {
                println!("{report}");
            } else {
                println!("wrote {frames} frames of {profile} (seed {seed}) to {}", out.display());
            }
        }
        Cmd::Eval {
            what:
                EvalCmd::CpFilter {
                    frames,
                    seed,
                    tof,
                    json,
                },
        } => {
            let rows = asparagus_vision::eval::cp_filter::run(
                frames,
                seed,
                &TofConfig::parse(&tof)?,
                &cfg.cp_filter,
                &cfg.model,
                &cfg.soil,
            )?;
            if json {
                println!("{}", json!({ "rows": rows }));
            } else {
                println!(
                    "{:<12} {:<11} {:>15} {:>10} {:>15} {:>17}",
                    "H gathers", "points", "mu(sigma(H)) mm", "mu(R) mm", "sigma(mu(R)) mm", "|mu(H) - axis| mm"
                );
                for r in &rows {
                    println!(
                        "{:<12} {:<11} {:>15.2} {:>10.2} {:>15.2} {:>17.2}",
                        r.gathered,
                        r.points,
                        r.spread_mm,
                        r.neighbour_distance_mm,
                        r.neighbour_sigma_mm,
                        r.truth_error_mm
                    );
                }
            }
        }
        Cmd::Eval {
            what:
                EvalCmd::Spears {
                    frames,
                    seed,
                    max_tilt,
                    max_range,
                    no_cp_filter,
                    tof,
                    json,
                },
        } => {
            let pcfg = asparagus_vision::spear::SpearPipelineConfig {
                no_cp_filter,
                ..cfg.spear_pipeline().for_field()
            };
            let r = asparagus_vision::eval::spears::run(
                &pcfg,
                &TofConfig::parse(&tof)?,
                frames,
                seed,
                max_tilt,
                max_range,
            )?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!(
                    "{} spears in {} frames ({} missed): base error median {:.1} mm, p95 {:.1} mm; z-height error median {:.1} mm, p95 {:.1} mm",
                    r.spears, r.frames, r.missed, r.base_error_median_mm, r.base_error_p95_mm, r.z_height_error_median_mm, r.z_height_error_p95_mm
                );
            }
        }
        Cmd::Eval {
            what:
                EvalCmd::Plane {
                    trials,
                    angles,
                    clutter,
                    seed,
                    plot,
                    json,
                },
        } => {
            let e = asparagus_vision::eval::plane::PlaneEval {
                angles,
                clutter,
                trials,
                seed,
                ..Default::default()
            };
            let rows =
                asparagus_vision::eval::plane::run(&e, &cfg.soil, |d, t| eprint!("\reval plane: scene {d}/{t}"))?;
            eprintln!();
            if let Some(p) = &plot {
                asparagus_vision::eval::plane::plot(p, &rows)?;
            }
            if json {
                println!("{}", json!({ "rows": rows, "plot": plot }));
            } else {
                println!(
                    "{:<7} {:>6} {:>3} {:>7} {:>13} {:>13} {:>14} {:>14} {:>8}",
                    "method",
                    "theta",
                    "Cl",
                    "trials",
                    "RMSE ref mm",
                    "sRMSE ref mm",
                    "RMSE true mm",
                    "sRMSE true mm",
                    "ms/fit"
                );
                for r in &rows {
                    println!(
                        "{:<7} {:>6.0} {:>3} {:>7} {:>13.2} {:>13.2} {:>14.2} {:>14.2} {:>8.2}{}",
                        format!("{:?}", r.method).to_lowercase(),
                        r.theta_deg,
                        r.clutter,
                        r.trials,
                        r.rmse_ref * 1e3,
                        r.sigma_rmse_ref * 1e3,
                        r.rmse_true * 1e3,
                        r.sigma_rmse_true * 1e3,
                        r.ms_mean,
                        if r.no_plane > 0 {
                            format!("  ({} no plane)", r.no_plane)
                        } else {
                            String::new()
                        }
                    );
                }
            }
        }
        Cmd::Eval {
            what:
                EvalCmd::Detector {
                    sim_profile,
                    frames,
                    images,
                    labels,
                    model,
                    min_iou,
                    seed,
                    plot,
                    json,
                },
        } => {
            use asparagus_vision::eval::detector;
            let e = match (sim_profile, images, labels, model) {
                (Some(p), None, None, None) => detector::run_sim(&p, frames, seed, min_iou)?,
                (None, Some(i), Some(l), Some(m)) => detector::run_images(&i, &l, &m, min_iou)?,
                _ => bail!("eval detector needs either --sim-profile thesis|perfect, or --images DIR --labels DIR --model M.onnx"),
            };
            if let Some(p) = &plot {
                detector::plot(&e, p)?;
            }
            if json {
                println!("{}", serde_json::to_string(&e)?);
            } else {
                println!(
                    "{} on {} images, {} labels, min IOU {}",
                    e.detector, e.images, e.labels, e.min_iou
                );
                println!(
                    "{:>6} {:>6} {:>6} {:>6} {:>9} {:>7} {:>6}",
                    "Ct", "TP", "FP", "FN", "precision", "recall", "F1"
                );
                for p in e
                    .curve
                    .iter()
                    .filter(|p| (p.ct * 100.0).round() as i32 % 10 == 0 || p.ct >= 0.9)
                {
                    println!(
                        "{:>6.3} {:>6} {:>6} {:>6} {:>9.3} {:>7.3} {:>6.3}",
                        p.ct, p.tp, p.fp, p.fn_, p.precision, p.recall, p.f1
                    );
                }
                println!(
                    "max F1 {:.3} at Ct {:.3} (precision {:.3}, recall {:.3})",
                    e.best.f1, e.best.ct, e.best.precision, e.best.recall
                );
            }
        }
        Cmd::Eval {
            what:
                EvalCmd::Harvest {
                    speeds,
                    sections,
                    length,
                    cleared,
                    row,
                    fps,
                    strategy,
                    detector,
                    confidence,
                    seed,
                    plot,
                    json,
                },
        } => {
            let mut ecfg = engine_config(&cfg);
            ecfg.arm.strategy = strategy.parse().map_err(anyhow::Error::msg)?;
            let e = asparagus_vision::eval::harvest::HarvestEval {
                speeds,
                sections,
                section_length: length,
                cleared,
                row,
                fps,
                seed,
                detector: detector.clone(),
                confidence,
            };
            let rows =
                asparagus_vision::eval::harvest::run(&e, &ecfg, |d, t| eprint!("\reval harvest: section {d}/{t}"))?;
            eprintln!();
            if let Some(p) = &plot {
                asparagus_vision::eval::harvest::plot(&rows, p)?;
            }
            if json {
                println!("{}", json!({ "strategy": strategy, "speeds": rows }));
            } else {
                println!("strategy {strategy}; detector {detector} (C_t {confidence})");
                type Pick =
                    fn(&asparagus_vision::eval::harvest::SpeedResult) -> &asparagus_vision::eval::harvest::Block;
                let blocks: [(&str, Pick); 3] = [
                    ("All Detections", |r| &r.all_detections),
                    ("Targets Only", |r| &r.targets_only),
                    ("Harvests", |r| &r.harvests),
                ];
                for (name, f) in blocks {
                    println!("{name}");
                    println!(
                        "{:>11} {:>8} {:>10} {:>8}",
                        "speed m/s", "entries", "precision", "recall"
                    );
                    for r in &rows {
                        let b = f(r);
                        println!(
                            "{:>11.1} {:>8} {:>10.3} {:>8.3}",
                            r.speed, b.entries, b.precision, b.recall
                        );
                    }
                }
                println!(
                    "{:>11} {:>7} {:>9} {:>14} {:>16} {:>8} {:>6} {:>12}",
                    "speed m/s", "spears", "eligible", "base err mm", "frames/spear", "targets", "grips", "harvested/m"
                );
                for r in &rows {
                    println!(
                        "{:>11.1} {:>7} {:>9} {:>14.1} {:>16.1} {:>8} {:>6} {:>12.2}",
                        r.speed,
                        r.spears,
                        r.eligible,
                        r.base_error_median_mm,
                        r.frames_per_spear,
                        r.targets,
                        r.grips,
                        r.harvested_per_m
                    );
                }
                for r in &rows {
                    let u = &r.undetected_eligible;
                    println!(
                        "{:.1} m/s: eligible spears never detected: {} in pairs (CE2), {} hidden (CE1), {} malformed (CE3), {} other",
                        r.speed, u.pair, u.hidden, u.malformed, u.other
                    );
                }
            }
        }
        Cmd::Run {
            source,
            frames,
            galil,
            strategy,
            backend,
            detector,
            seed,
            json,
        } => {
            let mut ecfg = engine_config(&cfg);
            ecfg.arm.strategy = strategy.parse().map_err(anyhow::Error::msg)?;
            let backend = Backend::select(backend, &cfg.gpu)?;
            let summary = run_engine(&ecfg, backend, &source, frames, &galil, &detector, seed, json)?;
            if json {
                println!("{summary}");
            } else {
                println!(
                    "ran {} frames ({} dropped, {} skipped to keep up) in {:.1} s: {} detections, {} spears confirmed, {} targets, {} harvested; backend {}",
                    summary["frames"], summary["dropped"], summary["skipped"], summary["seconds"].as_f64().unwrap_or(0.0),
                    summary["detections"], summary["confirmed"], summary["targets"], summary["harvested"],
                    summary["backend"].as_str().unwrap_or("?")
                );
                let b = &summary["boxes"];
                if b["frames"].as_u64().unwrap_or(0) > 0 {
                    println!(
                        "detector boxes (own thread): {:.1} frames old on average, {} at most; {} frames before the first boxes",
                        b["age_mean_frames"].as_f64().unwrap_or(0.0),
                        b["age_max_frames"],
                        b["before_first"]
                    );
                }
            }
        }
        Cmd::GalilSim { port } => {
            let sim = asparagus_vision::io::galil::GalilSim::start(port)?;
            eprintln!("galil-sim listening on {} (Ctrl-C stops it)", sim.addr);
            loop {
                std::thread::sleep(std::time::Duration::from_secs(3600));
            }
        }
        Cmd::Calibrate {
            what: CalibrateCmd::Homography { pairs, out, json },
        } => {
            use asparagus_vision::homography;
            let rows = read_csv(&pairs, 4)?;
            let pp: Vec<homography::Pair> = rows.iter().map(|r| ((r[0], r[1]), (r[2], r[3]))).collect();
            let h = homography::fit(&pp)?;
            let e = homography::rmse(&h, &pp);
            if let Some(o) = &out {
                std::fs::write(o, homography::to_toml(&h, pp.len(), e)).with_context(|| format!("{}", o.display()))?;
            }
            if json {
                println!("{}", json!({"rgb_to_depth": h, "pairs": pp.len(), "rmse_px": e}));
            } else {
                println!("H_p from {} pairs, reprojection RMSE {e:.4} px: {h:?}", pp.len());
            }
        }
        Cmd::Calibrate {
            what: CalibrateCmd::HandEye { pairs, out, json },
        } => {
            use asparagus_vision::track::frames::{fit_rigid, rms, BaseLink, CameraMount, Point};
            let rows = read_csv(&pairs, 6)?;
            let cam: Vec<Point<CameraMount>> = rows.iter().map(|r| Point::new(r[0], r[1], r[2])).collect();
            let base: Vec<Point<BaseLink>> = rows.iter().map(|r| Point::new(r[3], r[4], r[5])).collect();
            let t = fit_rigid(&cam, &base)?;
            let e = rms(&t, &cam, &base);
            let rot = t.rotation.transpose().to_cols_array_2d(); // rows
            let v =
                json!({"rotation_rows": rot, "translation": t.translation.to_array(), "pairs": rows.len(), "rms_m": e});
            if let Some(o) = &out {
                let text = format!(
                    "# Hand-eye A_HE (camera mount -> base link), from {} pairs, rms {:.6} m\n[hand_eye]\nrotation_rows = {:?}\ntranslation = {:?}\n",
                    rows.len(), e, rot, t.translation.to_array()
                );
                std::fs::write(o, text).with_context(|| format!("{}", o.display()))?;
            }
            if json {
                println!("{v}");
            } else {
                println!(
                    "A_HE from {} pairs, rms {:.4} mm: R rows {:?}, T {:?}",
                    rows.len(),
                    e * 1e3,
                    rot,
                    t.translation.to_array()
                );
            }
        }
        Cmd::Calibrate {
            what: CalibrateCmd::Encoder { pairs, json },
        } => {
            let v: Vec<(f64, f64)> = read_csv(&pairs, 2)?.into_iter().map(|r| (r[0], r[1])).collect();
            let lambda = asparagus_vision::io::qsb::calibrate_lambda(&v)?;
            let rms = (v.iter().map(|(d, c)| (d - lambda * c).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
            if json {
                println!(
                    "{}",
                    json!({"lambda_m_per_count": lambda, "pairs": v.len(), "rms_m": rms})
                );
            } else {
                println!(
                    "lambda = {lambda:.9e} m/count from {} pairs (rms {:.4} m)",
                    v.len(),
                    rms
                );
            }
        }
        Cmd::Adapters { json } => {
            let list = list_adapters();
            if json {
                let v: Vec<_> = list
                    .iter()
                    .map(|i| json!({"name": i.name, "device_type": format!("{:?}", i.device_type), "backend": format!("{:?}", i.backend), "driver": i.driver}))
                    .collect();
                println!("{}", json!({ "adapters": v }));
            } else if list.is_empty() {
                println!("no adapters; {}", asparagus_vision::gpu::context::LAVAPIPE_HINT);
            } else {
                for i in &list {
                    println!("{}", describe(i));
                }
            }
        }
    }
    Ok(())
}

fn engine_config(cfg: &Config) -> asparagus_vision::engine::EngineConfig {
    asparagus_vision::engine::EngineConfig {
        arm_rate_hz: 100.0,
        pipeline: cfg.spear_pipeline().for_field(),
        gpu_max_clusters: cfg.gpu.max_clusters,
        top_view: cfg.top_view.clone(),
        ..Default::default()
    }
}

/// `run`: the engine on a simulated source, in real time against a Galil
/// controller (the loopback simulator by default) or on the frames' clock
/// against the rails model.
#[allow(clippy::too_many_arguments)]
fn run_engine(
    ecfg: &asparagus_vision::engine::EngineConfig,
    backend: Backend,
    source: &str,
    frames: usize,
    galil: &str,
    detector: &str,
    seed: u64,
    json: bool,
) -> anyhow::Result<serde_json::Value> {
    use asparagus_vision::engine::{BoxMask, Engine, Mount};
    use asparagus_vision::io::galil::{GalilClient, GalilSim, MotionController};
    use asparagus_vision::track::arm::SimRails;
    let profile = source
        .strip_prefix("sim:")
        .with_context(|| format!("source {source:?}: only sim:PROFILE sources exist so far"))?;
    if frames == 0 {
        bail!("--frames must be at least 1");
    }
    let sim = Simulator::new(Profile::parse(profile)?, TofConfig::default(), seed, frames * 4 + 1)?;
    let p = sim.profile.clone();
    let mount = Mount {
        height: p.camera_height,
        tilt_deg: p.tilt_deg,
        start_x: p.start_x,
    };
    let spears = sim.spear_labels();
    let modulus = 1u32 << 24;
    let backend_name = match &backend {
        Backend::Cpu => "cpu".to_string(),
        Backend::Gpu(ctx) => format!("gpu ({})", ctx.adapter_name()),
    };
    let realtime_run = galil != "model";
    eprintln!(
        "backend: {backend_name}, the whole frame ({}); source {source}; detector {detector}{}; controller {galil}",
        if matches!(backend, Backend::Cpu) {
            "no hardware GPU found or asked for"
        } else if ecfg.pipeline.soil.method == asparagus_vision::soil::PlaneMethod::Ransac {
            "one GPU submission per frame"
        } else {
            "MHM: one GPU submission per stage"
        },
        if realtime_run && detector != "truth" {
            " on its own thread (boxes shifted by the odometry)"
        } else {
            ""
        }
    );
    /// What the simulated camera feeds the engine with besides depth.
    struct Feed {
        spears: std::collections::HashSet<u16>,
        detector: Option<asparagus_vision::detect::sim::SimDetector>,
        /// In real time the detector runs on its own thread (then `detector` is `None`).
        worker: Option<asparagus_vision::detect::worker::DetectorWorker>,
        rgb_of: Vec<glam::Vec2>,
        seed: u64,
    }
    #[allow(clippy::too_many_arguments)]
    fn drive<M: MotionController>(
        mut engine: Engine<M>,
        sim: &Simulator,
        feed: &mut Feed,
        frames: usize,
        realtime: bool,
        json: bool,
        backend_name: &str,
        set_clock: &mut dyn FnMut(&mut M, f64),
    ) -> anyhow::Result<serde_json::Value> {
        let p = &sim.profile;
        // The wheel encoder: the QSB-D simulator on a pseudo-terminal, read
        // through the real client each frame (the simulator holds the count
        // the wheel has turned to).
        let qsb_sims = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let q2 = qsb_sims.clone();
        let mut qsb = asparagus_vision::io::qsb::QsbClient::with_opener(
            "sim",
            Default::default(),
            Box::new(move || {
                let (s, port) = asparagus_vision::io::qsb::QsbSim::start(80.0)?;
                q2.lock().unwrap_or_else(|e| e.into_inner()).push(s);
                Ok(port)
            }),
        )?;
        let start = std::time::Instant::now();
        let (mut k, mut done, mut skipped, mut last_line) = (0usize, 0usize, 0usize, 0.0f64);
        let mut enc_failures = 0;
        while done < frames {
            let t = if realtime {
                // Real time: the frame the camera would deliver now; the ones missed are skipped.
                let now = start.elapsed().as_secs_f64();
                let want = (now * p.fps) as usize;
                if want > k {
                    skipped += want - k;
                    k = want;
                }
                now
            } else {
                k as f64 / p.fps
            };
            let counts = ((sim.robot_x(k) - p.start_x) * p.counts_per_metre).round() as i64;
            if let Some(s) = qsb_sims.lock().unwrap_or_else(|e| e.into_inner()).last() {
                s.state.lock().unwrap_or_else(|e| e.into_inner()).count = counts.rem_euclid(1i64 << 24) as u32;
            }
            let count = match qsb.read_count() {
                Ok(r) => r.count,
                Err(e) => {
                    // Counted by the client; the frame is dropped (no odometry for it).
                    tracing::warn!("frame {k}: encoder: {e}");
                    enc_failures += 1;
                    if enc_failures > 100 {
                        bail!("the encoder failed 100 times in a row; last: {e}");
                    }
                    k += 1;
                    continue;
                }
            };
            enc_failures = 0;
            let result = match (feed.detector.as_mut(), feed.worker.as_ref()) {
                (_, Some(w)) => {
                    // The newest boxes, wherever the detector has got to; this
                    // frame is offered to it afterwards (taken only when idle).
                    let frame = sim.frame(k);
                    let latest = w.latest();
                    let r =
                        engine.frame_with_boxes(t, &frame.depth, count, k as u64, latest.as_ref(), &feed.rgb_of, 4.0);
                    let truth = asparagus_vision::detect::sim::truth_boxes(&frame, feed.seed);
                    w.offer(asparagus_vision::detect::worker::DetectorJob {
                        frame: k as u64,
                        robot_x: engine.robot_x,
                        rgb: frame.rgb,
                        truth: Some(truth),
                    });
                    r
                }
                (None, None) => {
                    let (depth, labels) = sim.depth_frame_labelled(k);
                    let mask = BoxMask::Labels {
                        labels: &labels,
                        spears: &feed.spears,
                    };
                    engine.frame(t, &depth, count, mask)
                }
                (Some(d), None) => {
                    let frame = sim.frame(k);
                    let boxes = asparagus_vision::engine::detector_boxes(d, &frame, feed.seed, 0.94)?;
                    let mask = BoxMask::Boxes {
                        boxes: &boxes,
                        rgb_of: &feed.rgb_of,
                        margin: 4.0,
                        shift: [0.0; 3],
                    };
                    engine.frame(t, &frame.depth, count, mask)
                }
            };
            if let Err(e) = result {
                tracing::warn!("frame {k} dropped: {e}");
            }
            let t_arm = if realtime {
                start.elapsed().as_secs_f64()
            } else {
                t + 0.5 / p.fps
            };
            engine.tick_arm(t_arm, set_clock)?;
            done += 1;
            k += 1;
            let el = start.elapsed().as_secs_f64();
            if !json && el - last_line >= 1.0 {
                last_line = el;
                eprintln!(
                    "t {:6.1} s  {:5.1} fps  dropped {}  skipped {}  confirmed {}  targets {}  harvested {}",
                    el,
                    done as f64 / el,
                    engine.stats.dropped,
                    skipped,
                    engine.all_entries().filter(|e| e.confirmed).count(),
                    engine.arm.targets,
                    engine.arm.grips.len()
                );
            }
        }
        let el = start.elapsed().as_secs_f64();
        Ok(json!({
            "frames": done, "dropped": engine.stats.dropped, "skipped": skipped, "seconds": el,
            "fps": done as f64 / el, "detections": engine.stats.detections,
            "confirmed": engine.all_entries().filter(|e| e.confirmed).count(),
            "targets": engine.arm.targets, "harvested": engine.arm.grips.len(), "aborted": engine.arm.aborted,
            "robot_x": engine.robot_x, "backend": backend_name, "encoder": qsb.stats,
            "boxes": {
                "frames": engine.stats.box_frames, "age_mean_frames": engine.stats.box_age_mean(),
                "age_max_frames": engine.stats.box_age_max, "before_first": engine.stats.no_boxes,
                "detected": feed.worker.as_ref().map(|w| w.counts().0),
                "detector_errors": feed.worker.as_ref().map(|w| w.counts().1),
            },
        }))
    }
    let lambda = 1.0 / p.counts_per_metre;
    let calib = sim::kinect_v2();
    let sim_detector = match detector {
        "truth" => None,
        other => Some(asparagus_vision::detect::sim::SimDetector::new(other)?),
    };
    let (sim_detector, worker) = match sim_detector {
        Some(d) if realtime_run => (
            None,
            Some(asparagus_vision::detect::worker::DetectorWorker::spawn(
                Box::new(d),
                0.94,
            )?),
        ),
        d => (d, None),
    };
    let mut feed = Feed {
        detector: sim_detector,
        worker,
        rgb_of: asparagus_vision::cpu::mask_warp::rgb_table(&sim.homography, calib.width, calib.height)?,
        spears,
        seed,
    };
    match galil {
        "model" => {
            let rails = SimRails::new(ecfg.arm.rails.clone());
            let engine = Engine::new(ecfg.clone(), backend, calib, mount, lambda, modulus, rails)?;
            drive(
                engine,
                &sim,
                &mut feed,
                frames,
                false,
                json,
                &backend_name,
                &mut |r: &mut SimRails, t| r.now = t,
            )
        }
        other => {
            let (_sim_handle, addr) = if other == "sim" {
                let g = GalilSim::start(0)?;
                let a = g.addr;
                (Some(g), a)
            } else {
                let a: std::net::SocketAddr = other
                    .parse()
                    .with_context(|| format!("--galil {other:?}: expected sim, model or HOST:PORT"))?;
                (None, a)
            };
            let client = GalilClient::connect(addr, ecfg.arm.rails.clone())?;
            let engine = Engine::new(ecfg.clone(), backend, calib, mount, lambda, modulus, client)?;
            drive(
                engine,
                &sim,
                &mut feed,
                frames,
                true,
                json,
                &backend_name,
                &mut |_: &mut GalilClient<std::net::TcpStream>, _| {},
            )
        }
    }
}

/// Rows of `n` numbers from a CSV file; a first line that is not numbers is a header.
fn read_csv(path: &std::path::Path, n: usize) -> anyhow::Result<Vec<Vec<f64>>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let mut rows = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Option<Vec<f64>> = line
            .split(',')
            .map(|x| x.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
            .collect();
        match f {
            Some(f) if f.len() == n => rows.push(f),
            _ if k == 0 => continue, // a header
            _ => bail!(
                "{}:{}: expected {n} comma-separated numbers, got {line:?}",
                path.display(),
                k + 1
            ),
        }
    }
    Ok(rows)
}
