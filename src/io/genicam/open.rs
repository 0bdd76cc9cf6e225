//! Opening a GenICam camera and setting it up from `[genicam]`: the range
//! component's format, region, exposure, trigger, frame rate, packet size,
//! its Scan3d features, and the stream with its buffers; the RGB camera too.

use std::time::Duration;

use aravis::prelude::*;
use aravis::{Buffer, Camera, Stream};

use super::config::{GenicamConfig, Trigger};
use super::list::{gerr, ARAVIS};
use super::range::{RangeFormat, RangePixel};
use super::report::CameraReport;
use crate::calib::CameraCalibration;
use crate::error::{Error, Result};

/// The largest buffer a camera may ask for (a 16384x16384 16-bit image).
const MAX_PAYLOAD: usize = 512 << 20;

/// One open camera: the device, its stream, and how its frames read.
pub(super) struct Conn {
    pub(super) camera: Camera,
    pub(super) stream: Stream,
    pub(super) range: RangeFormat,
    /// Device timestamp (ns) of this connection's first frame, and the run's
    /// time (s) it maps to: the run's clock goes on across reconnections.
    pub(super) t0: Option<(u64, f64)>,
}

impl Drop for Conn {
    fn drop(&mut self) {
        // A camera that has gone answers with errors: nothing to do about them.
        let _ = self.camera.stop_acquisition();
        self.stream.set_emit_signals(false);
    }
}

/// The second (RGB8) camera.
pub(super) struct RgbConn {
    pub(super) camera: Camera,
    pub(super) stream: Stream,
}

impl Drop for RgbConn {
    fn drop(&mut self) {
        let _ = self.camera.stop_acquisition();
    }
}

/// What the depth camera offers, read at its first opening.
pub(super) struct Setup {
    pub(super) calib: CameraCalibration,
    pub(super) fps: Option<f64>,
}

/// Open and set up the camera, start its stream; the opening is tried
/// `tries` times (a reopening tries once: its back-off is the retry).
pub(super) fn connect(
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

/// Open the RGB camera, RGB8, started.
pub(super) fn open_rgb(id: &str, cfg: &GenicamConfig) -> Result<RgbConn> {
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
    Ok(RgbConn { camera: cam, stream })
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
