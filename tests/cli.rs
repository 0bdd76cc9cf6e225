//! The command line as a contract: `cloud` and `bench` with `--json`, on both
//! backends, and clear errors for bad input.

use std::process::Command;

const FRAME: &str = "data/depth_frames/pcl_openni_2012/frame_20121214T142256.332395_depth.tiff";
const MILK: &str = "data/pcl_tutorial_scans/milk_cartoon_all_small_clorox.pcd";

mod common;
use common::{json, run};

#[test]
fn cloud_on_the_openni_frame_both_backends() {
    let mut boxes = Vec::new();
    for backend in ["cpu", "gpu"] {
        let v = json(&[
            "cloud",
            "--depth",
            FRAME,
            "--calib",
            "calibration/openni_525.toml",
            "--backend",
            backend,
            "--json",
        ]);
        assert_eq!(v["valid_points"], 271_328, "{backend}: {v}");
        assert_eq!(v["backend"], backend);
        assert!(v["adapter"].as_str().is_some_and(|s| !s.is_empty()));
        let (zlo, zhi) = (v["bbox_min"][2].as_f64().unwrap(), v["bbox_max"][2].as_f64().unwrap());
        assert!(
            zlo >= 0.665 && zhi <= 1.73 && zlo < zhi,
            "{backend}: z in [{zlo}, {zhi}]"
        );
        boxes.push((v["bbox_min"].clone(), v["bbox_max"].clone()));
    }
    assert_eq!(boxes[0], boxes[1], "both backends give the same bounding box");
}

