//! The engine end to end: the run loop called as a library function, and
//! from the command line `run` against the Galil simulator (real time) and
//! the rails model, on the CPU and on lavapipe, with a configuration file;
//! `eval harvest` deterministic per seed; `calibrate encoder | hand-eye | homography`.

use std::process::Command;

use asparagus_vision::run::{RunOptions, RunReport};
use asparagus_vision::{BackendChoice, Config};

mod common;
use common::{json, run};

/// The run loop in this process: `frames` frames on the rails model, CPU backend.
fn run_in_process(cfg: &Config, frames: usize) -> RunReport {
    let opts = RunOptions {
        frames,
        galil: "model".into(),
        backend: BackendChoice::Cpu,
        ..Default::default()
    };
    let mut seconds = 0;
    let halt = std::sync::atomic::AtomicBool::new(false);
    let r = asparagus_vision::run::run(cfg, &opts, &halt, &mut |_| seconds += 1).unwrap();
    assert!(seconds <= 1 + r.seconds as usize, "progress is heard once a second");
    r
}

/// `--seconds` ends a run that `--frames` would not have ended yet, and not
/// before its time.
#[test]
fn a_run_ends_after_its_seconds() {
    let opts = RunOptions {
        frames: 1_000_000,
        seconds: Some(1.5),
        galil: "model".into(),
        detector: "truth".into(),
        backend: BackendChoice::Cpu,
        cycle: Some(10),
        ..Default::default()
    };
    let halt = std::sync::atomic::AtomicBool::new(false);
    let r = asparagus_vision::run::run(&Config::default(), &opts, &halt, &mut |_| {}).unwrap();
    assert!(r.frames > 0 && r.frames < 1_000_000, "{}", r.frames);
    assert!((1.5..4.0).contains(&r.seconds), "{} s", r.seconds);
    assert!(!r.interrupted);
}

#[test]
fn the_run_loop_is_a_library_function_and_takes_the_cloud_section() {
    let cfg = Config::default();
    let r = run_in_process(&cfg, 12);
    assert_eq!((r.frames, r.dropped, r.skipped), (12, 0, 0), "{r:?}");
    assert!(r.detections > 20 && r.confirmed > 0, "{r:?}");
    assert_eq!(r.backend, "cpu");
    assert_eq!(r.source, "sim:field-nz");
    // Where the time went: every frame timed, the detector (in the loop
    // on the frames' clock) apart from the engine.
    let t = &r.time_ms;
    assert_eq!(
        (t.engine.frames, t.source.frames, t.encoder.frames),
        (12, 12, 12),
        "{t:?}"
    );
    assert!(
        t.engine.median > 0.0 && t.engine.median <= t.engine.p99 && t.engine.p99 <= t.engine.max,
        "{t:?}"
    );
    assert_eq!(t.detector.map(|d| d.frames), Some(12), "{t:?}");
    // The same run again: the same report but for the clock.
    let again = run_in_process(&cfg, 12);
    assert_eq!(
        RunReport {
            seconds: 0.0,
            fps: 0.0,
            rss_mb: None,
            peak_rss_mb: None,
            time_ms: Default::default(),
            ..again
        },
        RunReport {
            seconds: 0.0,
            fps: 0.0,
            rss_mb: None,
            peak_rss_mb: None,
            time_ms: Default::default(),
            ..r.clone()
        }
    );
    // `[cloud]` reaches the engine: points beyond 1.4 m are gone, and with
    // them the far spears (the camera sees the row out to about 4 m).
    let mut near = cfg.clone();
    near.cloud.z_max = 1.4;
    let n = run_in_process(&near, 12);
    assert!(
        n.detections < r.detections * 3 / 4,
        "z_max 1.4 m: {} of {}",
        n.detections,
        r.detections
    );
    assert!(n.detections > 0, "{n:?}");
}

