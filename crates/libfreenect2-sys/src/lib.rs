//! Raw bindings to this crate's C shim over libfreenect2 (`shim/shim.cpp`):
//! the device count, and `Registration` built from parameter structs. The
//! safe wrapper is the engine's `io::kinect2`.

#![allow(non_camel_case_types)]

use std::os::raw::{c_float, c_int, c_void};

/// `Freenect2Device::IrCameraParams`: the depth camera's intrinsics and
/// distortion (pixels; Brown-Conrady k1, k2, k3, p1, p2).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct av_ir_params {
    pub fx: c_float,
    pub fy: c_float,
    pub cx: c_float,
    pub cy: c_float,
    pub k1: c_float,
    pub k2: c_float,
    pub k3: c_float,
    pub p1: c_float,
    pub p2: c_float,
}

/// `Freenect2Device::ColorCameraParams`: the colour camera and the depth →
/// colour polynomial (mx, my: x3y0 x0y3 x2y1 x1y2 x2y0 x0y2 x1y1 x1y0 x0y1 x0y0).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct av_color_params {
    pub fx: c_float,
    pub fy: c_float,
    pub cx: c_float,
    pub cy: c_float,
    pub shift_d: c_float,
    pub shift_m: c_float,
    pub mx: [c_float; 10],
    pub my: [c_float; 10],
}

extern "C" {
    pub fn av_fn2_quiet();
    pub fn av_fn2_device_count() -> c_int;
    pub fn av_fn2_device_serial(idx: c_int, out: *mut std::os::raw::c_char, len: c_int) -> c_int;
    pub fn av_fn2_registration_new(ir: *const av_ir_params, color: *const av_color_params) -> *mut c_void;
    pub fn av_fn2_registration_free(r: *mut c_void);
    pub fn av_fn2_undistort_depth(r: *const c_void, depth: *const c_float, out: *mut c_float) -> c_int;
    pub fn av_fn2_apply(
        r: *const c_void,
        dx: c_int,
        dy: c_int,
        dz: c_float,
        cx: *mut c_float,
        cy: *mut c_float,
    ) -> c_int;
}
