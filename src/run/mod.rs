//! The engine's run loop as a library function: a [`FrameSource`], an
//! [`Odometry`] (the wheel encoder), a [`BoxFeed`] (the detector) and a
//! [`MotionController`] in, a [`RunReport`] out. [`run`] builds them from
//! the configuration and a [`RunOptions`] the way `asparagus-vision run`
//! does; [`drive`] is the loop itself, for programs that bring their own.

mod odometry;
mod timing;

use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use glam::{Vec2, Vec4};
use serde::Serialize;

pub use odometry::{Odometry, SimulatedQsb};
pub use timing::{Histogram, LoopTimes, Quantiles, TimeReport};

use crate::backend::{Backend, BackendChoice};
use crate::config::Config;
use crate::detect::mask_boxes;
use crate::detect::sim::SimDetector;
use crate::detect::worker::{DetectorJob, DetectorWorker};
use crate::detect::BoxSource;
use crate::engine::{Engine, Mount};
use crate::error::{Error, Result};
use crate::io::galil::{GalilClient, GalilSim};
use crate::io::source::{Cycle, DataFrame, FrameSource, SimFeed, SimSource};
use crate::mask::BoxMask;
use crate::sim::{Profile, Simulator, TofConfig};
use crate::track::arm::SimRails;
use crate::track::motion::{safe_stop, MotionController, StopReport};

/// What `asparagus-vision run` is asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct RunOptions {
    /// `sim:PROFILE[:overrides]`.
    pub source: String,
    /// Frames to process.
    pub frames: usize,
    /// `sim` (the Galil simulator on loopback, real time), `model` (the
    /// rails' kinematic model on the frames' clock) or the HOST:PORT of a Galil DMC.
    pub galil: String,
    /// `thesis` or `perfect` (the simulated detector), or `truth` (the
    /// simulator's labels, no detector).
    pub detector: String,
    pub seed: u64,
    pub backend: BackendChoice,
    /// Replay the source's first N frames without end, its time and encoder
    /// counts running on ([`Cycle`]): a long run fed for free (a soak test).
    pub cycle: Option<usize>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            source: "sim:field-nz".into(),
            frames: 300,
            galil: "sim".into(),
            detector: "thesis".into(),
            seed: 1,
            backend: BackendChoice::Auto,
            cycle: None,
        }
    }
}

/// The boxes that mask each frame.
pub enum BoxFeed {
    /// The simulator's truth labels of these spears.
    Truth { spears: HashSet<u16> },
    /// A detector in the frame loop (deterministic): boxes above `confidence`.
    InLoop {
        detector: Box<dyn BoxSource>,
        confidence: f32,
        rgb_of: Vec<Vec2>,
    },
    /// A detector on its own thread: each frame takes its newest boxes.
    Worker { worker: DetectorWorker, rgb_of: Vec<Vec2> },
}

/// Whose clock the loop runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    /// The frames' timestamps; the arm ticks to half a frame after each.
    Frames,
    /// The wall clock: the frame the camera delivers now, the ones missed skipped.
    Realtime,
}

/// Once a second, what the loop has done so far.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Progress {
    pub seconds: f64,
    pub frames: usize,
    pub dropped: u64,
    pub skipped: usize,
    pub confirmed: usize,
    pub targets: u64,
    pub harvested: usize,
    /// The process' resident memory, MB (Linux; None elsewhere).
    pub rss_mb: Option<f64>,
    /// The engine's own time per frame so far (perception, register, arm).
    pub engine_ms: Quantiles,
}

/// The detector's boxes over the run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct BoxReport {
    /// Frames masked with the detector thread's boxes.
    pub frames: u64,
    pub age_mean_frames: f64,
    pub age_max_frames: u64,
    /// Frames before the detector's first boxes.
    pub before_first: u64,
    /// Frames the detector's thread finished, and its failures.
    pub detected: Option<u64>,
    pub detector_errors: Option<u64>,
}

/// What a run did: the report `asparagus-vision run` prints.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RunReport {
    pub frames: usize,
    /// Frames that failed in the engine (counted, the run went on).
    pub dropped: u64,
    /// Frames passed over to keep up with the camera (real time).
    pub skipped: usize,
    pub seconds: f64,
    pub fps: f64,
    pub detections: u64,
    pub confirmed: usize,
    pub targets: u64,
    pub harvested: usize,
    pub aborted: u64,
    pub robot_x: f64,
    /// `cpu`, or `gpu (ADAPTER)`.
    pub backend: String,
    /// How a frame was perceived.
    pub perceiver: String,
    pub source: String,
    /// The encoder's counted troubles.
    pub encoder: serde_json::Value,
    pub boxes: BoxReport,
    /// The run ended early because a stop was asked for (SIGINT, SIGTERM).
    pub interrupted: bool,
    /// The safe stop every run ends with: axes stopped, outputs cleared.
    pub stop: StopReport,
    /// Where the time went, per frame: the source, the encoder, the detector
    /// (in the loop) and the engine itself (perception, register, arm).
    pub time_ms: TimeReport,
    /// The GPU fault that moved the run to the CPU backend, if one did (that
    /// frame dropped; `backend` then names both).
    pub gpu_fault: Option<String>,
    /// The process' resident memory at the end and at its peak, MB (Linux).
    pub rss_mb: Option<f64>,
    pub peak_rss_mb: Option<f64>,
}