#[test]
fn run_completes_against_the_galil_simulator_and_the_rails_model() {
    for galil in ["sim", "model"] {
        let v = json(&["run", "--frames", "40", "--galil", galil, "--json"]);
        assert_eq!(v["frames"], 40, "{v}");
        assert_eq!(v["dropped"], 0, "{v}");
        assert!(v["detections"].as_u64().unwrap() > 0, "{v}");
        assert!(v["robot_x"].as_f64().unwrap() > 0.0, "{v}");
        let b = &v["boxes"];
        if galil == "sim" {
            // Real time: the detector on its own thread, its boxes' age counted.
            assert!(b["frames"].as_u64().unwrap() > 30, "{v}");
            assert!(b["detected"].as_u64().unwrap() > 0 && b["detector_errors"] == 0, "{v}");
            assert!(b["age_mean_frames"].as_f64().unwrap() >= 0.0, "{v}");
        } else {
            // On the frames' clock: detected in the frame loop (deterministic), no ages.
            assert_eq!(b["frames"], 0, "{v}");
        }
    }
    // On lavapipe (cloud, plane and clusters as GPU kernels) the same detections as on the CPU.
    let cpu = json(&["run", "--frames", "8", "--galil", "model", "--backend", "cpu", "--json"]);
    let gpu = json(&["run", "--frames", "8", "--galil", "model", "--backend", "gpu", "--json"]);
    assert!(gpu["backend"].as_str().unwrap().starts_with("gpu"), "{gpu}");
    for k in ["detections", "confirmed", "targets", "frames"] {
        assert_eq!(cpu[k], gpu[k], "{k}: cpu {cpu} gpu {gpu}");
    }
    // MHM on the GPU backend: the one-submission frame with MHM's kernels.
    let mhm = std::env::temp_dir().join(format!("asparagus-mhm-{}.toml", std::process::id()));
    std::fs::write(&mhm, "[soil]\nmethod = \"mhm\"\n").unwrap();
    let m = json(&[
        "run",
        "--frames",
        "4",
        "--galil",
        "model",
        "--backend",
        "gpu",
        "--json",
        "--config",
        mhm.to_str().unwrap(),
    ]);
    let _ = std::fs::remove_file(&mhm);
    assert!(m["dropped"] == 0 && m["detections"].as_u64().unwrap() > 0, "{m}");
    let (ok, _, err) = run(&["run", "--frames", "5", "--galil", "nonsense"]);
    assert!(!ok && err.contains("expected sim, model or HOST:PORT"), "{err}");
    let (ok, _, err) = run(&["run", "--frames", "5", "--source", "camera:0"]);
    assert!(
        !ok && err.contains("expected sim:PROFILE, dir:PATH, mcap:FILE, genicam:[DEVICE_ID] or kinect2:[SERIAL]"),
        "{err}"
    );
}

/// Everything but the wall clock.
/// A run's report without what the clock and the allocator decide.
fn untimed(mut v: serde_json::Value) -> serde_json::Value {
    let o = v.as_object_mut().unwrap();
    for k in ["seconds", "fps", "rss_mb", "peak_rss_mb", "time_ms"] {
        o.remove(k);
    }
    v
}

#[test]
fn the_printed_defaults_read_back_to_the_same_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("d.toml");
    let (ok, text, err) = run(&["config", "--defaults"]);
    assert!(ok, "{err}");
    assert!(
        text.contains("[galil]") && text.contains("# workspace = (unset)") && text.contains("# "),
        "{text}"
    );
    std::fs::write(&d, &text).unwrap();
    let args = [
        "run",
        "--frames",
        "30",
        "--galil",
        "model",
        "--backend",
        "cpu",
        "--json",
    ];
    let plain = json(&args);
    let mut with = vec!["--config", d.to_str().unwrap()];
    with.extend(args);
    let configured = json(&with);
    assert_eq!(untimed(plain.clone()), untimed(configured), "{plain}");
    // A value changed in the file changes the run.
    std::fs::write(&d, text.replace("z_max = 8.0", "z_max = 1.4")).unwrap();
    let near = json(&with);
    assert!(near["detections"].as_u64() < plain["detections"].as_u64(), "{near}");
    // A bad value is refused at load, naming the file, the section and the field.
    for (bad, want) in [
        ("[soil.ransac]\nhypotheses = 0\n", "[soil.ransac] hypotheses = 0"),
        (
            "[soil.ransac]\nrefine_rounds = 4294967295\n",
            "[soil.ransac] refine_rounds",
        ),
        ("[soil.ransac]\nthreshold = nan\n", "[soil.ransac] threshold = NaN"),
        ("[cluster]\ntolerance = -0.02\n", "[cluster] tolerance = -0.02"),
        (
            "[cluster]\nmin_size = 200\nmax_size = 100\n",
            "[cluster] min_size = 200 exceeds max_size = 100",
        ),
    ] {
        std::fs::write(&d, bad).unwrap();
        let (ok, _, err) = run(&with);
        assert!(!ok && err.contains(want) && err.contains("d.toml"), "{bad:?}: {err}");
    }
}

