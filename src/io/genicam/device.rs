//! The GenICam source through aravis (cargo feature `genicam`): a GigE
//! Vision or USB3 Vision ToF camera's range component as depth frames,
//! optionally a second camera's RGB8 matched to them by the thesis' frame
//! synchronisation (section 4.3.1). The camera is set up from `[genicam]`;
//! stream statistics, lost frames and reconnections are counted and reach
//! the run's report. A camera that stops sending is dropped and reopened
//! with a back-off; each failed read or reopening is an error the run loop
//! reports while the source keeps trying.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use aravis::glib::translate::ToGlibPtr;
use aravis::prelude::*;
use aravis::{Buffer, BufferStatus, Camera, Stream};
use serde::Serialize;

use super::config::{GenicamConfig, Trigger};
use super::frame_ids::FrameIds;
use super::range::{RangeFormat, RangePixel};
use crate::calib::CameraCalibration;
use crate::error::{Error, Result};
use crate::frame::{DepthFrame, RgbFrame};
use crate::io::backoff::Backoff;
use crate::io::source::{DataFrame, FrameSource};
use crate::rig::RigHints;
use crate::track::sync::{FrameSync, SyncConfig, SyncStats};

/// aravis' device list is global state: one caller at a time.
static ARAVIS: Mutex<()> = Mutex::new(());

/// The largest buffer a camera may ask for (a 16384x16384 16-bit image).
const MAX_PAYLOAD: usize = 512 << 20;

/// A camera aravis found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeviceInfo {
    /// The id `genicam:ID` opens.
    pub id: String,
    pub vendor: String,
    pub model: String,
    pub serial: String,
    pub protocol: String,
    pub address: String,
    pub pixel_formats: Vec<String>,
    /// Why the camera could not be opened to read its pixel formats.
    pub error: Option<String>,
}

fn gerr(what: &str, e: aravis::glib::Error) -> String {
    format!("{what}: {}", e.message())
}

/// The ids of the GenICam cameras that answer discovery (none is opened).
pub fn discover() -> Vec<String> {
    let _g = ARAVIS.lock().unwrap_or_else(|p| p.into_inner());
    // SAFETY: the lock above makes this the only caller of aravis' device list.
    let found = unsafe { aravis::get_device_list() };
    found.iter().map(|d| d.id.to_string_lossy().into_owned()).collect()
}

/// The GenICam cameras on every interface aravis has (GigE Vision, USB3
/// Vision), each opened to read its serial number and pixel formats.
pub fn list() -> Vec<DeviceInfo> {
    let found = {
        let _g = ARAVIS.lock().unwrap_or_else(|p| p.into_inner());
        // SAFETY: the lock above makes this the only caller of aravis' device list.
        unsafe { aravis::get_device_list() }
    };
    found
        .into_iter()
        .map(|d| {
            let s = |c: &std::ffi::CString| c.to_string_lossy().into_owned();
            let id = s(&d.id);
            let mut info = DeviceInfo {
                id: id.clone(),
                vendor: s(&d.vendor),
                model: s(&d.model),
                serial: String::new(),
                protocol: s(&d.protocol),
                address: s(&d.address),
                pixel_formats: Vec::new(),
                error: None,
            };
            let cam = {
                let _g = ARAVIS.lock().unwrap_or_else(|p| p.into_inner());
                Camera::new(Some(&id))
            };
            match cam {
                Ok(cam) => {
                    info.serial = cam.device_serial_number().map(|g| g.to_string()).unwrap_or_default();
                    match cam.dup_available_pixel_formats_as_strings() {
                        Ok(f) => info.pixel_formats = f.iter().map(|g| g.to_string()).collect(),
                        Err(e) => info.error = Some(gerr("pixel formats", e)),
                    }
                }
                Err(e) => info.error = Some(gerr("open", e)),
            }
            info
        })
        .collect()
}

/// The source's counters, in the run's report.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CameraReport {
    pub device: String,
    pub model: String,
    pub pixel_format: String,
    pub width: u32,
    pub height: u32,
    /// The frame rate the camera reports (free run), frames/s.
    pub frame_rate: Option<f64>,
    pub exposure_us: Option<f64>,
    pub trigger: String,
    /// Frames the camera numbered while the source ran (its frame ids, and
    /// its outages at their length): each was delivered, passed over (`stale`) or `lost`.
    pub numbered: u64,
    /// Frames handed to the engine.
    pub delivered: u64,
    /// aravis' stream statistics over every connection: buffers completed,
    /// failed (missing packets, timeouts) and underruns (GigE Vision: each
    /// packet of a frame that found no free buffer, so the consumer fell
    /// behind; the frame itself is a gap in `lost`).
    pub completed: u64,
    pub failed: u64,
    pub underruns: u64,
    /// Frames passed over because a newer one was waiting (`latest`): the
    /// consumer fell behind.
    pub stale: u64,
    /// Frames of the wrong size or pixel format, dropped.
    pub wrong_format: u64,
    /// Frames the camera sent that never reached the engine whole: gaps in
    /// its frame ids (failed buffers and underruns leave gaps too), and the
    /// frames of its outages (their length at its frame rate).
    pub lost: u64,
    /// Times the camera was lost, and reopened.
    pub disconnects: u64,
    pub reconnects: u64,
    /// Failed reopening attempts.
    pub reconnect_failures: u64,
    /// The RGB camera's matching, when there is one.
    pub sync: Option<SyncStats>,
    pub last_error: Option<String>,
}

