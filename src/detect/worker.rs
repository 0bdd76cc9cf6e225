//! The detector off the critical path (issue: "run it on its own thread at
//! its own rate and use the latest boxes, shifted by the odometry since they
//! were computed"). The frame loop offers each frame's RGB image; the
//! detector's thread takes it only when idle (a rendezvous: an offer to a
//! busy detector is declined, never queued, so it never falls behind), and
//! leaves its newest boxes in a slot with the frame number and the robot's
//! odometry x at capture. The engine masks later frames with them, each
//! point looked up where it was when the boxes were made
//! (the engine's `frame_with_boxes`), and counts how old they were.
//! A detector error (or panic) is counted and logged; the previous boxes stay.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use glam::Vec4;

use crate::detect::{BoxSource, TruthBoxes};
use crate::error::{Error, Result};
use crate::frame::RgbFrame;

/// One frame for the detector.
pub struct DetectorJob {
    pub frame: u64,
    /// Odometry x of the robot when the frame was captured, metres.
    pub robot_x: f64,
    pub rgb: RgbFrame,
    /// The simulator's truth (only the simulated detector reads it).
    /// Boxed: it holds vectors, and a job is moved through a channel.
    pub truth: Option<Box<TruthBoxes>>,
}

/// The newest boxes: inclusive pixel boxes (x0, y0, x1, y1), as
/// `mask::BoxMask::Boxes` takes them, above the confidence threshold.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LatestBoxes {
    pub frame: u64,
    pub robot_x: f64,
    pub boxes: Vec<Vec4>,
}

/// The detector's thread.
pub struct DetectorWorker {
    tx: Option<SyncSender<DetectorJob>>,
    latest: Arc<Mutex<Option<LatestBoxes>>>,
    failures: Arc<AtomicU64>,
    done: Arc<AtomicU64>,
    handle: Option<JoinHandle<()>>,
}

impl DetectorWorker {
    /// Start `det` on its own thread, keeping boxes scoring above `confidence` (C_t).
    pub fn spawn(mut det: Box<dyn BoxSource + Send>, confidence: f32) -> Result<Self> {
        let (tx, rx) = sync_channel::<DetectorJob>(0);
        let latest: Arc<Mutex<Option<LatestBoxes>>> = Arc::new(Mutex::new(None));
        let failures = Arc::new(AtomicU64::new(0));
        let done = Arc::new(AtomicU64::new(0));
        let (l, f, d) = (latest.clone(), failures.clone(), done.clone());
        let name = det.name();
        let handle = std::thread::Builder::new()
            .name(format!("detector {name}"))
            .spawn(move || {
                while let Ok(job) = rx.recv() {
                    // A detector that panics is a failed frame, not a dead thread.
                    let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        det.detect(&job.rgb, job.truth.as_deref())
                    }));
                    let result = run.unwrap_or_else(|_| Err(Error::Frame("the detector panicked".into())));
                    match result {
                        Ok(b) => {
                            let boxes = crate::detect::mask_boxes(b, confidence);
                            let new = LatestBoxes {
                                frame: job.frame,
                                robot_x: job.robot_x,
                                boxes,
                            };
                            *l.lock().unwrap_or_else(|e| e.into_inner()) = Some(new);
                            d.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(e) => {
                            f.fetch_add(1, Ordering::Relaxed);
                            tracing::warn!("detector, frame {}: {e}", job.frame);
                        }
                    }
                }
            })
            .map_err(|e| Error::Config(format!("starting the detector thread: {e}")))?;
        Ok(DetectorWorker {
            tx: Some(tx),
            latest,
            failures,
            done,
            handle: Some(handle),
        })
    }

    /// Offer a frame; true when the idle detector took it, false when it is
    /// busy (the frame is not detected) or has stopped.
    pub fn offer(&self, job: DetectorJob) -> bool {
        match self.tx.as_ref().map(|tx| tx.try_send(job)) {
            Some(Ok(())) => true,
            Some(Err(TrySendError::Full(_))) | Some(Err(TrySendError::Disconnected(_))) | None => false,
        }
    }

    /// The newest boxes, if any frame has been detected yet.
    pub fn latest(&self) -> Option<LatestBoxes> {
        self.latest.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// Frames detected so far, and detector errors.
    pub fn counts(&self) -> (u64, u64) {
        (self.done.load(Ordering::Relaxed), self.failures.load(Ordering::Relaxed))
    }
}

