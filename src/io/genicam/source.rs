//! The GenICam source through aravis (cargo feature `genicam`): a GigE
//! Vision or USB3 Vision ToF camera's range component as depth frames,
//! optionally a second camera's RGB8 matched to them by the thesis' frame
//! synchronisation (section 4.3.1). Stream statistics, lost frames and
//! reconnections are counted and reach the run's report. A camera that
//! stops sending is dropped and reopened with a back-off; each failed read
//! or reopening is an error the run loop reports while the source keeps trying.

use std::time::{Duration, Instant};

use aravis::glib::translate::ToGlibPtr;
use aravis::prelude::*;
use aravis::{Buffer, BufferStatus};

use super::config::{GenicamConfig, Trigger};
use super::frame_ids::FrameIds;
use super::list::gerr;
use super::open::{connect, open_rgb, Conn, RgbConn};
use super::report::CameraReport;
use crate::calib::CameraCalibration;
use crate::error::{Error, Result};
use crate::frame::{DepthFrame, RgbFrame};
use crate::io::backoff::Backoff;
use crate::io::source::{DataFrame, FrameSource};
use crate::rig::RigHints;
use crate::track::sync::{FrameSync, SyncConfig};

/// `genicam:[DEVICE_ID]`.
pub struct GenicamSource {
    id: String,
    cfg: GenicamConfig,
    trigger: Trigger,
    calib: CameraCalibration,
    conn: Option<Conn>,
    rgb: Option<RgbConn>,
    sync: Option<FrameSync<DepthFrame, RgbFrame>>,
    backoff: Backoff,
    ids: FrameIds,
    report: CameraReport,
    /// Stream totals of the connections already closed.
    closed: (u64, u64, u64),
    start: Instant,
    /// The wall clock (Unix seconds) at `start`: aravis stamps each buffer's
    /// arrival on it (`system_timestamp`).
    epoch: f64,
    /// When the last RGB image arrived (the run's seconds).
    rgb_last: f64,
    /// Host time (run seconds) of the last frame, and when the camera was lost.
    last_frame: Option<f64>,
    lost_at: Option<f64>,
    fps: Option<f64>,
}

/// The wall clock, Unix seconds.
fn wall_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

fn run_s(start: Instant) -> f64 {
    start.elapsed().as_secs_f64()
}

impl GenicamSource {
    /// Open the camera `id` (the first one aravis finds when empty) as
    /// `[genicam]` says. `camera` is the configuration's `[camera]`: the
    /// intrinsics when the camera has no Scan3d focal length and principal
    /// point, and the unit the frames are handed over in.
    pub fn open(id: &str, cfg: &GenicamConfig, camera: Option<CameraCalibration>) -> Result<Self> {
        cfg.validate()?;
        let trigger = Trigger::parse(&cfg.trigger)?;
        let name = if id.is_empty() {
            "genicam".to_string()
        } else {
            id.to_string()
        };
        let mut report = CameraReport {
            device: name,
            trigger: cfg.trigger.clone(),
            ..Default::default()
        };
        let (conn, setup) = connect(id, cfg, &trigger, &mut report, camera.as_ref(), 3)?;
        let mut src = GenicamSource {
            id: id.to_string(),
            cfg: cfg.clone(),
            trigger,
            calib: setup.calib,
            conn: Some(conn),
            rgb: None,
            sync: None,
            backoff: Backoff::new(
                Duration::from_secs_f64(cfg.reconnect_min_s),
                Duration::from_secs_f64(cfg.reconnect_max_s),
            ),
            ids: FrameIds::default(),
            report,
            closed: (0, 0, 0),
            start: Instant::now(),
            epoch: wall_s(),
            rgb_last: 0.0,
            last_frame: None,
            lost_at: None,
            fps: setup.fps,
        };
        if let Some(rgb) = &cfg.rgb {
            src.rgb = Some(open_rgb(rgb, cfg)?);
            src.sync = Some(FrameSync::new(
                SyncConfig {
                    t_max: cfg.sync_t_max_ms * 1e-3,
                    max_wait: cfg.sync_max_wait_ms * 1e-3,
                    ..Default::default()
                },
                1,
            ));
        }
        Ok(src)
    }