#[test]
fn eval_harvest_is_deterministic_per_seed() {
    let args = [
        "eval",
        "harvest",
        "--speeds",
        "0.7",
        "--sections",
        "1",
        "--length",
        "2",
        "--fps",
        "6",
        "--json",
    ];
    let a = json(&args);
    let (ok, out, err) = run(&args);
    assert!(ok, "{err}");
    assert_eq!(serde_json::from_str::<serde_json::Value>(&out).unwrap(), a);
    // Stderr is a pipe here, not a terminal: no progress bar, no carriage return.
    assert!(!err.contains('\r'), "{err:?}");
    let s = &a["speeds"][0];
    for block in ["all_detections", "targets_only", "harvests"] {
        let e = s[block]["entries"].as_u64().unwrap();
        let sum: u64 = ["tp", "fp", "fn_"].iter().map(|k| s[block][k].as_u64().unwrap()).sum();
        assert_eq!(e, sum, "{block}: {s}");
    }
    // Every spear of the section, and every confirmed entry with no spear of its own.
    let u = &s["unmatched"];
    let unmatched = u["phantom_entries"].as_u64().unwrap() + u["duplicate_entries"].as_u64().unwrap();
    assert_eq!(
        s["all_detections"]["entries"].as_u64().unwrap(),
        s["spears"].as_u64().unwrap() + unmatched,
        "{s}"
    );
    assert_eq!(s["all_detections"]["unmatched"].as_u64().unwrap(), unmatched, "{s}");
    assert_eq!(s["skipped"]["frames"], s["dropped_frames"], "{s}");
    assert!(s["spears"].as_u64().unwrap() > 5, "{s}");
    let mut other = args.to_vec();
    other.extend(["--seed", "2"]);
    assert_ne!(json(&other), a, "another seed, another row");
}

#[test]
fn eval_harvest_regulated_runs_on_the_constant_rows_and_slows_for_targets() {
    let args = [
        "eval",
        "harvest",
        "--speeds",
        "0.7",
        "--speed-control",
        "constant,adaptive",
        "--max-speed",
        "0.7",
        "--sections",
        "1",
        "--length",
        "3",
        "--fps",
        "6",
        "--json",
    ];
    let a = json(&args);
    let (c, r) = (&a["speeds"][0], &a["speeds"][1]);
    assert_eq!(
        (c["control"].as_str(), r["control"].as_str()),
        (Some("constant"), Some("adaptive"))
    );
    // The same spears: the regulated run takes the constant run's rows.
    assert_eq!(c["spears"], r["spears"], "{a}");
    assert_eq!(c["eligible"], r["eligible"], "{a}");
    let v = |x: &serde_json::Value| x["mean_speed"].as_f64().unwrap();
    assert!((v(c) - 0.7).abs() < 0.02, "{c}");
    assert!(r["targets"].as_u64().unwrap() > 0, "{r}");
    assert!(v(r) < 0.65 && v(r) > 0.05, "it slowed down for its targets: {r}");
    let per_hour = |x: &serde_json::Value| x["harvested_per_hour"].as_f64().unwrap();
    let h = |x: &serde_json::Value| x["harvests"]["tp"].as_f64().unwrap();
    assert!(
        (per_hour(r) - h(r) * 3600.0 * v(r) / 3.0).abs() < 1e-6 * per_hour(r).max(1.0),
        "{r}"
    );
    assert!(h(r) >= h(c), "{a}");
    let (ok, _, err) = run(&["eval", "harvest", "--max-speed", "0.5"]);
    assert!(!ok && err.contains("--speed-control adaptive"), "{err}");
}

