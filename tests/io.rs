//! A harvester's I/O: frame sources by URI (`dir:`, `mcap:`), recording a
//! run as ROS 2 MCAP and replaying it, a real robot's configuration (the
//! workspace a real controller needs), a QSB-D on a pseudo-terminal named
//! by path, and labelled clouds out.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use asparagus_vision::io::mcap_source::{list_topics, Topics};
use asparagus_vision::io::source::SimFeed;
use asparagus_vision::run::{open_source, RunOptions, RunReport};
use asparagus_vision::{BackendChoice, Config};

mod common;
use common::{json, run};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn bag(name: &str) -> String {
    format!("mcap:{}", root().join("tests/data/ros").join(name).display())
}

/// A run in this process on the rails model, CPU backend.
fn run_model(cfg: &Config, source: &str, frames: usize, seed: u64, record: Option<&Path>) -> RunReport {
    let opts = RunOptions {
        source: source.into(),
        frames,
        galil: "model".into(),
        backend: BackendChoice::Cpu,
        seed,
        record: record.map(Path::to_path_buf),
        ..Default::default()
    };
    asparagus_vision::run::run(cfg, &opts, &AtomicBool::new(false), &mut |_| {}).unwrap()
}

/// What two runs decided, without the clock, memory, source name or recording.
fn decisions(r: &RunReport) -> RunReport {
    RunReport {
        seconds: 0.0,
        fps: 0.0,
        rss_mb: None,
        peak_rss_mb: None,
        time_ms: Default::default(),
        source: String::new(),
        recorded: None,
        ..r.clone()
    }
}

/// `sim --out D` then `run --source dir:D` is the simulated run itself:
/// the same detections, register, targets and grips, frame for frame.
#[test]
fn a_folder_sim_wrote_replays_as_the_simulated_row() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let r = json(&[
        "--json",
        "sim",
        "--profile",
        "field-nz",
        "--seed",
        "3",
        "--frames",
        "30",
        "--out",
        out,
    ]);
    assert_eq!(r["frames"], 30);
    assert!(dir.path().join("rig.toml").is_file() && dir.path().join("frames.csv").is_file());
    let cfg = Config::default();
    let from_dir = run_model(&cfg, &format!("dir:{out}"), 30, 1, None);
    let live = run_model(&cfg, "sim:field-nz", 30, 3, None);
    assert!(live.detections > 100 && live.confirmed > 5, "{live:?}");
    assert_eq!(decisions(&from_dir), decisions(&live));
    // A corrupt frame is dropped and counted; the run goes on.
    std::fs::write(dir.path().join("frame_00004_depth.png"), b"\x89PNG\r\n\x1a\n garbage").unwrap();
    let r = run_model(&cfg, &format!("dir:{out}"), 30, 1, None);
    assert_eq!((r.frames, r.unreadable), (29, 1), "{r:?}");
    // A folder of plain depth images without a rig needs the configuration's.
    let plain = tempfile::tempdir().unwrap();
    std::fs::copy(
        dir.path().join("frame_00000_depth.png"),
        plain.path().join("a_depth.png"),
    )
    .unwrap();
    let opts = RunOptions {
        source: format!("dir:{}", plain.path().display()),
        frames: 1,
        galil: "model".into(),
        backend: BackendChoice::Cpu,
        ..Default::default()
    };
    let e = asparagus_vision::run::run(&cfg, &opts, &AtomicBool::new(false), &mut |_| {})
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("[camera]"), "{e}");
}

