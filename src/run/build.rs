//! [`run`]: the run loop's parts built from the configuration and a
//! [`RunOptions`] the way `asparagus-vision run` builds them — the source its
//! URI names, the rig (configuration first, then the source), the detector,
//! the encoder, the controller and the recorder.

use std::collections::HashSet;
use std::sync::atomic::AtomicBool;

use super::odometry::{Odometry, SerialQsb, SimulatedQsb};
use super::record::Recorder;
use super::{drive, BoxFeed, Clock, Progress, RunOptions, RunReport};
use crate::backend::Backend;
use crate::config::Config;
use crate::detect::onnx::{OnnxConfig, OnnxDetector};
use crate::detect::sim::SimDetector;
use crate::detect::worker::DetectorWorker;
use crate::detect::BoxSource;
use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::io::galil::{GalilClient, GalilSim};
use crate::io::mcap_source::{McapSource, Topics};
use crate::io::source::{Cycle, FrameSource, SimFeed, SimSource};
use crate::rig::Rig;
use crate::sim::{Profile, Simulator};
use crate::track::arm::SimRails;
use crate::track::logged::Logged;

/// A source named by its URI, and the simulated row's spear labels when it is one.
pub struct Opened {
    pub source: Box<dyn FrameSource>,
    pub spears: Option<HashSet<u16>>,
    /// The source carries the boxes its recorded run masked with.
    pub recorded_boxes: bool,
}

/// Open `sim:PROFILE[:overrides]`, `dir:PATH`, `mcap:FILE`, `genicam:[ID]`
/// or `kinect2:[SERIAL]` (the cameras with their cargo features). A simulated
/// row is built for `scene_frames` frames with `seed`, rendering what `feed` asks.
pub fn open_source(
    uri: &str,
    cfg: &Config,
    seed: u64,
    scene_frames: usize,
    feed: SimFeed,
    topics: &Topics,
) -> Result<Opened> {
    let camera = cfg.camera.as_ref().map(|c| c.load()).transpose()?;
    if let Some(profile) = uri.strip_prefix("sim:") {
        let profile = Profile::parse(profile)?;
        let sim = Simulator::new(profile.clone(), profile.tof(), seed, scene_frames)?;
        let spears = sim.spear_labels();
        return Ok(Opened {
            source: Box::new(SimSource::from_simulator(sim, usize::MAX, feed, seed)),
            spears: Some(spears),
            recorded_boxes: false,
        });
    }
    if let Some(dir) = uri.strip_prefix("dir:") {
        let d = crate::io::dir_source::DirSource::open(std::path::Path::new(dir), camera)?;
        return Ok(Opened {
            source: Box::new(d),
            spears: None,
            recorded_boxes: false,
        });
    }
    if let Some(file) = uri.strip_prefix("mcap:") {
        let m = McapSource::open(std::path::Path::new(file), topics, camera)?;
        let recorded_boxes = m.has_boxes();
        return Ok(Opened {
            source: Box::new(m),
            spears: None,
            recorded_boxes,
        });
    }
    if let Some(id) = uri.strip_prefix("genicam:") {
        #[cfg(feature = "genicam")]
        return Ok(Opened {
            source: Box::new(crate::io::genicam::GenicamSource::open(id, &cfg.genicam, camera)?),
            spears: None,
            recorded_boxes: false,
        });
        #[cfg(not(feature = "genicam"))]
        return Err(Error::Config(format!(
            "source {uri:?}: this build has no GenICam support (device {id:?}): build with --features genicam \
             (needs Debian's libaravis-dev)"
        )));
    }
    if let Some(serial) = uri.strip_prefix("kinect2:") {
        #[cfg(feature = "kinect2")]
        match crate::io::kinect2::open(serial)? {};
        #[cfg(not(feature = "kinect2"))]
        return Err(Error::Config(format!(
            "source {uri:?}: this build has no Kinect v2 support (serial {serial:?}): build with --features kinect2 \
             after scripts/install-libfreenect2"
        )));
    }
    Err(Error::Config(format!(
        "source {uri:?}: expected sim:PROFILE, dir:PATH, mcap:FILE, genicam:[DEVICE_ID] or kinect2:[SERIAL]"
    )))
}