/// The process' resident memory now and at its peak (VmRSS, VmHWM), MB.
pub fn resident_mb() -> Option<(f64, f64)> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb = |key: &str| -> Option<f64> {
        let line = s.lines().find(|l| l.starts_with(key))?;
        line[key.len()..]
            .trim()
            .trim_end_matches("kB")
            .trim()
            .parse::<f64>()
            .ok()
    };
    Some((kb("VmRSS:")? / 1024.0, kb("VmHWM:")? / 1024.0))
}

/// The engine on `opts.source` as `asparagus-vision run` runs it: the
/// configuration's sections, the simulated wheel encoder read through the
/// QSB-D client, the detector (on its own thread in real time), and the
/// controller `opts.galil` names. `progress` hears once a second; setting
/// `halt` ends the run after the frame in hand (then the safe stop).
pub fn run(
    cfg: &Config,
    opts: &RunOptions,
    halt: &AtomicBool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<RunReport> {
    let profile = opts.source.strip_prefix("sim:").ok_or_else(|| {
        Error::Config(format!(
            "source {:?}: only sim:PROFILE sources exist so far",
            opts.source
        ))
    })?;
    if opts.frames == 0 {
        return Err(Error::Config("--frames must be at least 1".into()));
    }
    let realtime = opts.galil != "model";
    let backend = Backend::select(opts.backend, &cfg.gpu)?;
    // Four times the frames' row, so a real-time run that skips stays on it
    // (a cycled run needs only the frames it replays).
    let scene_frames = match opts.cycle {
        Some(n) => n,
        None => opts.frames.saturating_mul(4).saturating_add(1),
    };
    let sim = Simulator::new(Profile::parse(profile)?, TofConfig::default(), opts.seed, scene_frames)?;
    let p = sim.profile.clone();
    let mount = Mount::of(&p);
    let calib = crate::sim::kinect_v2();
    let rgb_of = crate::cpu::mask_warp::rgb_table(&sim.homography, calib.width, calib.height)?;
    let (feed, mut boxes) = match opts.detector.as_str() {
        "truth" => (
            SimFeed::Labels,
            BoxFeed::Truth {
                spears: sim.spear_labels(),
            },
        ),
        name => {
            let detector = SimDetector::new(name)?;
            let boxes = if realtime {
                BoxFeed::Worker {
                    worker: DetectorWorker::spawn(Box::new(detector), 0.94)?,
                    rgb_of,
                }
            } else {
                BoxFeed::InLoop {
                    detector: Box::new(detector),
                    confidence: 0.94,
                    rgb_of,
                }
            };
            (SimFeed::Full, boxes)
        }
    };
    let mut source: Box<dyn FrameSource> = match opts.cycle {
        Some(n) => Box::new(Cycle::new(
            Box::new(SimSource::from_simulator(sim, n, feed, opts.seed)),
            n,
        )?),
        None => Box::new(SimSource::from_simulator(sim, usize::MAX, feed, opts.seed)),
    };
    let mut odometry = SimulatedQsb::start()?;
    let ecfg = cfg.engine();
    let (lambda, modulus) = (1.0 / p.counts_per_metre, 1u32 << 24);
    let backend_name = match &backend {
        Backend::Cpu => "cpu".to_string(),
        Backend::Gpu(ctx) => format!("gpu ({})", ctx.adapter_name()),
    };
    let mut report = match opts.galil.as_str() {
        "model" => {
            let rails = SimRails::new(ecfg.arm.rails.clone());
            let mut engine = Engine::new(ecfg, backend, calib, mount, lambda, modulus, rails)?;
            let set_clock = &mut |r: &mut SimRails, t| r.now = t;
            drive(
                &mut engine,
                source.as_mut(),
                &mut odometry,
                &mut boxes,
                Clock::Frames,
                opts.frames,
                set_clock,
                halt,
                progress,
            )?
        }
        other => {
            let (_sim, addr) = if other == "sim" {
                let g = GalilSim::start(0)?;
                let a = g.addr;
                (Some(g), a)
            } else {
                let a = galil_address(other)?;
                (None, a)
            };
            let client = GalilClient::connect(addr, ecfg.arm.rails.clone())?;
            let mut engine = Engine::new(ecfg, backend, calib, mount, lambda, modulus, client)?;
            let set_clock = &mut |_: &mut GalilClient<std::net::TcpStream>, _| {};
            drive(
                &mut engine,
                source.as_mut(),
                &mut odometry,
                &mut boxes,
                Clock::Realtime,
                opts.frames,
                set_clock,
                halt,
                progress,
            )?
        }
    };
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

/// The loop: up to `frames` frames of `source` through `engine`, each with
/// the encoder count `odometry` reads and the mask `boxes` gives, the arm
/// ticked after each, until `halt` is set. A frame the engine cannot process
/// is dropped and counted; an encoder that fails 100 times in a row or a
/// controller error ends the run. However it ends, the rails are brought to
/// a safe stop (every axis stopped, the gripper's output cleared) and the
/// report says what the stop did; an error names it too.
#[allow(clippy::too_many_arguments)]
pub fn drive<M: MotionController>(
    engine: &mut Engine<M>,
    source: &mut dyn FrameSource,
    odometry: &mut dyn Odometry,
    boxes: &mut BoxFeed,
    clock: Clock,
    frames: usize,
    set_clock: &mut dyn FnMut(&mut M, f64),
    halt: &AtomicBool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<RunReport> {
    let start = Instant::now();
    let mut counts = Counts::default();
    let result = frame_loop(
        Loop {
            engine,
            source,
            odometry,
            boxes,
            clock,
            frames,
            set_clock,
            halt,
            progress,
        },
        &mut counts,
    );
    let stop = safe_stop(&mut engine.rails, &[engine.cfg.arm.grip_bit]);
    if let Err(e) = result {
        return Err(Error::device(
            "run",
            format!(
                "{e}; then the safe stop: stopped {}, outputs cleared {:?}, {:?}",
                stop.stopped, stop.outputs_cleared, stop.errors
            ),
        ));
    }
    let el = start.elapsed().as_secs_f64();
    let memory = resident_mb();
    let s = &engine.stats;
    let (detected, detector_errors) = match boxes {
        BoxFeed::Worker { worker, .. } => (Some(worker.counts().0), Some(worker.counts().1)),
        _ => (None, None),
    };
    Ok(RunReport {
        frames: counts.done,
        dropped: s.dropped,
        skipped: counts.skipped,
        seconds: el,
        fps: counts.done as f64 / el,
        detections: s.detections,
        confirmed: engine.confirmed(),
        targets: engine.arm.targets,
        harvested: engine.harvested(),
        aborted: engine.arm.aborted,
        robot_x: engine.robot_x,
        backend: String::new(),
        perceiver: engine.perceiver().to_string(),
        source: source.name(),
        encoder: odometry.report(),
        boxes: BoxReport {
            frames: s.box_frames,
            age_mean_frames: s.box_age_mean(),
            age_max_frames: s.box_age_max,
            before_first: s.no_boxes,
            detected,
            detector_errors,
        },
        interrupted: counts.interrupted,
        stop,
        gpu_fault: s.gpu_fault.as_ref().map(|(k, e)| format!("frame {k}: {e}")),
        time_ms: counts.times.report(),
        rss_mb: memory.map(|m| m.0),
        peak_rss_mb: memory.map(|m| m.1),
    })
}

/// What the frame loop has counted.
#[derive(Default)]
struct Counts {
    done: usize,
    skipped: usize,
    interrupted: bool,
    times: LoopTimes,
}

/// What the frame loop works on: [`drive`]'s arguments, borrowed.
struct Loop<'a, M: MotionController> {
    engine: &'a mut Engine<M>,
    source: &'a mut dyn FrameSource,
    odometry: &'a mut dyn Odometry,
    boxes: &'a mut BoxFeed,
    clock: Clock,
    frames: usize,
    set_clock: &'a mut dyn FnMut(&mut M, f64),
    halt: &'a AtomicBool,
    progress: &'a mut dyn FnMut(&Progress),
}

fn frame_loop<M: MotionController>(l: Loop<'_, M>, counts: &mut Counts) -> Result<()> {
    let Loop {
        engine,
        source,
        odometry,
        boxes,
        clock,
        frames,
        set_clock,
        halt,
        progress,
    } = l;
    let fps = source.fps().unwrap_or(30.0);
    let start = Instant::now();
    let (mut next, mut last_line) = (0usize, 0.0f64);
    let (done, skipped, times) = (&mut counts.done, &mut counts.skipped, &mut counts.times);
    let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    let mut enc_failures = 0;
    while *done < frames {
        if halt.load(Ordering::Relaxed) {
            counts.interrupted = true;
            break;
        }
        let mut now = start.elapsed().as_secs_f64();
        let mut t_source = Instant::now();
        if clock == Clock::Realtime {
            // A camera delivers its next frame when it is due: a source that
            // could give it sooner (a cycled or prerendered one) waits.
            let due = next as f64 / fps;
            if due > now {
                std::thread::sleep(std::time::Duration::from_secs_f64(due - now));
                now = start.elapsed().as_secs_f64();
                t_source = Instant::now();
            }
            // The frame the camera would deliver now; the ones missed are skipped.
            let want = (now * fps) as usize;
            if want > next {
                source.skip(want - next)?;
                *skipped += want - next;
                next = want;
            }
        }
        let Some(mut frame) = source.next_frame()? else {
            break;
        };
        times.source.record(ms(t_source));
        next += 1;
        let t = match clock {
            Clock::Realtime => now,
            Clock::Frames => frame.depth.timestamp,
        };
        let t_encoder = Instant::now();
        let read = odometry.count(&frame);
        times.encoder.record(ms(t_encoder));
        let count = match read {
            Ok(c) => c,
            Err(e) => {
                // The frame is dropped: no odometry for it.
                tracing::warn!("frame {}: encoder: {e}", frame.seq);
                enc_failures += 1;
                if enc_failures > 100 {
                    return Err(Error::device(
                        "encoder",
                        format!("failed 100 times in a row; last: {e}"),
                    ));
                }
                continue;
            }
        };
        enc_failures = 0;
        let t_engine = Instant::now();
        let mut detector_ms = 0.0;
        if let Err(e) = perceive(engine, boxes, &mut frame, t, count, &mut detector_ms) {
            tracing::warn!("frame {} dropped: {e}", frame.seq);
        }
        let t_arm = match clock {
            Clock::Realtime => start.elapsed().as_secs_f64(),
            Clock::Frames => t + 0.5 / fps,
        };
        engine.tick_arm(t_arm, set_clock)?;
        times.engine.record(ms(t_engine) - detector_ms);
        if matches!(boxes, BoxFeed::InLoop { .. }) {
            times.detector.record(detector_ms);
        }
        *done += 1;
        let el = start.elapsed().as_secs_f64();
        if el - last_line >= 1.0 {
            last_line = el;
            progress(&Progress {
                seconds: el,
                frames: *done,
                dropped: engine.stats.dropped,
                skipped: *skipped,
                confirmed: engine.confirmed(),
                targets: engine.arm.targets,
                harvested: engine.harvested(),
                rss_mb: resident_mb().map(|m| m.0),
                engine_ms: times.engine.quantiles(),
            });
        }
    }
    Ok(())
}

/// One frame through the engine under the feed's mask; an in-loop
/// detector's time is added to `detector_ms`.
fn perceive<M: MotionController>(
    engine: &mut Engine<M>,
    boxes: &mut BoxFeed,
    frame: &mut DataFrame,
    t: f64,
    count: u32,
    detector_ms: &mut f64,
) -> Result<()> {
    const MARGIN: f32 = 4.0;
    match boxes {
        BoxFeed::Truth { spears } => {
            let labels = frame
                .labels
                .as_deref()
                .ok_or_else(|| Error::Frame(format!("frame {}: the truth mask needs labels", frame.seq)))?;
            engine.frame(t, &frame.depth, count, BoxMask::Labels { labels, spears })
        }
        BoxFeed::InLoop {
            detector,
            confidence,
            rgb_of,
        } => {
            let rgb = frame
                .rgb
                .as_ref()
                .ok_or_else(|| Error::Frame(format!("frame {}: the detector needs an RGB image", frame.seq)))?;
            let t_detect = Instant::now();
            let found = detector.detect(rgb, frame.truth_boxes.as_ref());
            *detector_ms += t_detect.elapsed().as_secs_f64() * 1e3;
            let b: Vec<Vec4> = mask_boxes(found?, *confidence);
            let mask = BoxMask::Boxes {
                boxes: &b,
                rgb_of,
                margin: MARGIN,
                shift: [0.0; 3],
            };
            engine.frame(t, &frame.depth, count, mask)
        }
        BoxFeed::Worker { worker, rgb_of } => {
            // The newest boxes, wherever the detector has got to; this frame
            // is offered to it afterwards (taken only when it is idle).
            let latest = worker.latest();
            let r = engine.frame_with_boxes(t, &frame.depth, count, frame.seq, latest.as_ref(), rgb_of, MARGIN);
            if let Some(rgb) = frame.rgb.take() {
                worker.offer(DetectorJob {
                    frame: frame.seq,
                    robot_x: engine.robot_x,
                    rgb,
                    truth: frame.truth_boxes.take(),
                });
            }
            r
        }
    }
}