/// Bags `rosbags` wrote (scripts/make-test-bags): 16UC1 in mm and 32FC1
/// in m give the PNG's depth exactly, and CameraInfo (plumb_bob,
/// rational_polynomial) its calibration; JPEG and bgr8 colour decode;
/// odometry becomes counts.
#[test]
fn bags_another_implementation_wrote_read_as_their_png() {
    let cfg = Config::default();
    let png = asparagus_vision::io::depth_image::read_depth_image(&root().join("tests/data/ros/depth.png")).unwrap();
    let want = asparagus_vision::CameraCalibration::load(&root().join("tests/data/ros/depth.toml")).unwrap();
    for name in ["depth16.mcap", "depth32.mcap"] {
        let mut o = open_source(&bag(name), &cfg, 1, 1, SimFeed::Full, &Topics::default()).unwrap();
        let c = o.source.depth_calibration().clone();
        assert_eq!(
            (c.width, c.height, c.fx, c.fy, c.cx, c.cy, c.depth_scale),
            (
                want.width,
                want.height,
                want.fx,
                want.fy,
                want.cx,
                want.cy,
                want.depth_scale
            ),
            "{name}"
        );
        assert!(c.distortion.is_zero());
        let f = o.source.next_frame().unwrap().unwrap();
        assert_eq!(f.depth.data, png.data, "{name}");
        assert_eq!(f.depth.timestamp, 1_700_000_000.0, "{name}");
        let rgb = f.rgb.as_ref().unwrap();
        assert_eq!(
            (rgb.width, rgb.height, rgb.data.len()),
            (160, 120, 160 * 120 * 3),
            "{name}"
        );
        let second = o.source.next_frame().unwrap().unwrap();
        assert!((second.depth.timestamp - 1_700_000_000.0 - 0.033_333_333).abs() < 1e-6);
        if name == "depth16.mcap" {
            // nav_msgs/Odometry x = 0.1 m at λ = 1e-4 m (the default).
            assert_eq!((f.encoder_counts, second.encoder_counts), (Some(0), Some(1000)));
        }
        assert!(o.source.next_frame().unwrap().is_none());
    }
    // `cloud --depth mcap:FILE` counts the PNG's valid points.
    let png_points = json(&[
        "--json",
        "cloud",
        "--depth",
        "tests/data/ros/depth.png",
        "--calib",
        "tests/data/ros/depth.toml",
        "--backend",
        "cpu",
    ])["valid_points"]
        .clone();
    assert!(png_points.as_u64().unwrap() > 10_000);
    for name in ["depth16.mcap", "depth32.mcap"] {
        let r = json(&["--json", "cloud", "--depth", &bag(name), "--backend", "cpu"]);
        assert_eq!(r["valid_points"], png_points, "{name}");
    }
    // A topic that is not there is named with the bag's listing.
    let want = Topics {
        depth: Some("/nope".into()),
        ..Default::default()
    };
    let e = open_source(&bag("depth16.mcap"), &cfg, 1, 1, SimFeed::Full, &want)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("no topic /nope") && e.contains("/camera/depth/image_rect_raw (sensor_msgs/msg/Image, 2)"),
        "{e}"
    );
}