/// The engine on `opts.source` as `asparagus-vision run` runs it: the
/// configuration's sections, the rig (the configuration's `[camera]`,
/// `[mount]`, `[homography]` and `[encoder]`, else the source's), the
/// detector, the wheel encoder (`sim`: the QSB-D simulator fed the source's
/// counts, read through the real client; or a serial port), and the
/// controller `opts.galil` names. `progress` hears once a second; setting
/// `halt` ends the run after the frame in hand (then the safe stop).
pub fn run(
    cfg: &Config,
    opts: &RunOptions,
    halt: &AtomicBool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<RunReport> {
    if opts.frames == 0 {
        return Err(Error::Config("--frames must be at least 1".into()));
    }
    let galil = opts.galil.as_str();
    let real_controller = !matches!(galil, "sim" | "model");
    let addr = if real_controller {
        let a = galil_address(galil)?;
        if cfg.workspace.is_none() {
            return Err(Error::Config(format!(
                "--galil {galil}: a real controller needs the rails' workspace: set [workspace] min and max \
                 (metres) in the configuration; the built-in box is the simulator's, not your machine's"
            )));
        }
        Some(a)
    } else {
        None
    };
    let realtime = galil != "model";
    let backend = Backend::select(opts.backend, &cfg.gpu)?;
    // On the frames' clock no frame is skipped: the row is as long as the
    // run (as `sim --frames N` renders it). In real time, four times that,
    // so a run that skips stays on the row; a cycled run needs only its frames.
    let scene_frames = match (opts.cycle, realtime) {
        (Some(n), _) => n,
        (None, false) => opts.frames,
        (None, true) => opts.frames.saturating_mul(4).saturating_add(1),
    };
    let feed = if opts.detector == "truth" {
        SimFeed::Labels
    } else {
        SimFeed::Full
    };
    let opened = open_source(&opts.source, cfg, opts.seed, scene_frames, feed, &opts.topics)?;
    let mut source = opened.source;
    let hints = source.rig();
    let rig = Rig::resolve(cfg.rig_sections(), &hints, &source.name())?;
    let rgb_of = || -> Result<Vec<glam::Vec2>> {
        let h = rig.homography.ok_or_else(|| {
            Error::Config(format!(
                "{}: the detector's boxes need the RGB → depth homography: set [homography] file \
                 (`calibrate homography --out` writes it)",
                source.name()
            ))
        })?;
        crate::cpu::mask_warp::rgb_table(&h, rig.camera.width, rig.camera.height)
    };
    let detector = match opts.detector.as_str() {
        "auto" if opened.recorded_boxes => "recorded",
        "auto" if hints.seed.is_some() => "thesis",
        // A depth camera alone: no boxes, every cluster a candidate.
        "auto" if !source.has_rgb() => "none",
        "auto" => {
            return Err(Error::Config(format!(
                "{}: no detector: the source has neither the simulator's truth nor recorded boxes; \
                 name --detector onnx:MODEL.onnx (or truth, recorded)",
                source.name()
            )))
        }
        d => d,
    };
    let mut boxes = match detector {
        "none" => BoxFeed::None,
        "truth" => BoxFeed::Truth {
            spears: opened.spears.unwrap_or_default(),
        },
        "recorded" => {
            if !opened.recorded_boxes {
                return Err(Error::Config(format!(
                    "--detector recorded: {} has no recorded boxes",
                    source.name()
                )));
            }
            BoxFeed::Recorded { rgb_of: rgb_of()? }
        }
        name => {
            let det: Box<dyn BoxSource + Send> = match name.strip_prefix("onnx:") {
                Some(model) => Box::new(OnnxDetector::new(OnnxConfig {
                    model: model.into(),
                    ..Default::default()
                })?),
                None => Box::new(SimDetector::new(name)?),
            };
            if realtime {
                BoxFeed::Worker {
                    worker: DetectorWorker::spawn(det, 0.94)?,
                    rgb_of: rgb_of()?,
                }
            } else {
                BoxFeed::InLoop {
                    detector: det,
                    confidence: 0.94,
                    rgb_of: rgb_of()?,
                }
            }
        }
    };
    if let Some(n) = opts.cycle {
        source = Box::new(Cycle::new(source, n)?);
    }
    let mut odometry: Box<dyn Odometry> = match opts.encoder.as_str() {
        "sim" => Box::new(SimulatedQsb::start(rig.modulus)?),
        port => Box::new(SerialQsb::open(port, cfg.encoder.baud, rig.modulus)?),
    };
    let mut recorder = match &opts.record {
        Some(path) => Some(Recorder::create(path, &rig, hints.seed)?),
        None => None,
    };
    let recording = recorder.is_some();
    let ecfg = cfg.engine();
    let backend_name = match &backend {
        Backend::Cpu => "cpu".to_string(),
        Backend::Gpu(ctx) => format!("gpu ({})", ctx.adapter_name()),
    };
    let (calib, mount) = (rig.camera.clone(), rig.mount.clone());
    let (lambda, modulus) = (rig.metres_per_count, rig.modulus);
    let mut report = match addr {
        None if galil == "model" => {
            let rails = Logged::new(SimRails::new(ecfg.arm.rails.clone()), recording);
            let mut engine = Engine::new(ecfg, backend, calib, mount, lambda, modulus, rails)?;
            let set_clock = &mut |r: &mut Logged<SimRails>, t| r.inner.now = t;
            drive(
                &mut engine,
                source.as_mut(),
                odometry.as_mut(),
                &mut boxes,
                Clock::Frames,
                opts.frames,
                opts.seconds,
                set_clock,
                halt,
                progress,
                recorder.as_mut(),
            )?
        }
        _ => {
            let (_sim, addr) = match addr {
                Some(a) => (None, a),
                None => {
                    let g = GalilSim::start(0)?;
                    let a = g.addr;
                    (Some(g), a)
                }
            };
            let client = Logged::new(GalilClient::connect(addr, ecfg.arm.rails.clone())?, recording);
            let mut engine = Engine::new(ecfg, backend, calib, mount, lambda, modulus, client)?;
            let set_clock = &mut |_: &mut Logged<GalilClient<std::net::TcpStream>>, _| {};
            drive(
                &mut engine,
                source.as_mut(),
                odometry.as_mut(),
                &mut boxes,
                Clock::Realtime,
                opts.frames,
                opts.seconds,
                set_clock,
                halt,
                progress,
                recorder.as_mut(),
            )?
        }
    };
    if let Some(r) = recorder {
        report.recorded = Some(r.finish()?);
    }
    report.backend = match &report.gpu_fault {
        Some(_) => format!("{backend_name}, then cpu after a GPU fault"),
        None => backend_name,
    };
    Ok(report)
}

/// The controller's address from `HOST:PORT` (a name such as `localhost`
/// or `dmc.local`, or an IP address; the first address it resolves to).
fn galil_address(spec: &str) -> Result<std::net::SocketAddr> {
    use std::net::ToSocketAddrs;
    let bad = |why: String| Error::Config(format!("--galil {spec:?}: {why}; expected sim, model or HOST:PORT"));
    if !spec
        .rsplit_once(':')
        .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok())
    {
        return Err(bad("not HOST:PORT".into()));
    }
    spec.to_socket_addrs()
        .map_err(|e| bad(format!("does not resolve ({e})")))?
        .next()
        .ok_or_else(|| bad("resolves to no address".into()))
}
