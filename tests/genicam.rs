//! The GenICam source (feature `genicam`) against aravis' fake GigE Vision
//! camera (`arv-fake-gv-camera-0.8`, Debian's aravis-tools) on loopback:
//! listed, its depth pixel for pixel, a run of it, and a camera killed and
//! restarted mid-stream.

#![cfg(feature = "genicam")]

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use asparagus_vision::config::Config;
use asparagus_vision::io::genicam::{self, GenicamSource};
use asparagus_vision::io::source::FrameSource;

const FAKE: &str = "arv-fake-gv-camera-0.8";

/// Fake cameras share 127.0.0.1's GigE Vision control port: one test at a time.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial_lock() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

/// The fake camera with serial `serial` on 127.0.0.1, killed when dropped.
struct FakeCamera(Child);

impl FakeCamera {
    fn start(serial: &str) -> FakeCamera {
        Self::start_on("127.0.0.1", serial)
    }

    fn start_on(addr: &str, serial: &str) -> FakeCamera {
        let child = Command::new(FAKE)
            .args(["-i", addr, "-s", serial])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| {
                panic!("{FAKE}: {e}: install it with `apt-get install aravis-tools` (scripts/test does)")
            });
        // It answers discovery once its socket is bound.
        let t = Instant::now();
        let id = format!("Aravis-Fake-{serial}");
        while !genicam::discover().contains(&id) {
            assert!(
                t.elapsed() < Duration::from_secs(10),
                "{FAKE} -s {serial} did not come up"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        FakeCamera(child)
    }
}

impl Drop for FakeCamera {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn rig() -> Config {
    Config::load(std::path::Path::new("tests/data/genicam/fake-camera.toml")).unwrap()
}

/// aravis' fake camera's Mono16 diagonal ramp at gain 0 and 10 ms exposure
/// (arvfakecamera.c, arv_fake_camera_diagonal_ramp).
fn ramp(x: u64, y: u64, frame_id: u64) -> u16 {
    ((256 * x + 256 * frame_id + 256 * y) % 65535) as u16
}

#[test]
fn genicam_fake_camera_is_listed_and_its_depth_is_its_pattern() {
    let _one = serial_lock();
    let _cam = FakeCamera::start("AVT1");
    let found = genicam::list();
    let d = found.iter().find(|d| d.id == "Aravis-Fake-AVT1").expect("listed");
    assert_eq!((d.model.as_str(), d.serial.as_str()), ("Fake", "AVT1"));
    assert!(d.pixel_formats.iter().any(|f| f == "Mono16"), "{:?}", d.pixel_formats);
    // `cameras --json` lists it too.
    let out = Command::new(env!("CARGO_BIN_EXE_asparagus-vision"))
        .args(["cameras", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let listed = v["genicam"].as_array().unwrap();
    let cam = listed
        .iter()
        .find(|c| c["id"] == "Aravis-Fake-AVT1")
        .unwrap_or_else(|| panic!("{v}"));
    assert_eq!(
        (cam["serial"].as_str(), cam["model"].as_str()),
        (Some("AVT1"), Some("Fake"))
    );

    let cfg = rig();
    let camera = cfg.camera.as_ref().unwrap().load().unwrap();
    let mut src = GenicamSource::open("Aravis-Fake-AVT1", &cfg.genicam, Some(camera)).unwrap();
    let mut last = None;
    for _ in 0..10 {
        let f = src.next_frame().unwrap().unwrap();
        assert_eq!((f.depth.width, f.depth.height), (512, 424));
        // The sequence number unwraps the camera's 16-bit block id.
        let id = (f.seq - 1) % 65535 + 1;
        for y in 0..424u64 {
            for x in 0..512u64 {
                let got = f.depth.data[(y * 512 + x) as usize];
                assert_eq!(got, ramp(x, y, id), "pixel ({x}, {y}) of frame {id}");
            }
        }
        if let Some(t) = last {
            assert!(f.depth.timestamp > t, "timestamps increase");
        }
        last = Some(f.depth.timestamp);
    }
    let r = src.camera_report();
    assert_eq!(r.delivered, 10);
    assert_eq!((r.width, r.height, r.pixel_format.as_str()), (512, 424, "Mono16"));
    assert!(r.completed >= 10, "{r:?}");
}

#[test]
fn genicam_run_processes_the_fake_cameras_frames() {
    let _one = serial_lock();
    let _cam = FakeCamera::start("AVT2");
    // 100 frames/s, the ramp scaled to 6.5 mm of relief 1.3 m away (a flat
    // field: the run is paced by the camera, not by the engine).
    let mut cfg = rig();
    cfg.genicam.frame_rate = Some(100.0);
    cfg.genicam.scale_m = Some(1e-7);
    cfg.genicam.offset_m = 1.3;
    let opts = asparagus_vision::run::RunOptions {
        source: "genicam:Aravis-Fake-AVT2".into(),
        frames: 300,
        galil: "model".into(),
        backend: asparagus_vision::BackendChoice::Cpu,
        ..Default::default()
    };
    let halt = std::sync::atomic::AtomicBool::new(false);
    let r = asparagus_vision::run::run(&cfg, &opts, &halt, &mut |_| {}).unwrap();
    assert_eq!(r.frames, 300, "{r:?}");
    assert_eq!((r.dropped, r.unreadable), (0, 0));
    assert_eq!(r.source_errors, 0, "{:?}", r.source_error);
    let c = r.camera.unwrap();
    assert_eq!(c["delivered"], 300);
    let n = |k: &str| c[k].as_u64().unwrap();
    assert_eq!(n("wrong_format"), 0, "{c}");
    // Every frame the camera numbered was delivered, passed over for a newer
    // one, or lost (loopback loses few, even on a loaded machine).
    assert_eq!(n("numbered"), 300 + n("stale") + n("lost"), "{c}");
    assert!(n("lost") * 20 <= n("numbered"), "{c}");
    assert!((c["frame_rate"].as_f64().unwrap() - 100.0).abs() < 0.5, "{c}");
}

#[test]
fn genicam_camera_killed_mid_run_is_reported_reopened_and_its_frames_counted_lost() {
    let _one = serial_lock();
    let mut cfg = rig();
    cfg.genicam.lost_after_s = 0.5;
    cfg.genicam.reconnect_min_s = 0.1;
    cfg.genicam.reconnect_max_s = 0.4;
    let cam = FakeCamera::start("AVT3");
    let opts = asparagus_vision::run::RunOptions {
        source: "genicam:Aravis-Fake-AVT3".into(),
        frames: 120,
        galil: "model".into(),
        backend: asparagus_vision::BackendChoice::Cpu,
        ..Default::default()
    };
    let halt = std::sync::atomic::AtomicBool::new(false);
    let (outage_tx, outage_rx) = std::sync::mpsc::channel();
    let (streaming_tx, streaming_rx) = std::sync::mpsc::channel();
    let report = std::thread::scope(|s| {
        let run = s.spawn(move || {
            asparagus_vision::run::run(&cfg, &opts, &halt, &mut |p| {
                let _ = streaming_tx.send(p.frames);
            })
        });
        // Kill the camera once the run has streamed for a second (its first
        // progress line), bring it back 4 s later (reopening fails meanwhile).
        let frames = streaming_rx.recv_timeout(Duration::from_secs(30)).unwrap();
        assert!(frames > 0);
        drop(cam);
        let t = Instant::now();
        std::thread::sleep(Duration::from_secs(4));
        let again = FakeCamera::start("AVT3");
        let gone = t.elapsed().as_secs_f64();
        let r = run.join().unwrap();
        outage_tx.send((gone, t.elapsed().as_secs_f64())).unwrap();
        drop(again);
        r
    });
    let r = report.unwrap();
    let (gone, to_end) = outage_rx.recv().unwrap();
    assert_eq!(r.frames, 120, "the stream resumed: {r:?}");
    assert!(
        r.source_errors >= 2,
        "the loss and the failed reopenings reported: {r:?}"
    );
    let e = r.source_error.as_deref().unwrap();
    assert!(e.contains("genicam:Aravis-Fake-AVT3"), "{e}");
    let c = r.camera.unwrap();
    assert!(c["disconnects"].as_u64().unwrap() >= 1, "{c}");
    assert!(c["reconnects"].as_u64().unwrap() >= 1, "{c}");
    assert!(c["reconnect_failures"].as_u64().unwrap() >= 1, "{c}");
    // The source's outage runs from the last frame before the kill to the
    // first after reopening (which takes seconds on a loaded machine): at
    // least the time the camera was gone, at most the time to the run's end.
    let outage = c["outage_s"].as_f64().unwrap();
    assert!(
        outage > gone - 0.1 && outage < to_end,
        "outage {outage:.2} s, camera gone {gone:.2} s, run ended {to_end:.2} s after: {c}"
    );
    // At 30 frames/s the outage's frames were lost (one frame's rounding);
    // the consumer's own drops come on top.
    let (lost, in_outage) = (c["lost"].as_u64().unwrap(), c["outage_lost"].as_u64().unwrap());
    assert!(
        (in_outage as f64 - 30.0 * outage).abs() <= 2.0,
        "{in_outage} lost over {outage:.2} s: {c}"
    );
    assert!(lost >= in_outage, "{c}");
}

/// A depth camera and an RGB camera (a second fake camera, on 127.0.0.2:
/// each needs its own address for the control port; `scripts/test` adds it
/// to the loopback): every depth frame comes with the RGB image the thesis'
/// synchroniser matched to it, within t_max on the cameras' clocks.
#[test]
fn genicam_rgb_camera_is_matched_to_each_depth_frame_by_the_frame_sync() {
    let _one = serial_lock();
    let lo = String::from_utf8(
        Command::new("ip")
            .args(["-br", "addr", "show", "lo"])
            .output()
            .unwrap()
            .stdout,
    )
    .unwrap();
    assert!(
        lo.contains("127.0.0.2/"),
        "the loopback has no 127.0.0.2 for the second fake camera: `ip addr add 127.0.0.2/8 dev lo` (as root; scripts/test does): {lo}"
    );
    let _depth = FakeCamera::start_on("127.0.0.1", "AVD");
    let _rgb = FakeCamera::start_on("127.0.0.2", "AVC");
    let mut cfg = rig();
    cfg.genicam.rgb = Some("Aravis-Fake-AVC".into());
    let camera = cfg.camera.as_ref().unwrap().load().unwrap();
    let mut src = GenicamSource::open("Aravis-Fake-AVD", &cfg.genicam, Some(camera)).unwrap();
    assert!(src.has_rgb());
    for _ in 0..20 {
        let f = src.next_frame().unwrap().unwrap();
        let rgb = f.rgb.expect("matched");
        assert_eq!(rgb.data.len(), 3 * rgb.width as usize * rgb.height as usize);
        assert!(rgb.width > 0 && rgb.height > 0);
        let dt = (rgb.timestamp - f.depth.timestamp).abs();
        assert!(dt <= cfg.genicam.sync_t_max_ms * 1e-3, "{dt} s apart");
    }
    let r = src.camera_report();
    let sync = r.sync.unwrap();
    assert_eq!(sync.matched, 20, "{sync:?}");
    assert_eq!(r.delivered, 20);
}

/// `trigger = "software"`: the camera exposes when the source asks, one
/// frame each time; the source hands over each triggered frame.
#[test]
fn genicam_software_trigger_gives_a_frame_per_request() {
    let _one = serial_lock();
    let _cam = FakeCamera::start("AVS");
    let mut cfg = rig();
    cfg.genicam.trigger = "software".into();
    // Free running, the camera would send 30 frames a second.
    let camera = cfg.camera.as_ref().unwrap().load().unwrap();
    let mut src = GenicamSource::open("Aravis-Fake-AVS", &cfg.genicam, Some(camera)).unwrap();
    let mut last = None;
    for _ in 0..5 {
        let f = src.next_frame().unwrap().unwrap();
        // One frame per trigger: consecutive ids, none passed over.
        if let Some(s) = last {
            assert_eq!(f.seq, s + 1);
        }
        last = Some(f.seq);
        std::thread::sleep(Duration::from_millis(200));
    }
    let r = src.camera_report();
    assert_eq!((r.delivered, r.stale, r.lost), (5, 0, 0), "{r:?}");
    assert_eq!(r.trigger, "software");
    // Over 1 s of waiting, a free-running camera would have numbered ~30.
    assert_eq!(r.numbered, 5, "{r:?}");
}