#[test]
fn eval_failures_prints_the_seven_classes_beside_the_thesis() {
    let a = json(&["eval", "failures", "--frames", "3", "--json"]);
    let rows = a["classes"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["class"].as_str().unwrap()).collect();
    assert_eq!(names, ["CE1", "CE2", "CE3", "SE1", "SE2", "SE3", "SE4", "Unknown"]);
    let counted: u64 = rows.iter().map(|r| r["count"].as_u64().unwrap()).sum();
    assert_eq!(
        counted,
        a["missed"].as_u64().unwrap() + a["false_models"].as_u64().unwrap(),
        "{a}"
    );
    assert!(counted > 0 && a["spears"].as_u64().unwrap() > 10, "{a}");
    let share: f64 = rows.iter().map(|r| r["share"].as_f64().unwrap()).sum();
    assert!((share - 100.0).abs() < 1e-6, "{a}");
    assert_eq!(rows[3]["thesis_count"], 53);
    assert_eq!(rows[3]["thesis_line"], 8403);
    let (ok, out, _) = run(&["eval", "failures", "--frames", "2"]);
    assert!(ok && out.contains("SE4") && out.contains("thesis share"), "{out}");
}

#[test]
fn calibrate_encoder_fits_lambda() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("pairs.csv");
    std::fs::write(&p, "distance_m,counts\n1.0,2000\n2.0,4001\n0.5,999\n").unwrap();
    let v = json(&["calibrate", "encoder", "--pairs", p.to_str().unwrap(), "--json"]);
    assert!((v["lambda_m_per_count"].as_f64().unwrap() - 0.0005).abs() < 1e-6, "{v}");
    std::fs::write(&p, "1.0,2000\nnot,a number\n").unwrap();
    let (ok, _, err) = run(&["calibrate", "encoder", "--pairs", p.to_str().unwrap()]);
    assert!(!ok && err.contains(":2: expected 2 comma-separated numbers"), "{err}");
    // A first row with `nan` is data that is not finite, not a header.
    std::fs::write(&p, "nan,2000\n1.0,2000\n2.0,4001\n").unwrap();
    let (ok, _, err) = run(&["calibrate", "encoder", "--pairs", p.to_str().unwrap()]);
    assert!(!ok && err.contains(":1: NaN is not a finite number"), "{err}");
}