/// `run --record` then `run --source mcap:` gives the recorded run's
/// detections, register, targets and harvests exactly; the recording has
/// the ROS 2 topics and types a viewer needs; a truncated one is read up
/// to the cut and the lost frames counted.
#[test]
fn a_recorded_run_replays_exactly_and_names_its_ros_types() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("R.mcap");
    let cfg = Config::default();
    // Seed 3: a row whose first 100 frames end in a harvest.
    let rec = run_model(&cfg, "sim:field-nz", 100, 3, Some(&path));
    assert!(rec.harvested > 0 && rec.targets > 0, "{rec:?}");
    let r = rec.recorded.as_ref().unwrap();
    assert_eq!(r.topics["/camera/depth/image_raw"], 100);
    let play = run_model(&cfg, &format!("mcap:{}", path.display()), 100, 3, None);
    assert_eq!(play.source, format!("mcap:{}", path.display()));
    assert_eq!(decisions(&play), decisions(&rec));
    let got: BTreeSet<(String, String)> = list_topics(&path)
        .unwrap()
        .into_iter()
        .map(|t| (t.topic, t.schema))
        .collect();
    let want: BTreeSet<(String, String)> = [
        ("/camera/depth/image_raw", "sensor_msgs/msg/Image"),
        ("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo"),
        ("/camera/color/image_raw", "sensor_msgs/msg/Image"),
        ("/asparagus/encoder", "asparagus_msgs/msg/EncoderCount"),
        ("/asparagus/boxes", "asparagus_msgs/msg/BoxArray"),
        ("/asparagus/residual", "sensor_msgs/msg/PointCloud2"),
        ("/asparagus/spears", "visualization_msgs/msg/MarkerArray"),
        ("/asparagus/register", "visualization_msgs/msg/MarkerArray"),
        ("/asparagus/targets", "visualization_msgs/msg/MarkerArray"),
        ("/asparagus/arm", "asparagus_msgs/msg/ArmEvent"),
        ("/asparagus/rig", "std_msgs/msg/String"),
        ("/tf", "tf2_msgs/msg/TFMessage"),
    ]
    .iter()
    .map(|(a, b)| (a.to_string(), b.to_string()))
    .collect();
    assert_eq!(got, want);
    // rosbags (another implementation) deserialises every message.
    let py = python();
    let out = std::process::Command::new(&py)
        .arg(root().join("scripts/read-bag"))
        .arg(&path)
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}", py.display()));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    for (topic, ty) in &want {
        assert!(
            text.contains(&format!("{topic} {ty} ")),
            "{topic} {ty} missing:\n{text}"
        );
    }
    assert!(text.contains(&format!("deserialised {}", r.messages)), "{text}");
    // Cut the file short: what is left replays, the rest is counted lost.
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let opts = RunOptions {
        source: format!("mcap:{}", cut.display()),
        frames: 100,
        galil: "model".into(),
        backend: BackendChoice::Cpu,
        ..Default::default()
    };
    let r = asparagus_vision::run::run(&cfg, &opts, &AtomicBool::new(false), &mut |_| {}).unwrap();
    assert!(r.frames > 30 && r.frames < 100 && r.unreadable == 1, "{r:?}");
    assert!(list_topics(&cut).err().unwrap().to_string().contains("cut.mcap"));
}

