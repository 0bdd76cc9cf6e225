//! The Kinect v2 through libfreenect2 (cargo feature `kinect2`; the C shim
//! is `crates/libfreenect2-sys`): how many devices the bus has, and
//! libfreenect2's own `Registration` built from parameter structs (no device
//! needed), which the tests hold our camera model against. The device's IR
//! parameters become our [`CameraCalibration`] (Brown-Conrady: the same
//! model libfreenect2 undistorts with).

use crate::calib::{CameraCalibration, Distortion};
use crate::error::{Error, Result};

pub use libfreenect2_sys::{av_color_params as ColorParams, av_ir_params as IrParams};

/// Depth image size of every Kinect v2.
pub const WIDTH: u32 = 512;
pub const HEIGHT: u32 = 424;

/// Kinect v2 devices libfreenect2 sees on the USB bus.
pub fn device_count() -> Result<usize> {
    // SAFETY: the shim's functions take no pointers here and catch every C++ exception.
    let n = unsafe {
        libfreenect2_sys::av_fn2_quiet();
        libfreenect2_sys::av_fn2_device_count()
    };
    usize::try_from(n).map_err(|_| Error::device("kinect2", "libfreenect2 could not enumerate the USB bus"))
}

/// The serial numbers of the Kinect v2 devices on the bus.
pub fn serials() -> Result<Vec<String>> {
    let n = device_count()?;
    let mut out = Vec::with_capacity(n.min(16));
    for i in 0..n.min(16) {
        let mut buf = [0 as std::os::raw::c_char; 64];
        // SAFETY: the shim writes at most `buf.len()` bytes, NUL included.
        let len = unsafe { libfreenect2_sys::av_fn2_device_serial(i as i32, buf.as_mut_ptr(), buf.len() as i32) };
        if len >= 0 {
            let bytes: Vec<u8> = buf[..len as usize].iter().map(|&c| c as u8).collect();
            out.push(String::from_utf8_lossy(&bytes).into_owned());
        }
    }
    Ok(out)
}

/// Open `kinect2:[SERIAL]`: with no device, the error saying so at once.
/// Streaming from a device is not built yet (no Kinect here to test it
/// with), so with one this is an error too.
pub fn open(serial: &str) -> Result<std::convert::Infallible> {
    let n = device_count()?;
    if n == 0 {
        return Err(Error::device(
            "kinect2",
            "no Kinect v2 found: libfreenect2 saw 0 devices",
        ));
    }
    Err(Error::device(
        "kinect2",
        format!(
            "{n} Kinect v2 found{}, but streaming from one is not built yet",
            if serial.is_empty() {
                String::new()
            } else {
                format!(" (asked for {serial})")
            }
        ),
    ))
}

/// The IR (depth) camera's parameters as our calibration, depth in mm.
pub fn ir_calibration(p: &IrParams) -> CameraCalibration {
    CameraCalibration {
        name: "Kinect v2 IR (libfreenect2 parameters)".into(),
        width: WIDTH,
        height: HEIGHT,
        fx: p.fx as f64,
        fy: p.fy as f64,
        cx: p.cx as f64,
        cy: p.cy as f64,
        depth_scale: 0.001,
        distortion: Distortion {
            k1: p.k1 as f64,
            k2: p.k2 as f64,
            k3: p.k3 as f64,
            p1: p.p1 as f64,
            p2: p.p2 as f64,
            ..Default::default()
        },
    }
}

/// libfreenect2's `Registration`, made from parameter structs.
pub struct Registration {
    ptr: *mut std::os::raw::c_void,
}

impl Registration {
    pub fn new(ir: &IrParams, color: &ColorParams) -> Result<Self> {
        // SAFETY: both pointers are to live structs the shim copies from.
        let ptr = unsafe { libfreenect2_sys::av_fn2_registration_new(ir, color) };
        if ptr.is_null() {
            return Err(Error::device("kinect2", "libfreenect2 could not make a Registration"));
        }
        Ok(Registration { ptr })
    }

    /// `undistortDepth` of a 512x424 depth frame (float mm, row-major).
    pub fn undistort_depth(&self, depth: &[f32]) -> Result<Vec<f32>> {
        let n = (WIDTH * HEIGHT) as usize;
        if depth.len() != n {
            return Err(Error::Frame(format!(
                "a Kinect v2 depth frame has {n} pixels, not {}",
                depth.len()
            )));
        }
        let mut out = vec![0f32; n];
        // SAFETY: `depth` and `out` hold the 512 * 424 floats the shim reads and writes.
        let rc = unsafe { libfreenect2_sys::av_fn2_undistort_depth(self.ptr, depth.as_ptr(), out.as_mut_ptr()) };
        if rc != 0 {
            return Err(Error::device("kinect2", "undistortDepth failed"));
        }
        Ok(out)
    }

    /// `apply`: the colour pixel of undistorted depth pixel (x, y) at `z_mm`.
    pub fn apply(&self, x: u32, y: u32, z_mm: f32) -> Result<(f32, f32)> {
        if x >= WIDTH || y >= HEIGHT || !(z_mm > 0.0) {
            return Err(Error::Frame(format!(
                "apply({x}, {y}, {z_mm}): outside the 512x424 image or no depth"
            )));
        }
        let (mut cx, mut cy) = (0f32, 0f32);
        // SAFETY: the pixel is inside the image; the outputs are two live floats.
        let rc = unsafe { libfreenect2_sys::av_fn2_apply(self.ptr, x as i32, y as i32, z_mm, &mut cx, &mut cy) };
        if rc != 0 {
            return Err(Error::device("kinect2", "Registration::apply failed"));
        }
        Ok((cx, cy))
    }
}

impl Drop for Registration {
    fn drop(&mut self) {
        // SAFETY: `ptr` came from av_fn2_registration_new and is freed once.
        unsafe { libfreenect2_sys::av_fn2_registration_free(self.ptr) }
    }
}