#[test]
fn cloud_writes_a_pcd_that_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cloud.pcd");
    let v = json(&[
        "cloud",
        "--depth",
        FRAME,
        "--calib",
        "calibration/openni_525.toml",
        "--backend",
        "cpu",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    let back = asparagus_vision::io::pcd::read_pcd(&out).unwrap();
    assert_eq!((back.width, back.height), (640, 480));
    assert_eq!(back.valid_count() as u64, v["valid_points"].as_u64().unwrap());
}

#[test]
fn bad_inputs_are_clear_errors() {
    let (ok, _, err) = run(&[
        "cloud",
        "--depth",
        FRAME,
        "--calib",
        "calibration/kinect_v2.toml",
        "--json",
    ]);
    assert!(
        !ok && err.contains("640x480") && err.contains("512x424") && err.contains("332395_depth.tiff"),
        "{err}"
    );
    let (ok, _, err) = run(&[
        "cloud",
        "--depth",
        "no/such/frame.png",
        "--calib",
        "calibration/openni_525.toml",
    ]);
    assert!(!ok && err.contains("no/such/frame.png"), "{err}");
    let (ok, _, err) = run(&["cloud", "--depth", FRAME, "--calib", "no/such/calib.toml"]);
    assert!(!ok && err.contains("no/such/calib.toml"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bench_prints_cpu_and_gpu_rows_with_the_adapter() {
    let v = json(&[
        "bench",
        "--stage",
        "depth_to_points",
        "--size",
        "64x48",
        "--iterations",
        "3",
        "--json",
    ]);
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{v}");
    for (row, backend) in rows.iter().zip(["cpu", "gpu"]) {
        assert_eq!(row["stage"], "depth_to_points");
        assert_eq!(row["backend"], backend);
        assert!(row["adapter"].as_str().is_some_and(|s| !s.is_empty()), "{row}");
        for k in ["ms_median", "ms_min", "ms_p10", "ms_p90", "ms_max", "fps"] {
            assert!(row[k].as_f64().is_some_and(|x| x > 0.0), "{k} in {row}");
        }
        let (lo, mid, hi) = (
            row["ms_p10"].as_f64(),
            row["ms_median"].as_f64(),
            row["ms_p90"].as_f64(),
        );
        assert!(
            row["ms_min"].as_f64() <= lo && lo <= mid && mid <= hi && hi <= row["ms_max"].as_f64(),
            "{row}"
        );
        assert_eq!(row["runs"], 3);
    }
    // The machine the rows were timed on.
    let m = &v["machine"];
    assert!(
        m["cpu"].as_str().is_some_and(|s| !s.is_empty()) && m["threads"].as_u64() > Some(0),
        "{m}"
    );
    assert_eq!(
        m["adapters"].as_array().map(Vec::len),
        Some(1),
        "the GPU row's adapter: {m}"
    );
    assert!(
        m["commit"].is_string() && m["date"].as_str().is_some_and(|d| d.ends_with('Z')),
        "{m}"
    );
}

/// `bench --stage pipeline --input FRAME --calib CALIB` times the whole frame
/// on that depth image (its size, its camera), not the simulated one.
#[test]
fn bench_times_the_whole_frame_on_a_given_depth_image() {
    let args = [
        "bench",
        "--stage",
        "pipeline",
        "--backend",
        "cpu",
        "--input",
        FRAME,
        "--calib",
        "calibration/openni_525.toml",
        "--size",
        "64x48",
        "--iterations",
        "2",
        "--json",
    ];
    let v = json(&args);
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows[0]["stage"], "pipeline", "{v}");
    for r in rows {
        assert_eq!(
            (r["width"].as_u64(), r["height"].as_u64()),
            (Some(640), Some(480)),
            "{r}"
        );
    }
    assert!(rows.iter().any(|r| r["stage"] == "pipeline/cluster"), "{v}");
    let (ok, _, err) = run(&["bench", "--stage", "pipeline", "--input", MILK, "--backend", "cpu"]);
    assert!(!ok && err.contains("a depth image with --calib"), "{err}");
}

#[test]
fn an_unmatched_adapter_name_lists_the_adapters() {
    let out = Command::new(env!("CARGO_BIN_EXE_asparagus-vision"))
        .args([
            "cloud",
            "--depth",
            FRAME,
            "--calib",
            "calibration/openni_525.toml",
            "--backend",
            "gpu",
        ])
        .env("ASPARAGUS_ADAPTER", "no-such-gpu-xyz")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("no-such-gpu-xyz") && err.contains("adapters found:"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

/// Long work draws a progress bar when stderr is a terminal (here a
/// pseudo-terminal), and nothing of it when stderr is a pipe.
#[test]
fn long_work_shows_a_progress_bar_on_a_terminal_only() {
    use serialport::SerialPort;
    use std::io::Read;
    let dir = tempfile::tempdir().unwrap();
    let args = ["sim", "--frames", "6", "--out", dir.path().to_str().unwrap()];
    let (master, slave) = serialport::TTYPort::pair().expect("a pseudo-terminal pair");
    let tty = std::fs::OpenOptions::new()
        .write(true)
        .open(slave.name().expect("the terminal's name"))
        .unwrap();
    let reader = std::thread::spawn(move || {
        let mut master = master;
        let _ = master.set_timeout(std::time::Duration::from_millis(100));
        let (mut seen, mut buf) = (Vec::new(), [0u8; 4096]);
        let until = std::time::Instant::now() + std::time::Duration::from_secs(60);
        while std::time::Instant::now() < until {
            match master.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => seen.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                    if String::from_utf8_lossy(&seen).contains("6/6") {
                        break;
                    }
                }
                Err(_) => break,
            }
        }
        String::from_utf8_lossy(&seen).into_owned()
    });
    let status = Command::new(env!("CARGO_BIN_EXE_asparagus-vision"))
        .args(args)
        .stderr(tty)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .unwrap();
    assert!(status.success());
    drop(slave);
    let shown = reader.join().unwrap();
    assert!(shown.contains("sim field-nz") && shown.contains("/6"), "{shown:?}");
    // Through a pipe: not a byte of it.
    let (ok, _, err) = run(&args);
    assert!(ok && !err.contains('\r') && !err.contains("sim field-nz"), "{err:?}");
}

/// Input that once panicked, allocated without bound or gave a silent wrong
/// answer: each is an error naming what is wrong and the limit or range.
#[test]
fn bad_input_is_an_error_naming_the_limit_not_a_crash() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let table = "data/pcl_tutorial_scans/table_scene_lms400_downsampled.pcd";
    let calib = dir.path().join("tiny_f.toml");
    let good = std::fs::read_to_string("calibration/openni_525.toml").unwrap();
    let fx = good.lines().find(|l| l.trim_start().starts_with("fx")).unwrap();
    std::fs::write(&calib, good.replace(fx, "fx = 1e-300")).unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["sim", "--profile", "field-nz:speed=inf", "--out", d],
            "speed = inf must be in [0, 10]",
        ),
        (
            vec!["sim", "--profile", "field-nz:fps=1e-300", "--out", d],
            "must be in [0.1, 1000]",
        ),
        (
            vec!["sim", "--frames", "1000000000", "--out", d],
            "the simulator's limit is 1000 m",
        ),
        (
            vec!["run", "--source", "sim:field-nz:speed=inf", "--galil", "model"],
            "speed = inf",
        ),
        (
            vec!["run", "--frames", "1000000000", "--galil", "model"],
            "the simulator's limit is 1000 m",
        ),
        (
            vec!["bench", "--size", "100000x100000", "--backend", "cpu"],
            "more than 67108864 pixels",
        ),
        (
            vec!["bench", "--size=-1x5", "--backend", "cpu"],
            "--size \"-1x5\": width",
        ),
        (
            vec!["cluster", "--input", table, "--remove-plane", "given:0,0,0,0"],
            "(a, b, c) not zero",
        ),
        (
            vec!["cluster", "--input", table, "--remove-plane", "given:nan,0,1,0"],
            "must be finite",
        ),
        (
            vec!["cluster", "--input", table, "--threshold", "nan"],
            "--threshold NaN",
        ),
        (
            vec!["cluster", "--input", table, "--tolerance=-0.02"],
            "[cluster] tolerance = -0.02",
        ),
        (
            vec!["plane", "--input", table, "--threshold=-1"],
            "[soil.ransac] threshold = -1",
        ),
        (
            vec!["plane", "--input", table, "--iterations", "4294967295"],
            "[soil.ransac] hypotheses = 4294967295",
        ),
        (
            vec!["cloud", "--depth", FRAME, "--calib", calib.to_str().unwrap()],
            "must be in [1, 1000000] pixels",
        ),
        (
            vec!["cluster", "--input", MILK, "--tolerance", "1e-30", "--backend", "cpu"],
            "the CPU grid holds 1073741824 voxels a side",
        ),
        (
            vec!["cluster", "--input", MILK, "--tolerance", "1e-30", "--backend", "gpu"],
            "the GPU grid holds 2048 x 2048 x 1024",
        ),
    ];
    for (args, want) in cases {
        let t = std::time::Instant::now();
        let out = Command::new(env!("CARGO_BIN_EXE_asparagus-vision"))
            .args(&args)
            .env("RUST_BACKTRACE", "0")
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        let secs = t.elapsed().as_secs_f64();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            matches!(out.status.code(), Some(1 | 2)),
            "{args:?}: {:?}: {err}",
            out.status
        );
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(secs < 10.0, "{args:?}: {secs:.1} s");
    }
    // The largest resident set of any child of this test binary so far.
    assert!(children_max_rss_kb() < 1 << 20, "{} kB", children_max_rss_kb());
}