/// The Python that has `rosbags` (scripts/test makes .cache/py).
fn python() -> PathBuf {
    let p = std::env::var_os("AV_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".cache/py/bin/python"));
    assert!(
        p.is_file(),
        "{} not found: run scripts/test (it makes .cache/py with `rosbags`), or set AV_PYTHON to a python with `pip install rosbags`",
        p.display()
    );
    p
}

/// A real controller's address without `[workspace]` is refused before
/// anything is sent; with one, the controller sees only moves inside it.
#[test]
fn a_real_controller_needs_a_workspace_and_gets_no_move_outside_it() {
    use asparagus_vision::io::galil::GalilSim;
    let sim = GalilSim::start(0).unwrap();
    let opts = RunOptions {
        frames: 150,
        galil: sim.addr.to_string(),
        detector: "truth".into(),
        backend: BackendChoice::Cpu,
        ..Default::default()
    };
    let halt = AtomicBool::new(false);
    let e = asparagus_vision::run::run(&Config::default(), &opts, &halt, &mut |_| {})
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("[workspace]"), "{e}");
    assert!(
        sim.state.lock().unwrap().log.is_empty(),
        "nothing reached the controller"
    );
    // The same from a file: [galil] address and no [workspace].
    let text = format!("[galil]\naddress = \"{}\"\n", sim.addr);
    let file = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(file.path(), &text).unwrap();
    let (ok, _, err) = run(&[
        "--config",
        file.path().to_str().unwrap(),
        "run",
        "--frames",
        "5",
        "--detector",
        "truth",
        "--backend",
        "cpu",
    ]);
    assert!(!ok && err.contains("[workspace]"), "{err}");
    // A narrow box: y within ±5 cm, x to 0.8 m.
    let ws = asparagus_vision::track::motion::Workspace {
        min: [0.0, -0.05, 0.0],
        max: [0.8, 0.05, 0.3],
    };
    let cfg = Config::parse(&format!(
        "[galil]\naddress = \"{}\"\n[workspace]\nmin = {:?}\nmax = {:?}\n",
        sim.addr, ws.min, ws.max
    ))
    .unwrap();
    let r = asparagus_vision::run::run(&cfg, &opts, &halt, &mut |_| {}).unwrap();
    assert!(r.stop.stopped, "{r:?}");
    let log = sim.state.lock().unwrap().log.clone();
    let moves: Vec<[f64; 3]> = log
        .iter()
        .filter_map(|c| c.strip_prefix("PA "))
        .map(|a| {
            let v: Vec<f64> = a
                .split(',')
                .map(|x| x.trim().parse::<f64>().unwrap() / 40_000.0)
                .collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    assert!(!moves.is_empty() && r.targets > 0, "{r:?} {log:?}");
    for m in &moves {
        for i in 0..3 {
            assert!(
                m[i] >= ws.min[i] - 1e-4 && m[i] <= ws.max[i] + 1e-4,
                "{m:?} outside {ws:?}"
            );
        }
    }
}

/// `run --encoder PATH` reads a QSB-D simulator that another process
/// serves on a pseudo-terminal (`asparagus-vision qsb-sim`), end to end.
#[test]
fn a_qsb_on_a_pseudo_terminal_named_by_path_feeds_the_run() {
    use std::io::BufRead;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_asparagus-vision"))
        .args(["qsb-sim", "--speed", "0.3"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let path = line.trim().to_string();
    assert!(path.starts_with("/dev/"), "{path:?}");
    let opts = RunOptions {
        frames: 20,
        galil: "model".into(),
        encoder: path.clone(),
        backend: BackendChoice::Cpu,
        ..Default::default()
    };
    let r = asparagus_vision::run::run(&Config::default(), &opts, &AtomicBool::new(false), &mut |_| {});
    let _ = child.kill();
    let _ = child.wait();
    let r = r.unwrap();
    assert_eq!((r.frames, r.dropped), (20, 0), "{r:?}");
    assert!(r.encoder["replies"].as_u64().unwrap() >= 20, "{:?}", r.encoder);
    // The wheel turned while the run read it: the odometry moved on.
    assert!(r.robot_x > 0.0, "{r:?}");
    // A port that is not there is an error naming it.
    let opts = RunOptions {
        encoder: "/dev/no-such-qsb".into(),
        ..opts
    };
    let e = asparagus_vision::run::run(&Config::default(), &opts, &AtomicBool::new(false), &mut |_| {})
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("/dev/no-such-qsb"), "{e}");
}

/// `cluster --out` writes the clustered points with their labels: as many
/// points per label as the report's cluster sizes, in PCD and PLY.
#[test]
fn clusters_out_carry_a_label_per_point() {
    let dir = tempfile::tempdir().unwrap();
    let frame = "data/depth_frames/pcl_openni_2012/frame_20121214T142256.332395_depth.tiff";
    for ext in ["pcd", "ply"] {
        let out = dir.path().join(format!("c.{ext}"));
        let r = json(&[
            "--json",
            "cluster",
            "--input",
            frame,
            "--calib",
            "calibration/openni_525.toml",
            "--out",
            out.to_str().unwrap(),
        ]);
        let sizes: Vec<u64> = r["clusters"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert!(sizes.len() >= 3, "{sizes:?}");
        let b = std::fs::read(&out).unwrap();
        let end = if ext == "pcd" { "DATA binary\n" } else { "end_header\n" };
        let at = b.windows(end.len()).position(|w| w == end.as_bytes()).unwrap() + end.len();
        let mut count = vec![0u64; sizes.len()];
        for rec in b[at..].chunks_exact(16) {
            let l = u32::from_le_bytes([rec[12], rec[13], rec[14], rec[15]]) as usize;
            count[l - 1] += 1;
        }
        assert_eq!(count, sizes, "{ext}");
    }
}
