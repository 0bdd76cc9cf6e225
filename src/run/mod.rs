//! The engine's run loop as a library function: a [`FrameSource`], an
//! [`Odometry`] (the wheel encoder), a [`BoxFeed`] (the detector) and a
//! [`MotionController`] in, a [`RunReport`] out. [`run`] builds them from
//! the configuration and a [`RunOptions`] the way `asparagus-vision run`
//! does; [`drive`] is the loop itself, for programs that bring their own.

mod build;
mod odometry;
mod record;
mod timing;

use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use glam::{Vec2, Vec4};
use serde::Serialize;

pub use build::{open_source, run, Opened};
pub use odometry::{Odometry, SerialQsb, SimulatedQsb};
pub use record::{RecordReport, Recorder};
pub use timing::{Histogram, LoopTimes, Quantiles, TimeReport};

use crate::backend::BackendChoice;
use crate::detect::mask_boxes;
use crate::detect::worker::{DetectorJob, DetectorWorker};
use crate::detect::BoxSource;
use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::io::mcap_source::Topics;
use crate::io::source::{DataFrame, FrameSource};
use crate::mask::BoxMask;
use crate::track::motion::{safe_stop, MotionController, StopReport};

/// What `asparagus-vision run` is asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct RunOptions {
    /// `sim:PROFILE[:overrides]`, `dir:PATH` or `mcap:FILE`.
    pub source: String,
    /// Frames to process.
    pub frames: usize,
    /// `sim` (the Galil simulator on loopback, real time), `model` (the
    /// rails' kinematic model on the frames' clock) or the HOST:PORT of a Galil DMC.
    pub galil: String,
    /// `thesis`, `thesis-independent` or `perfect` (the simulated detector), `truth` (the
    /// simulator's labels, no detector), `recorded` (a recording's boxes),
    /// `onnx:MODEL.onnx`, `none` (no mask: every cluster a candidate), or
    /// `auto`: recorded boxes when the source has them, else the simulated
    /// detector when the source is simulated, else `none` for a source with
    /// no RGB camera.
    pub detector: String,
    /// `sim` (the QSB-D simulator fed the source's counts) or a serial port.
    pub encoder: String,
    /// Record the run as ROS 2 MCAP here.
    pub record: Option<std::path::PathBuf>,
    /// An MCAP source's topics.
    pub topics: Topics,
    pub seed: u64,
    pub backend: BackendChoice,
    /// Replay the source's first N frames without end, its time and encoder
    /// counts running on ([`Cycle`]): a long run fed for free (a soak test).
    pub cycle: Option<usize>,
    /// End the run after this many seconds (wall clock), if `frames` has not ended it.
    pub seconds: Option<f64>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            source: "sim:field-nz".into(),
            frames: 300,
            galil: "sim".into(),
            detector: "auto".into(),
            encoder: "sim".into(),
            record: None,
            topics: Topics::default(),
            seed: 1,
            backend: BackendChoice::Auto,
            cycle: None,
            seconds: None,
        }
    }
}

/// The boxes that mask each frame.
pub enum BoxFeed {
    /// No mask: every residual cluster is a candidate (a depth camera alone).
    None,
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
    /// The boxes a recording carries with each frame.
    Recorded { rgb_of: Vec<Vec2> },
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
    /// The ground speed the engine advises, m/s, under `[ground_speed]
    /// control = "adaptive"` (a driver or a vehicle controller follows it).
    pub speed_advice: Option<f64>,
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
    /// Frames the source could not read (a corrupt file or message):
    /// dropped and counted, the run went on.
    pub unreadable: u64,
    /// Errors of the source's device (a camera lost, a reopening that
    /// failed): reported, the source kept trying; the last one's words.
    pub source_errors: u64,
    pub source_error: Option<String>,
    /// The source's own counters (a camera's stream statistics, lost
    /// frames, reconnections), when it keeps them.
    pub camera: Option<serde_json::Value>,
    /// What the recording holds, when the run was recorded.
    pub recorded: Option<RecordReport>,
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

/// The loop: up to `frames` frames of `source` (for at most `seconds`, when
/// given) through `engine`, each with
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
    seconds: Option<f64>,
    set_clock: &mut dyn FnMut(&mut M, f64),
    halt: &AtomicBool,
    progress: &mut dyn FnMut(&Progress),
    recorder: Option<&mut Recorder>,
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
            seconds,
            set_clock,
            halt,
            progress,
            recorder,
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
        unreadable: counts.unreadable,
        source_errors: counts.source_errors,
        source_error: counts.source_error.take(),
        camera: source.report(),
        recorded: None,
    })
}

/// What the frame loop has counted.
#[derive(Default)]
struct Counts {
    done: usize,
    skipped: usize,
    unreadable: u64,
    source_errors: u64,
    source_error: Option<String>,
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
    seconds: Option<f64>,
    set_clock: &'a mut dyn FnMut(&mut M, f64),
    halt: &'a AtomicBool,
    progress: &'a mut dyn FnMut(&Progress),
    recorder: Option<&'a mut Recorder>,
}