    fn dev(&self) -> String {
        format!("genicam:{}", self.id)
    }

    /// Close a lost camera, keeping its stream's totals.
    fn lose(&mut self, why: String) -> Error {
        if let Some(c) = self.conn.take() {
            let (a, b, u) = c.stream.statistics();
            self.closed = (self.closed.0 + a, self.closed.1 + b, self.closed.2 + u);
            // Stopping a camera that has gone waits for its control channel's
            // timeouts (seconds): that happens off the frame loop, which
            // goes on to reopen it.
            std::thread::spawn(move || drop(c));
        }
        self.report.disconnects += 1;
        self.lost_at = Some(self.last_frame.unwrap_or_else(|| run_s(self.start)));
        let e = Error::device(self.dev(), format!("{why}; reconnecting"));
        self.report.last_error = Some(e.to_string());
        e
    }

    /// Reopen a lost camera when its back-off allows.
    fn reconnect(&mut self) -> Result<()> {
        let wait = self.backoff.due_in(Instant::now());
        std::thread::sleep(wait);
        let calib = self.calib.clone();
        let t = Instant::now();
        let result = connect(&self.id, &self.cfg, &self.trigger, &mut self.report, Some(&calib), 1);
        tracing::debug!(
            "{}: reopening took {:.2} s: {}",
            self.dev(),
            t.elapsed().as_secs_f64(),
            if result.is_ok() { "open" } else { "failed" }
        );
        match result {
            Ok((conn, setup)) => {
                tracing::info!(
                    "{}: reopened after {} failed attempts",
                    self.dev(),
                    self.backoff.attempts
                );
                // The outage is counted at the first frame after it (`lost_at`).
                self.backoff.succeeded();
                self.report.reconnects += 1;
                self.fps = setup.fps.or(self.fps);
                self.conn = Some(conn);
                Ok(())
            }
            Err(e) => {
                let next = self.backoff.failed(Instant::now());
                self.report.reconnect_failures += 1;
                let e = Error::device(
                    self.dev(),
                    format!(
                        "reopening failed (attempt {}): {e}; next attempt in {:.2} s",
                        self.backoff.attempts,
                        next.as_secs_f64()
                    ),
                );
                self.report.last_error = Some(e.to_string());
                Err(e)
            }
        }
    }

    /// The next depth frame and its sequence number, reopening a lost camera.
    fn read_depth(&mut self) -> Result<(DepthFrame, u64)> {
        // Failed buffers alone (a link losing packets) count towards the loss
        // too: the loop does not spin on them without end.
        let asked = Instant::now();
        loop {
            if self.conn.is_none() {
                self.reconnect()?;
            }
            let dev = self.dev();
            let Some(conn) = self.conn.as_mut() else { continue };
            if self.trigger == Trigger::Software {
                if let Err(e) = conn.camera.software_trigger() {
                    return Err(self.lose(gerr("software trigger", e)));
                }
            }
            let timeout_us = (self.cfg.lost_after_s * 1e6) as u64;
            let Some(mut buf) = conn.stream.timeout_pop_buffer(timeout_us) else {
                let why = format!("no frame in {} s", self.cfg.lost_after_s);
                return Err(self.lose(why));
            };
            if self.cfg.latest {
                while let Some(newer) = conn.stream.try_pop_buffer() {
                    if buf.status() == BufferStatus::Success {
                        self.report.stale += 1;
                        self.ids.see(buf.frame_id());
                    }
                    conn.stream.push_buffer(buf);
                    buf = newer;
                }
            }
            if buf.status() != BufferStatus::Success {
                tracing::debug!("{dev}: buffer {:?}", buf.status());
                // aravis counts it (`failed`); its frame id shows as a gap.
                conn.stream.push_buffer(buf);
                if asked.elapsed().as_secs_f64() > self.cfg.lost_after_s {
                    let why = format!("only failed buffers for {} s", self.cfg.lost_after_s);
                    return Err(self.lose(why));
                }
                continue;
            }
            let host = run_s(self.start);
            if let Some(t) = self.lost_at.take() {
                tracing::info!("{dev}: streaming again after {:.2} s", host - t);
                self.ids.reconnected(host - t, self.fps.unwrap_or(0.0));
            }
            let seq = self.ids.see(buf.frame_id());
            let depth = {
                let (w, h) = (buf.image_width(), buf.image_height());
                let fmt = buf.image_pixel_format().raw();
                let mut size = 0usize;
                // SAFETY: aravis returns the buffer's image bytes and their
                // length; the slice is dropped before the buffer goes back.
                let bytes: &[u8] = unsafe {
                    let p = aravis_sys::arv_buffer_get_image_data(buf.to_glib_none().0, &mut size);
                    if p.is_null() {
                        &[]
                    } else {
                        std::slice::from_raw_parts(p as *const u8, size)
                    }
                };
                let (w, h) = (u32::try_from(w).unwrap_or(0), u32::try_from(h).unwrap_or(0));
                conn.range.depth(fmt, w, h, bytes)
            };
            let (ts, sys) = (buf.timestamp(), buf.system_timestamp());
            conn.stream.push_buffer(buf);
            self.last_frame = Some(host);
            let data = match depth {
                Ok(d) => d,
                Err(e) => {
                    self.report.wrong_format += 1;
                    return Err(Error::Frame(format!("{dev}: frame {seq} dropped: {e}")));
                }
            };
            let arrived = arrival(sys, self.epoch, host);
            let t = frame_time(&self.cfg.clock, &mut conn.t0, ts, arrived);
            let mut frame = DepthFrame::new(conn.range.width, conn.range.height, data)?;
            frame.timestamp = t;
            return Ok((frame, seq));
        }
    }