/// One open camera: the device, its stream, and how its frames read.
struct Conn {
    camera: Camera,
    stream: Stream,
    range: RangeFormat,
    /// Device timestamp (ns) of this connection's first frame, and the run's
    /// time (s) it maps to: the run's clock goes on across reconnections.
    t0: Option<(u64, f64)>,
}

impl Drop for Conn {
    fn drop(&mut self) {
        // A camera that has gone answers with errors: nothing to do about them.
        let _ = self.camera.stop_acquisition();
        self.stream.set_emit_signals(false);
    }
}

/// The second (RGB8) camera.
struct RgbConn {
    camera: Camera,
    stream: Stream,
    t0: Option<(u64, f64)>,
}

impl Drop for RgbConn {
    fn drop(&mut self) {
        let _ = self.camera.stop_acquisition();
    }
}

/// What the depth camera offers, read at its first opening.
struct Setup {
    calib: CameraCalibration,
    fps: Option<f64>,
}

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
    /// Host time (run seconds) of the last frame, and when the camera was lost.
    last_frame: Option<f64>,
    lost_at: Option<f64>,
    fps: Option<f64>,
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
            let t = frame_time(&self.cfg.clock, &mut conn.t0, ts, sys, host);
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
        sync.push_primary(depth.timestamp, depth);
        loop {
            while let Some(b) = rgb.stream.try_pop_buffer() {
                if let Some(f) = rgb_frame(&b, &self.cfg.clock, &mut rgb.t0, run_s(self.start)) {
                    sync.push(0, f.timestamp, f);
                }
                rgb.stream.push_buffer(b);
            }
            let mut out = sync.poll(run_s(self.start));
            if let Some(m) = out.pop() {
                let r = m.secondary.into_iter().next().map(|s| s.data);
                return Ok(r.map(|r| (m.primary.data, r)));
            }
            if sync.pending(None) == 0 {
                return Ok(None);
            }
            if let Some(b) = rgb.stream.timeout_pop_buffer(5_000) {
                if let Some(f) = rgb_frame(&b, &self.cfg.clock, &mut rgb.t0, run_s(self.start)) {
                    sync.push(0, f.timestamp, f);
                }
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

/// Open and set up the camera, start its stream; the opening is tried
/// `tries` times (a reopening tries once: its back-off is the retry).
fn connect(
    id: &str,
    cfg: &GenicamConfig,
    trigger: &Trigger,
    report: &mut CameraReport,
    camera: Option<&CameraCalibration>,
    tries: u32,
) -> Result<(Conn, Setup)> {
    let dev = format!("genicam:{id}");
    let err = |what: &str, e: aravis::glib::Error| Error::device(&dev, gerr(what, e));
    let cam = {
        let _g = ARAVIS.lock().unwrap_or_else(|p| p.into_inner());
        // Discovery first: the stream's destination is the address of the
        // interface the camera answered on (opened without it, aravis may
        // pick another interface, and no packet arrives).
        // SAFETY: the lock above makes this the only caller of aravis' device list.
        unsafe { aravis_sys::arv_update_device_list() };
        let id = (!id.is_empty()).then_some(id);
        // The control channel is UDP: a camera that has just come up may
        // miss a request, so the first opening is tried three times.
        let mut tried = 1;
        loop {
            match Camera::new(id) {
                Ok(c) => break c,
                Err(_) if tried < tries => {
                    tried += 1;
                    std::thread::sleep(Duration::from_millis(200));
                }
                Err(e) => {
                    return Err(match id {
                        Some(_) => err("open", e),
                        None => Error::device(&dev, format!("no GenICam camera found ({})", e.message())),
                    })
                }
            }
        }
    };
    let offered: Vec<String> = cam
        .dup_available_pixel_formats_as_strings()
        .map_err(|e| err("pixel formats", e))?
        .iter()
        .map(|g| g.to_string())
        .collect();
    let pixel = match &cfg.pixel_format {
        Some(p) => RangePixel::parse(p)?,
        None if offered.iter().any(|f| f == "Coord3D_C16") => RangePixel::Coord3dC16,
        None => RangePixel::Mono16,
    };
    if !offered.iter().any(|f| f == pixel.name()) {
        return Err(Error::device(
            &dev,
            format!("the camera has no {} (it offers {})", pixel.name(), offered.join(", ")),
        ));
    }
    if let (Some(w), Some(h)) = (cfg.width, cfg.height) {
        cam.set_region(0, 0, w as i32, h as i32)
            .map_err(|e| err("set the region", e))?;
    } else if cfg.width.is_some() || cfg.height.is_some() {
        return Err(Error::Config("[genicam] width and height go together".into()));
    }
    cam.set_pixel_format_from_string(pixel.name())
        .map_err(|e| err("set the pixel format", e))?;
    if pixel == RangePixel::Coord3dC16 && has(&cam, "ComponentSelector") {
        cam.select_and_enable_component("Range", true)
            .map_err(|e| err("enable the Range component", e))?;
    }
    if let Some(x) = cfg.exposure_us {
        cam.set_exposure_time(x).map_err(|e| err("set the exposure time", e))?;
    }
    match trigger {
        Trigger::FreeRun => {
            if has(&cam, "TriggerMode") {
                cam.clear_triggers().map_err(|e| err("clear the triggers", e))?;
            }
            if let Some(f) = cfg.frame_rate {
                cam.set_frame_rate(f).map_err(|e| err("set the frame rate", e))?;
            }
        }
        Trigger::Software => cam
            .set_trigger("Software")
            .map_err(|e| err("set the software trigger", e))?,
        Trigger::Line(l) => cam.set_trigger(l).map_err(|e| err("set the trigger line", e))?,
    }
    if cam.is_gv_device() {
        match cfg.packet_size {
            Some(p) => cam
                .gv_set_packet_size(p as i32)
                .map_err(|e| err("set the packet size", e))?,
            // Negotiated when the camera can; its own setting otherwise.
            None => {
                let _ = cam.gv_auto_packet_size();
            }
        }
    }
    let (_, _, w, h) = cam.region().map_err(|e| err("read the region", e))?;
    let (w, h) = (u32::try_from(w).unwrap_or(0), u32::try_from(h).unwrap_or(0));
    if w == 0 || h == 0 || w > 16384 || h > 16384 {
        return Err(Error::device(&dev, format!("the camera reports a {w}x{h} image")));
    }
    // Scan3d features (SFNC) when the camera has them; the configuration otherwise.
    let unit = scan3d_unit(&cam);
    let scale_m = match float(&cam, "Scan3dCoordinateScale") {
        Some(s) if s > 0.0 => s * unit,
        _ => cfg.scale_m.ok_or_else(|| {
            Error::Config(format!(
                "{dev}: the camera has no Scan3dCoordinateScale: set [genicam] scale_m (metres per {} unit)",
                pixel.name()
            ))
        })?,
    };
    let offset_m = float(&cam, "Scan3dCoordinateOffset").map_or(cfg.offset_m, |o| o * unit);
    let invalid = match cam.boolean("Scan3dInvalidDataFlag") {
        Ok(true) => float(&cam, "Scan3dInvalidDataValue")
            .filter(|v| (0.0..=65535.0).contains(v))
            .map(|v| v as u16),
        _ => None,
    };
    let intrinsics = match (
        float(&cam, "Scan3dFocalLength"),
        float(&cam, "Scan3dPrincipalPointU"),
        float(&cam, "Scan3dPrincipalPointV"),
    ) {
        (Some(f), Some(cx), Some(cy)) if f > 0.0 => Some((f, cx, cy)),
        _ => None,
    };
    let model = cam.model_name().map(|g| g.to_string()).unwrap_or_default();
    let calib = match (camera, intrinsics) {
        (Some(c), _) => c.clone(),
        (None, Some((f, cx, cy))) => CameraCalibration {
            name: format!("{model} (Scan3d features)"),
            width: w,
            height: h,
            fx: f,
            fy: f,
            cx,
            cy,
            depth_scale: scale_m,
            distortion: Default::default(),
        },
        (None, None) => {
            return Err(Error::Config(format!(
                "{dev}: the camera has no Scan3dFocalLength / Scan3dPrincipalPoint: set [camera] \
                 (a calibration file or inline intrinsics; `calibrate` fits them)"
            )))
        }
    };
    if (calib.width, calib.height) != (w, h) {
        return Err(Error::Config(format!(
            "{dev}: the camera sends {w}x{h}, [camera] is {}x{}",
            calib.width, calib.height
        )));
    }
    let range = RangeFormat {
        pixel,
        width: w,
        height: h,
        scale_m,
        offset_m,
        invalid,
        out_scale_m: calib.depth_scale,
    };
    let payload = cam.payload().map_err(|e| err("read the payload size", e))? as usize;
    if payload < 2 * w as usize * h as usize || payload > MAX_PAYLOAD {
        return Err(Error::device(
            &dev,
            format!("payload of {payload} bytes for a {w}x{h} 16-bit image"),
        ));
    }
    let stream = cam.create_stream().map_err(|e| err("create the stream", e))?;
    for _ in 0..cfg.buffers {
        stream.push_buffer(Buffer::new_allocate(payload));
    }
    cam.start_acquisition().map_err(|e| err("start the acquisition", e))?;
    let fps = cam.frame_rate().ok().filter(|f| f.is_finite() && *f > 0.0);
    let r = report;
    r.model = model;
    r.pixel_format = pixel.name().into();
    (r.width, r.height) = (w, h);
    r.frame_rate = fps;
    r.exposure_us = cam.exposure_time().ok();
    Ok((
        Conn {
            camera: cam,
            stream,
            range,
            t0: None,
        },
        Setup { calib, fps },
    ))
}

/// A frame's time on the run's clock: the device's timestamps from this
/// connection's first frame on (`device`), or the buffer's arrival (`host`).
fn frame_time(clock: &str, t0: &mut Option<(u64, f64)>, ts: u64, _sys: u64, host: f64) -> f64 {
    if clock == "host" || ts == 0 {
        return host;
    }
    let (ts0, base) = *t0.get_or_insert((ts, host));
    match ts.checked_sub(ts0) {
        Some(d) => base + d as f64 * 1e-9,
        // A device clock that went back (reset): start again from now.
        None => {
            *t0 = Some((ts, host));
            host
        }
    }
}

/// An RGB8 buffer as an RGB frame (`None` when it failed or is not RGB8 of its size).
fn rgb_frame(b: &Buffer, clock: &str, t0: &mut Option<(u64, f64)>, host: f64) -> Option<RgbFrame> {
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
    let timestamp = frame_time(clock, t0, b.timestamp(), b.system_timestamp(), host);
    Some(RgbFrame {
        width: w,
        height: h,
        data,
        timestamp,
    })
}

/// Open the RGB camera, RGB8, started.
fn open_rgb(id: &str, cfg: &GenicamConfig) -> Result<RgbConn> {
    let dev = format!("genicam rgb:{id}");
    let err = |what: &str, e: aravis::glib::Error| Error::device(&dev, gerr(what, e));
    let cam = {
        let _g = ARAVIS.lock().unwrap_or_else(|p| p.into_inner());
        Camera::new(Some(id)).map_err(|e| err("open", e))?
    };
    cam.set_pixel_format_from_string("RGB8")
        .map_err(|e| err("set RGB8", e))?;
    if let Some(f) = cfg.frame_rate {
        cam.set_frame_rate(f).map_err(|e| err("set the frame rate", e))?;
    }
    if cam.is_gv_device() {
        if let Some(p) = cfg.packet_size {
            cam.gv_set_packet_size(p as i32)
                .map_err(|e| err("set the packet size", e))?;
        }
    }
    let payload = cam.payload().map_err(|e| err("read the payload size", e))? as usize;
    if payload == 0 || payload > MAX_PAYLOAD {
        return Err(Error::device(&dev, format!("payload of {payload} bytes")));
    }
    let stream = cam.create_stream().map_err(|e| err("create the stream", e))?;
    for _ in 0..cfg.buffers {
        stream.push_buffer(Buffer::new_allocate(payload));
    }
    cam.start_acquisition().map_err(|e| err("start the acquisition", e))?;
    Ok(RgbConn {
        camera: cam,
        stream,
        t0: None,
    })
}

/// The camera has the feature `name`.
fn has(cam: &Camera, name: &str) -> bool {
    cam.is_feature_available(name).unwrap_or(false)
}

/// A float feature when the camera has it.
fn float(cam: &Camera, name: &str) -> Option<f64> {
    if !has(cam, name) {
        return None;
    }
    cam.float(name).ok().filter(|v| v.is_finite())
}

/// Metres per Scan3dDistanceUnit (SFNC: Millimeter by default).
fn scan3d_unit(cam: &Camera) -> f64 {
    if !has(cam, "Scan3dDistanceUnit") {
        return 0.001;
    }
    match cam.string("Scan3dDistanceUnit").map(|g| g.to_string()).as_deref() {
        Ok("Meter") => 1.0,
        Ok("Inch") => 0.0254,
        _ => 0.001,
    }
}