/// The largest resident set (kB) of the children this process has waited for.
fn children_max_rss_kb() -> i64 {
    let mut u = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage fills the struct it is given.
    unsafe {
        assert_eq!(libc::getrusage(libc::RUSAGE_CHILDREN, u.as_mut_ptr()), 0);
        u.assume_init().ru_maxrss
    }
}

/// Clustering cannot go quadratic: one voxel of all 44,618 points (κr = 20 m)
/// and voxels a few points wide (κr = 3 mm) finish at once on both backends
/// (the all-pairs voxels took over a minute at 20 m).
#[test]
fn clustering_at_any_tolerance_finishes_at_once() {
    for backend in ["cpu", "gpu"] {
        for (tol, max) in [("20", "100000"), ("0.003", "25000")] {
            let t = std::time::Instant::now();
            let v = json(&[
                "cluster",
                "--input",
                MILK,
                "--tolerance",
                tol,
                "--max",
                max,
                "--backend",
                backend,
                "--json",
            ]);
            let secs = t.elapsed().as_secs_f64();
            let sizes = v["clusters"].as_array().unwrap();
            if tol == "20" {
                assert_eq!(sizes.len(), 1, "{backend}: one cluster of everything: {v}");
                assert_eq!(sizes[0], v["points_after_plane"], "{backend}: {v}");
            }
            // Seconds alone on 2 cores; the bound leaves room for a loaded
            // machine and still fails the quadratic minute.
            assert!(secs < 30.0, "{backend} κr {tol}: {secs:.1} s");
        }
    }
}

/// A newcomer's first command prints no error: with XDG_RUNTIME_DIR unset,
/// Mesa's probe would print one twice; the binary gives it a private dir.
#[test]
fn a_first_run_without_xdg_runtime_dir_prints_no_error() {
    for args in [
        vec!["cloud", "--depth", FRAME, "--calib", "calibration/openni_525.toml"],
        vec!["run", "--frames", "3", "--galil", "model"],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_asparagus-vision"))
            .args(&args)
            .env_remove("XDG_RUNTIME_DIR")
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{args:?}: {err}");
        assert!(!err.to_lowercase().contains("error"), "{args:?}: {err}");
    }
}