#[test]
fn calibrate_hand_eye_recovers_a_known_transform() {
    // Base = R_z(90°) cam + (1, 2, 3): (x, y, z) -> (-y + 1, x + 2, z + 3).
    let cam = [
        [0.1, 0.2, 1.0],
        [0.3, -0.1, 1.2],
        [-0.2, 0.0, 0.9],
        [0.0, 0.3, 1.1],
        [0.25, 0.25, 1.3],
    ];
    let mut csv = String::from("cx,cy,cz,bx,by,bz\n");
    for c in cam {
        csv += &format!(
            "{},{},{},{},{},{}\n",
            c[0],
            c[1],
            c[2],
            -c[1] + 1.0,
            c[0] + 2.0,
            c[2] + 3.0
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("he.csv");
    let out = dir.path().join("he.toml");
    std::fs::write(&p, csv).unwrap();
    let v = json(&[
        "calibrate",
        "hand-eye",
        "--pairs",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(v["rms_m"].as_f64().unwrap() < 1e-9, "{v}");
    let t: Vec<f64> = v["translation"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(
        (t[0] - 1.0).abs() < 1e-9 && (t[1] - 2.0).abs() < 1e-9 && (t[2] - 3.0).abs() < 1e-9,
        "{v}"
    );
    let r0: Vec<f64> = v["rotation_rows"][0]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!((r0[1] + 1.0).abs() < 1e-9, "first row is (0, -1, 0): {v}");
    assert!(std::fs::read_to_string(&out).unwrap().contains("[hand_eye]"));
}

#[test]
fn calibrate_homography_fits_exact_pairs() {
    // u' = 0.5 u + 10, v' = 0.5 v + 20 (a scaling homography).
    let mut csv = String::from("ru,rv,du,dv\n");
    for k in 0..12 {
        let (u, v) = (40.0 * (k % 4) as f64, 30.0 * (k / 4) as f64);
        csv += &format!("{u},{v},{},{}\n", 0.5 * u + 10.0, 0.5 * v + 20.0);
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("h.csv");
    let out = dir.path().join("h.toml");
    std::fs::write(&p, csv).unwrap();
    let v = json(&[
        "calibrate",
        "homography",
        "--pairs",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(v["rmse_px"].as_f64().unwrap() < 1e-6, "{v}");
    assert!((v["rgb_to_depth"][0][0].as_f64().unwrap() - 0.5).abs() < 1e-9, "{v}");
    let t: toml::Value = toml::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert!(t["homography"]["rgb_to_depth"].as_array().unwrap().len() == 3);
}

#[test]
fn eval_detector_on_simulated_frames() {
    let v = json(&[
        "eval",
        "detector",
        "--sim-profile",
        "perfect",
        "--frames",
        "8",
        "--json",
    ]);
    assert_eq!(v["best"]["f1"].as_f64().unwrap(), 1.0, "{}", v["best"]);
    assert!(v["labels"].as_u64().unwrap() > 20);
    // The thesis profile is calibrated on 500 frames (README); a few frames land near it.
    let v = json(&[
        "eval",
        "detector",
        "--sim-profile",
        "thesis",
        "--frames",
        "30",
        "--json",
    ]);
    let f1 = v["best"]["f1"].as_f64().unwrap();
    assert!((0.6..0.86).contains(&f1), "{f1}");
    let (ok, _, err) = run(&["eval", "detector", "--sim-profile", "clairvoyant", "--frames", "1"]);
    assert!(
        !ok && err.contains("expected thesis, thesis-independent or perfect"),
        "{err}"
    );
}

/// The ONNX path end to end: two simulated frames written by `sim`, the
/// committed test model; and without the library, a clear error.
#[test]
fn eval_detector_through_onnx_runtime() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let (ok, _, err) = run(&["sim", "--frames", "2", "--out", d]);
    assert!(ok, "{err}");
    let args = [
        "eval",
        "detector",
        "--images",
        d,
        "--labels",
        d,
        "--model",
        "models/test_detector.onnx",
        "--json",
    ];
    let v = json(&args);
    assert_eq!(v["images"], 2, "{v}");
    assert!(v["detector"].as_str().unwrap().starts_with("onnx:"), "{v}");
    let out = Command::new(env!("CARGO_BIN_EXE_asparagus-vision"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env_remove("ORT_DYLIB_PATH")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("ONNX Runtime library not found"),
        "{err}"
    );
}

/// A configuration for a controller named by address: the rails'
/// workspace set, as a real controller requires.
fn rig_config() -> Config {
    Config {
        workspace: Some(asparagus_vision::track::motion::Workspace::simulated()),
        ..Default::default()
    }
}

/// `frames` frames in real time against `sim`, the truth mask, the CPU backend.
fn against(sim: &asparagus_vision::io::galil::GalilSim, frames: usize) -> RunOptions {
    RunOptions {
        frames,
        galil: sim.addr.to_string(),
        detector: "truth".into(),
        backend: BackendChoice::Cpu,
        ..Default::default()
    }
}

/// The commands the simulator saw after the last move began.
fn after_last_move(log: &[String]) -> Vec<String> {
    let k = log.iter().rposition(|c| c.starts_with("BG")).map_or(0, |k| k + 1);
    log[k..].to_vec()
}

#[test]
fn every_run_ends_with_a_safe_stop_the_controller_sees_last() {
    use asparagus_vision::io::galil::GalilSim;
    let sim = GalilSim::start(0).unwrap();
    let opts = against(&sim, 20);
    let halt = std::sync::atomic::AtomicBool::new(false);
    let r = asparagus_vision::run::run(&rig_config(), &opts, &halt, &mut |_| {}).unwrap();
    assert!(r.stop.stopped && !r.stop.aborted && r.stop.errors.is_empty(), "{r:?}");
    assert_eq!(r.stop.outputs_cleared, vec![1]);
    let log = sim.state.lock().unwrap().log.clone();
    assert_eq!(
        log[log.len() - 2..],
        ["ST ABC".to_string(), "CB 1".to_string()],
        "{log:?}"
    );
    // Asked to halt before the first frame: no frame, still the stop; the
    // controller named by host name (localhost) as by address.
    let halt = std::sync::atomic::AtomicBool::new(true);
    let by_name = RunOptions {
        galil: format!("localhost:{}", sim.addr.port()),
        ..opts.clone()
    };
    let r = asparagus_vision::run::run(&rig_config(), &by_name, &halt, &mut |_| {}).unwrap();
    assert!(r.interrupted && r.frames == 0 && r.stop.stopped, "{r:?}");
    for bad in ["localhost", "localhost:70000", ":23", "no-such-host.invalid:23"] {
        let o = RunOptions {
            galil: bad.into(),
            ..opts.clone()
        };
        let e = asparagus_vision::run::run(&rig_config(), &o, &halt, &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("--galil {bad:?}")) && e.contains("HOST:PORT"),
            "{e}"
        );
    }
}

#[test]
fn sigint_stops_the_axes_and_clears_the_outputs() {
    use asparagus_vision::io::galil::GalilSim;
    let sim = GalilSim::start(0).unwrap();
    let addr = sim.addr.to_string();
    // A real controller's address needs the rails' workspace from the file.
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("rig.toml");
    std::fs::write(&cfg, "[workspace]\nmin = [0.0, -0.35, 0.0]\nmax = [1.2, 0.35, 0.3]\n").unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_asparagus-vision"))
        .args([
            "--config",
            cfg.to_str().unwrap(),
            "run",
            "--frames",
            "5000",
            "--galil",
            &addr,
            "--detector",
            "truth",
            "--backend",
            "cpu",
            "--json",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the engine has connected and run for a while, then interrupt it.
    let t0 = std::time::Instant::now();
    while sim.state.lock().unwrap().log.is_empty() {
        assert!(t0.elapsed().as_secs() < 60, "the run never reached the controller");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    std::thread::sleep(std::time::Duration::from_secs(3));
    let ok = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["interrupted"] == true && v["stop"]["stopped"] == true, "{v}");
    let log = sim.state.lock().unwrap().log.clone();
    let tail = after_last_move(&log);
    let stop = log.iter().rposition(|c| c == "ST ABC").expect("a stop was sent");
    assert_eq!(
        log[stop..],
        ["ST ABC".to_string(), "CB 1".to_string()],
        "nothing after the stop: {tail:?}"
    );
    assert_eq!(sim.state.lock().unwrap().outputs, 0);
}

/// Each fault the Galil simulator plays mid-move (an axis that never
/// settles, a reply cut mid-line, the connection dropped) ends the run with
/// an error naming it, after a safe stop the controller sees last.
#[test]
fn a_controller_fault_mid_move_ends_in_a_safe_stop() {
    use asparagus_vision::io::galil::{Faults, GalilSim};
    let cases = [
        (
            Faults {
                never_settle: true,
                ..Default::default()
            },
            "motion timeout",
        ),
        (
            Faults {
                cut_reply_mid_move: true,
                ..Default::default()
            },
            "no reply",
        ),
        (
            Faults {
                drop_mid_move: true,
                ..Default::default()
            },
            // Closed, reset or a broken pipe, as the timing of the drop falls.
            "connection closed|Connection reset|Broken pipe",
        ),
    ];
    for (faults, want) in cases {
        let sim = GalilSim::with_faults(0, faults.clone()).unwrap();
        let opts = against(&sim, 3000);
        let halt = std::sync::atomic::AtomicBool::new(false);
        let e = asparagus_vision::run::run(&rig_config(), &opts, &halt, &mut |_| {})
            .expect_err("the fault ends the run")
            .to_string();
        let named = want.split('|').any(|w| e.contains(w));
        assert!(
            named && e.contains("then the safe stop: stopped true"),
            "{faults:?}: {e}"
        );
        let log = sim.state.lock().unwrap().log.clone();
        assert!(
            log.iter().any(|c| c.starts_with("BG")),
            "{faults:?}: no move began: {log:?}"
        );
        assert_eq!(
            log[log.len() - 2..],
            ["ST ABC".to_string(), "CB 1".to_string()],
            "{faults:?}: {log:?}"
        );
    }
}

/// A run on a field counts its history and keeps none of it (memory stays
/// flat however long it runs: `scripts/soak`); an evaluation keeps it all.
/// Fed by a cycled source (`--cycle`), which carries time and counts on.
#[test]
fn a_long_run_counts_its_history_and_keeps_none() {
    use asparagus_vision::io::source::{Cycle, DataFrame};
    use asparagus_vision::run::{drive, BoxFeed, Clock, Odometry};
    use asparagus_vision::track::arm::SimRails;
    struct Counts;
    impl Odometry for Counts {
        fn count(&mut self, f: &DataFrame) -> asparagus_vision::Result<u32> {
            Ok(f.encoder_counts.unwrap().rem_euclid(1 << 24) as u32)
        }
        fn report(&self) -> serde_json::Value {
            serde_json::Value::Null
        }
    }
    for keep in [false, true] {
        let (mut engine, src, spears) = common::sim_engine(asparagus_vision::Backend::Cpu, 1, 30);
        engine.keep_history(keep);
        let mut source = Cycle::new(Box::new(src), 30).unwrap();
        let halt = std::sync::atomic::AtomicBool::new(false);
        let r = drive(
            &mut engine,
            &mut source,
            &mut Counts,
            &mut BoxFeed::Truth { spears },
            Clock::Frames,
            400,
            None,
            &mut |r: &mut SimRails, t| r.now = t,
            &halt,
            &mut |_| {},
            None,
        )
        .unwrap();
        let s = &engine.stats;
        assert_eq!(r.frames, 400);
        assert!(
            s.cropped > 0 && s.cropped_confirmed > 0 && r.harvested > 0,
            "{s:?} {r:?}"
        );
        assert_eq!(r.harvested, engine.harvested());
        assert_eq!(r.confirmed, engine.confirmed());
        assert!(r.confirmed as u64 > s.cropped_confirmed, "{r:?}");
        if keep {
            assert_eq!(engine.archive.len() as u64, s.cropped);
            assert_eq!(engine.arm.grips.len(), r.harvested);
        } else {
            assert!(engine.archive.is_empty() && engine.arm.grips.is_empty(), "{s:?}");
            assert_eq!(s.grips_forgotten as usize, r.harvested);
        }
    }
}

/// In real time a source that could give frames sooner than the camera's
/// rate (a cycled one) waits for each to be due: the loop never runs ahead
/// of a 30 frames/s camera (frames taken and skipped over the elapsed time);
/// the report says where the time went, the source's own time apart from
/// the engine's.
#[test]
fn a_fast_source_waits_for_the_camera_in_real_time() {
    use asparagus_vision::io::galil::GalilSim;
    let sim = GalilSim::start(0).unwrap();
    let opts = RunOptions {
        cycle: Some(5),
        ..against(&sim, 15)
    };
    let halt = std::sync::atomic::AtomicBool::new(false);
    let r = asparagus_vision::run::run(&rig_config(), &opts, &halt, &mut |_| {}).unwrap();
    assert_eq!(r.frames, 15, "{r:?}");
    let camera = (r.frames + r.skipped - 1) as f64 / 30.0;
    assert!(r.seconds >= camera, "{} s for {camera} s of camera: {r:?}", r.seconds);
    assert!(r.source.contains("cycled"), "{}", r.source);
    let t = &r.time_ms;
    assert!(
        t.source.median < 1000.0 / 30.0 && t.engine.frames == 15 && t.detector.is_none(),
        "{t:?}"
    );
}

/// An engine on the CPU told `mount`, run on `sim`'s first `frames`
/// frames with the truth's spear labels as the mask, the encoder reading
/// `over` more than the travel; the engine after them.
fn sim_engine(
    sim: &asparagus_vision::sim::Simulator,
    frames: usize,
    cfg: asparagus_vision::engine::EngineConfig,
    mount: asparagus_vision::engine::Mount,
    over: f64,
) -> asparagus_vision::engine::Engine<asparagus_vision::track::arm::SimRails> {
    use asparagus_vision::mask::BoxMask;
    let p = &sim.profile;
    let labels = sim.spear_labels();
    let rails = asparagus_vision::track::arm::SimRails::new(cfg.arm.rails.clone());
    let mut engine = asparagus_vision::engine::Engine::new(
        cfg,
        asparagus_vision::backend::Backend::Cpu,
        asparagus_vision::sim::kinect_v2(),
        mount,
        1.0 / p.counts_per_metre,
        1 << 24,
        rails,
    )
    .unwrap();
    for k in 0..frames {
        let (depth, l) = sim.depth_frame_labelled(k);
        let travel = sim.robot_x(k) - p.start_x;
        let count = (travel * (1.0 + over) * p.counts_per_metre).round() as u32;
        let mask = BoxMask::Labels {
            labels: &l,
            spears: &labels,
        };
        engine.frame(k as f64 / p.fps, &depth, count, mask).unwrap();
    }
    engine
}

/// Told a mount 0.5° and 8 mm off, the engine tracks the simulated camera's
/// tilt and height from the soil planes of its frames; with
/// `mount_smoothing = 0` it keeps what it was told.
#[test]
fn the_engine_tracks_its_mount_from_the_soil_plane() {
    use asparagus_vision::engine::{EngineConfig, Mount};
    use asparagus_vision::sim::{Profile, Simulator, TofConfig};
    let frames = 40;
    let sim = Simulator::new(Profile::parse("field-nz").unwrap(), TofConfig::default(), 3, frames).unwrap();
    let p = &sim.profile;
    let told = Mount {
        height: p.camera_height - 0.008,
        tilt_deg: p.tilt_deg + 0.5,
        start_x: p.start_x,
    };
    let run = |smoothing: f64| {
        let mut cfg = EngineConfig::default();
        cfg.engine.mount_smoothing = smoothing;
        let engine = sim_engine(&sim, frames, cfg, told.clone(), 0.0);
        (engine.mount(), engine.mount_estimate().updates)
    };
    let (tracked, updates) = run(0.05);
    assert_eq!(updates, frames as u64);
    assert!((tracked.tilt_deg - p.tilt_deg).abs() < 0.05, "{tracked:?}");
    assert!((tracked.height - p.camera_height).abs() < 0.002, "{tracked:?}");
    let (fixed, updates) = run(0.0);
    assert_eq!((fixed, updates), (told.clone(), 0));
}

/// An encoder that over-reads the travel by 2 %: the engine finds the
/// over-read in the drift of the register's points and corrects its
/// odometry; with `slip_gain = 0` it keeps λ as told. The row has the lab's
/// sensor and the engine the lab's 1 cm soil band: with the default 1.5 cm
/// band ŝ reads 0.0150 on this row (`docs/experiments.md`, "The field
/// sensor" and "The CP filter's window").
#[test]
fn the_engine_measures_an_encoder_over_read_from_the_spears() {
    use asparagus_vision::engine::{EngineConfig, Mount};
    use asparagus_vision::sim::{Profile, Simulator, TofConfig};
    let frames = 90;
    let sim = Simulator::new(
        Profile::parse("field-nz:fps=10").unwrap(),
        TofConfig::default(),
        5,
        frames,
    )
    .unwrap();
    let p = &sim.profile;
    let over = 0.02;
    let run = |gain: f64| {
        let mut cfg = EngineConfig::default();
        cfg.engine.slip_gain = gain;
        cfg.perceive.soil.band_above = 0.01;
        cfg.perceive.soil.band_below = 0.01;
        let engine = sim_engine(&sim, frames, cfg, Mount::of(p), over);
        let x_error = engine.robot_x - sim.robot_x(frames - 1);
        (engine.slip_estimate().clone(), x_error)
    };
    let (est, _) = run(0.05);
    assert!(est.updates > 30, "{est:?}");
    assert!((est.slip - over).abs() < 0.003, "{est:?}");
    let (fixed, x_error) = run(0.0);
    assert_eq!(fixed.updates, 0);
    // Uncorrected, the odometry runs 2 % long over the 2.7 m.
    assert!(
        (x_error - over * (sim.robot_x(frames - 1) - p.start_x)).abs() < 0.002,
        "{x_error}"
    );
}