    /// The RGB image matched to `depth` (thesis 4.3.1), or `None` when its
    /// frame is dropped unmatched (counted in the sync's statistics).
    fn match_rgb(&mut self, depth: DepthFrame) -> Result<Option<(DepthFrame, RgbFrame)>> {
        let (Some(rgb), Some(sync)) = (self.rgb.as_mut(), self.sync.as_mut()) else {
            return Ok(None);
        };
        // The RGB camera's timestamps are placed with the depth camera's
        // reference (one clock: PTP, or `host`), not a base of their own.
        let t0 = self.conn.as_ref().and_then(|c| c.t0);
        let (clock, epoch, start) = (self.cfg.clock.as_str(), self.epoch, self.start);
        let take = |b: &Buffer, sync: &mut FrameSync<DepthFrame, RgbFrame>, last: &mut f64| {
            if let Some(f) = rgb_frame(b, clock, t0, epoch, run_s(start)) {
                *last = run_s(start);
                sync.push(0, f.timestamp, f);
            }
        };
        sync.push_primary(depth.timestamp, depth);
        loop {
            while let Some(b) = rgb.stream.try_pop_buffer() {
                take(&b, sync, &mut self.rgb_last);
                rgb.stream.push_buffer(b);
            }
            let now = run_s(start);
            let mut out = sync.poll(now);
            if let Some(m) = out.pop() {
                let r = m.secondary.into_iter().next().map(|s| s.data);
                return Ok(r.map(|r| (m.primary.data, r)));
            }
            if sync.pending(None) == 0 {
                // Unmatched; an RGB camera that has stopped sending is an error.
                if now - self.rgb_last > self.cfg.lost_after_s {
                    let e = Error::device(
                        format!("genicam rgb:{}", self.cfg.rgb.as_deref().unwrap_or("")),
                        format!(
                            "no RGB image in {} s: the depth frames go unmatched",
                            self.cfg.lost_after_s
                        ),
                    );
                    self.report.last_error = Some(e.to_string());
                    return Err(e);
                }
                return Ok(None);
            }
            if let Some(b) = rgb.stream.timeout_pop_buffer(5_000) {
                take(&b, sync, &mut self.rgb_last);
                rgb.stream.push_buffer(b);
            }
        }
    }

    /// The source's counters now.
    pub fn camera_report(&self) -> CameraReport {
        let mut r = self.report.clone();
        let (mut a, mut b, mut u) = self.closed;
        if let Some(c) = &self.conn {
            let s = c.stream.statistics();
            (a, b, u) = (a + s.0, b + s.1, u + s.2);
        }
        (r.completed, r.failed, r.underruns) = (a, b, u);
        r.lost = self.ids.lost;
        r.outage_s = self.ids.outage_s;
        r.outage_lost = self.ids.outage_lost;
        r.numbered = self.ids.numbered();
        r.sync = self.sync.as_ref().map(|s| s.stats.clone());
        r
    }
}