fn frame_loop<M: MotionController>(l: Loop<'_, M>, counts: &mut Counts) -> Result<()> {
    let Loop {
        engine,
        source,
        odometry,
        boxes,
        clock,
        frames,
        seconds,
        set_clock,
        halt,
        progress,
        mut recorder,
    } = l;
    let fps = source.fps().unwrap_or(30.0);
    // A live camera paces itself and passes over what the engine has no time for.
    let live = source.live();
    let start = Instant::now();
    let (mut next, mut last_line) = (0usize, 0.0f64);
    let (done, skipped, times) = (&mut counts.done, &mut counts.skipped, &mut counts.times);
    let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    let (mut enc_failures, mut read_failures) = (0, 0);
    while *done < frames {
        if halt.load(Ordering::Relaxed) {
            counts.interrupted = true;
            break;
        }
        if seconds.is_some_and(|s| start.elapsed().as_secs_f64() >= s) {
            break;
        }
        let mut now = start.elapsed().as_secs_f64();
        let mut t_source = Instant::now();
        if clock == Clock::Realtime && !live {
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
        let mut frame = match source.next_frame() {
            Ok(Some(f)) => f,
            Ok(None) => break,
            Err(e) => {
                // An unreadable frame (a corrupt file or message, a camera's
                // frame of the wrong size) is dropped and counted; a device's
                // error (a camera lost) is reported while the source tries
                // again; a source that fails 100 times in a row has gone.
                if matches!(e, Error::Device { .. }) {
                    tracing::warn!("{e}");
                    counts.source_errors += 1;
                    counts.source_error = Some(e.to_string());
                } else {
                    tracing::warn!("{}: frame {next} unreadable: {e}", source.name());
                    next += 1;
                    counts.unreadable += 1;
                }
                read_failures += 1;
                if read_failures > 100 {
                    return Err(Error::device(
                        source.name(),
                        format!("100 unreadable frames in a row; last: {e}"),
                    ));
                }
                continue;
            }
        };
        read_failures = 0;
        times.source.record(ms(t_source));
        next += 1;
        // Frame time in whole nanoseconds, as a ROS stamp carries it: a
        // recording replays on exactly the clock the recorded run had.
        let t = match clock {
            Clock::Realtime => now,
            Clock::Frames => stamp_seconds(frame.depth.timestamp),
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
        if let Some(r) = recorder.as_deref_mut() {
            r.input(&frame, t, count)?;
        }
        let t_engine = Instant::now();
        let mut detector_ms = 0.0;
        let mut used = None;
        let ok = match perceive(engine, boxes, &mut frame, t, count, &mut detector_ms, &mut used) {
            Ok(()) => true,
            Err(e) => {
                tracing::warn!("frame {} dropped: {e}", frame.seq);
                false
            }
        };
        let t_arm = match clock {
            Clock::Realtime => start.elapsed().as_secs_f64(),
            Clock::Frames => t + 0.5 / fps,
        };
        engine.tick_arm(t_arm, set_clock)?;
        if let Some(r) = recorder.as_deref_mut() {
            r.output(engine, t, t_arm, &used, ok)?;
        }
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
                speed_advice: engine.ground_speed_command(t_arm),
            });
        }
    }
    Ok(())
}

/// Seconds rounded to whole nanoseconds (a ROS stamp's resolution).
pub fn stamp_seconds(t: f64) -> f64 {
    (t * 1e9).round() / 1e9
}

/// The boxes a frame was masked with and their shift (camera frame,
/// metres); `None` when no boxes masked it (the truth labels did).
pub type UsedBoxes = Option<(Vec<Vec4>, [f32; 3])>;

/// One frame through the engine under the feed's mask; an in-loop
/// detector's time is added to `detector_ms`, the boxes that masked it to `used`.
fn perceive<M: MotionController>(
    engine: &mut Engine<M>,
    boxes: &mut BoxFeed,
    frame: &mut DataFrame,
    t: f64,
    count: u32,
    detector_ms: &mut f64,
    used: &mut UsedBoxes,
) -> Result<()> {
    const MARGIN: f32 = 4.0;
    match boxes {
        BoxFeed::None => engine.frame(t, &frame.depth, count, BoxMask::None),
        BoxFeed::Truth { spears } => {
            // A simulated folder's frames name their spears (the set grows
            // as the row goes by).
            if let Some(truth) = &frame.truth {
                spears.extend(
                    truth
                        .objects
                        .iter()
                        .filter(|o| o.class == crate::sim::ObjectClass::Spear)
                        .map(|o| o.label),
                );
            }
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
            let r = engine.frame(t, &frame.depth, count, mask);
            *used = Some((b, [0.0; 3]));
            r
        }
        BoxFeed::Recorded { rgb_of } => {
            let b = frame
                .boxes
                .take()
                .ok_or_else(|| Error::Frame(format!("frame {}: the recording has no boxes for it", frame.seq)))?;
            let shift = frame.box_shift;
            let mask = BoxMask::Boxes {
                boxes: &b,
                rgb_of,
                margin: MARGIN,
                shift,
            };
            let r = engine.frame(t, &frame.depth, count, mask);
            *used = Some((b, shift));
            r
        }
        BoxFeed::Worker { worker, rgb_of } => {
            // The newest boxes, wherever the detector has got to; this frame
            // is offered to it afterwards (taken only when it is idle).
            let latest = worker.latest();
            let r = engine.frame_with_boxes(t, &frame.depth, count, frame.seq, latest.as_ref(), rgb_of, MARGIN);
            *used = Some(match &latest {
                Some(l) => (l.boxes.clone(), engine.shift_since(l.robot_x, engine.robot_x)),
                None => (Vec::new(), [0.0; 3]),
            });
            if let Some(rgb) = frame.rgb.take() {
                worker.offer(DetectorJob {
                    frame: frame.seq,
                    robot_x: engine.robot_x,
                    rgb,
                    truth: frame.truth_boxes.take().map(Box::new),
                });
            }
            r
        }
    }
}