impl Drop for DetectorWorker {
    fn drop(&mut self) {
        self.tx.take();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::DetBox;

    /// A detector that takes `ms` per frame and fails on odd frames' first pixel.
    struct Slow {
        ms: u64,
        calls: u64,
    }

    impl BoxSource for Slow {
        fn name(&self) -> String {
            "slow".into()
        }
        fn detect(&mut self, rgb: &RgbFrame, _: Option<&TruthBoxes>) -> Result<Vec<DetBox>> {
            std::thread::sleep(std::time::Duration::from_millis(self.ms));
            self.calls += 1;
            if rgb.data[0] == 1 {
                return Err(Error::Frame("garbled image".into()));
            }
            if rgb.data[0] == 2 {
                panic!("a detector bug"); // ok: the test's stand-in for a crashing detector
            }
            Ok(vec![DetBox {
                x0: 10.0,
                y0: 20.0,
                x1: 30.0 + self.calls as f32,
                y1: 40.0,
                score: 0.99,
                class: 1,
            }])
        }
    }

    fn job(frame: u64, bad: u8) -> DetectorJob {
        let mut rgb = RgbFrame {
            width: 4,
            height: 4,
            data: vec![0; 48],
            timestamp: 0.0,
        };
        rgb.data[0] = bad;
        DetectorJob {
            frame,
            robot_x: frame as f64 * 0.01,
            rgb,
            truth: None,
        }
    }

    #[test]
    fn a_busy_detector_declines_frames_and_keeps_the_newest_boxes() {
        let w = DetectorWorker::spawn(Box::new(Slow { ms: 30, calls: 0 }), 0.5).unwrap();
        assert!(w.latest().is_none());
        let (mut taken, mut declined) = (0, 0);
        let start = std::time::Instant::now();
        let mut k = 0;
        while start.elapsed().as_millis() < 400 {
            if w.offer(job(k, 0)) {
                taken += 1;
            } else {
                declined += 1;
            }
            k += 1;
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        // About one frame in fifteen is taken; the frame loop never waited.
        assert!(taken >= 3 && declined > 5 * taken, "{taken} taken, {declined} declined");
        std::thread::sleep(std::time::Duration::from_millis(80));
        let l = w.latest().unwrap();
        assert!(
            l.frame > 0 && (l.robot_x - l.frame as f64 * 0.01).abs() < 1e-12,
            "{l:?}"
        );
        assert_eq!(l.boxes.len(), 1);
        assert_eq!(l.boxes[0], Vec4::new(10.0, 20.0, 29.0 + w.counts().0 as f32, 39.0));
    }

    #[test]
    fn detector_errors_and_panics_are_counted_and_the_old_boxes_stay() {
        let w = DetectorWorker::spawn(Box::new(Slow { ms: 1, calls: 0 }), 0.5).unwrap();
        let offer = |frame: u64, bad: u8| {
            for _ in 0..1000 {
                if w.offer(job(frame, bad)) {
                    return;
                }
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            panic!("the detector never took a frame");
        };
        offer(5, 0);
        while w.counts().0 < 1 {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        offer(6, 1);
        while w.counts().1 < 1 {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        assert_eq!(w.counts(), (1, 1));
        assert_eq!(w.latest().unwrap().frame, 5, "the garbled frame left the old boxes");
        // A panicking detector: counted, and the thread lives on.
        offer(7, 2);
        while w.counts().1 < 2 {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        offer(8, 0);
        while w.counts().0 < 2 {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        assert_eq!(w.latest().unwrap().frame, 8);
    }
}