impl FrameSource for GenicamSource {
    fn next_frame(&mut self) -> Result<Option<DataFrame>> {
        loop {
            let (depth, seq) = self.read_depth()?;
            let (depth, rgb) = if self.rgb.is_some() {
                match self.match_rgb(depth)? {
                    Some((d, r)) => (d, Some(r)),
                    // Unmatched: dropped, as the thesis' synchroniser drops it.
                    None => continue,
                }
            } else {
                (depth, None)
            };
            self.report.delivered += 1;
            return Ok(Some(DataFrame {
                seq,
                depth,
                rgb,
                encoder_counts: None,
                truth: None,
                labels: None,
                truth_boxes: None,
                boxes: None,
                box_shift: [0.0; 3],
            }));
        }
    }

    fn depth_calibration(&self) -> &CameraCalibration {
        &self.calib
    }

    fn name(&self) -> String {
        self.dev()
    }

    fn fps(&self) -> Option<f64> {
        self.fps
    }

    fn rig(&self) -> RigHints {
        RigHints {
            camera: Some(self.calib.clone()),
            ..Default::default()
        }
    }

    fn live(&self) -> bool {
        true
    }

    fn has_rgb(&self) -> bool {
        self.rgb.is_some()
    }

    fn report(&self) -> Option<serde_json::Value> {
        serde_json::to_value(self.camera_report()).ok()
    }
}

/// When a buffer arrived, on the run's clock: aravis' `system_timestamp`
/// (wall-clock ns) less the source's start, or `host` where it has none.
fn arrival(sys_ns: u64, epoch: f64, host: f64) -> f64 {
    if sys_ns == 0 {
        host
    } else {
        sys_ns as f64 * 1e-9 - epoch
    }
}

/// A frame's time on the run's clock: `host`, its arrival; `device`, the
/// camera's timestamp from this connection's first frame on (`t0`: its
/// timestamp and arrival), so time goes on across a reconnection.
fn frame_time(clock: &str, t0: &mut Option<(u64, f64)>, ts: u64, arrived: f64) -> f64 {
    if clock == "host" || ts == 0 {
        return arrived;
    }
    let (ts0, base) = *t0.get_or_insert((ts, arrived));
    match ts.checked_sub(ts0) {
        Some(d) => base + d as f64 * 1e-9,
        // A device clock that went back (reset): start again from here.
        None => {
            *t0 = Some((ts, arrived));
            arrived
        }
    }
}

/// An RGB8 buffer as an RGB frame (`None` when it failed, is not RGB8 of its
/// size, or comes before the depth camera's first frame).
fn rgb_frame(b: &Buffer, clock: &str, t0: Option<(u64, f64)>, epoch: f64, host: f64) -> Option<RgbFrame> {
    if b.status() != BufferStatus::Success || b.image_pixel_format() != aravis::PixelFormat::RGB_8_PACKED {
        return None;
    }
    let (w, h) = (
        u32::try_from(b.image_width()).ok()?,
        u32::try_from(b.image_height()).ok()?,
    );
    let n = 3 * w as usize * h as usize;
    let mut size = 0usize;
    // SAFETY: as in `read_depth`: the slice lives while `b` is borrowed.
    let bytes: &[u8] = unsafe {
        let p = aravis_sys::arv_buffer_get_image_data(b.to_glib_none().0, &mut size);
        if p.is_null() {
            return None;
        }
        std::slice::from_raw_parts(p as *const u8, size)
    };
    let data = bytes.get(..n)?.to_vec();
    // On the depth camera's reference; none yet: the image is older than every depth frame.
    let mut t0 = t0;
    t0?;
    let timestamp = frame_time(
        clock,
        &mut t0,
        b.timestamp(),
        arrival(b.system_timestamp(), epoch, host),
    );
    Some(RgbFrame {
        width: w,
        height: h,
        data,
        timestamp,
    })
}
