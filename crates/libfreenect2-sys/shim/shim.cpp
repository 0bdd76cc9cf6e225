// A C shim over libfreenect2's C++ API: only what the engine's `kinect2`
// source and its tests need. No exception crosses into Rust: every entry
// point catches and reports failure by its return value.
#include <libfreenect2/libfreenect2.hpp>
#include <libfreenect2/logger.h>
#include <libfreenect2/registration.h>
#include <libfreenect2/frame_listener.hpp>
#include <cstring>

extern "C" {

struct av_ir_params { float fx, fy, cx, cy, k1, k2, k3, p1, p2; };
struct av_color_params {
    float fx, fy, cx, cy, shift_d, shift_m;
    float mx[10]; // x3y0 x0y3 x2y1 x1y2 x2y0 x0y2 x1y1 x1y0 x0y1 x0y0
    float my[10];
};

// Silence libfreenect2's own logging (its messages go to stderr otherwise).
void av_fn2_quiet(void) {
    libfreenect2::setGlobalLogger(NULL);
}

// Kinect v2 devices on the USB bus; -1 on an error.
int av_fn2_device_count(void) {
    try {
        libfreenect2::Freenect2 f;
        return f.enumerateDevices();
    } catch (...) {
        return -1;
    }
}

// The serial number of device `idx` into `out` (NUL-terminated, at most
// `len` bytes with the NUL); its length, or -1 when there is no such device.
int av_fn2_device_serial(int idx, char* out, int len) {
    try {
        libfreenect2::Freenect2 f;
        if (idx < 0 || idx >= f.enumerateDevices() || out == nullptr || len < 1) return -1;
        std::string s = f.getDeviceSerialNumber(idx);
        int n = (int)s.size() < len - 1 ? (int)s.size() : len - 1;
        memcpy(out, s.data(), n);
        out[n] = 0;
        return n;
    } catch (...) {
        return -1;
    }
}

static libfreenect2::Freenect2Device::IrCameraParams ir_of(const av_ir_params* p) {
    libfreenect2::Freenect2Device::IrCameraParams d;
    d.fx = p->fx; d.fy = p->fy; d.cx = p->cx; d.cy = p->cy;
    d.k1 = p->k1; d.k2 = p->k2; d.k3 = p->k3; d.p1 = p->p1; d.p2 = p->p2;
    return d;
}

static libfreenect2::Freenect2Device::ColorCameraParams color_of(const av_color_params* p) {
    libfreenect2::Freenect2Device::ColorCameraParams c;
    c.fx = p->fx; c.fy = p->fy; c.cx = p->cx; c.cy = p->cy;
    c.shift_d = p->shift_d; c.shift_m = p->shift_m;
    const float* x = p->mx; const float* y = p->my;
    c.mx_x3y0 = x[0]; c.mx_x0y3 = x[1]; c.mx_x2y1 = x[2]; c.mx_x1y2 = x[3]; c.mx_x2y0 = x[4];
    c.mx_x0y2 = x[5]; c.mx_x1y1 = x[6]; c.mx_x1y0 = x[7]; c.mx_x0y1 = x[8]; c.mx_x0y0 = x[9];
    c.my_x3y0 = y[0]; c.my_x0y3 = y[1]; c.my_x2y1 = y[2]; c.my_x1y2 = y[3]; c.my_x2y0 = y[4];
    c.my_x0y2 = y[5]; c.my_x1y1 = y[6]; c.my_x1y0 = y[7]; c.my_x0y1 = y[8]; c.my_x0y0 = y[9];
    return c;
}

// A Registration from parameter structs (no device); NULL on failure.
void* av_fn2_registration_new(const av_ir_params* ir, const av_color_params* color) {
    try {
        return new libfreenect2::Registration(ir_of(ir), color_of(color));
    } catch (...) {
        return NULL;
    }
}

void av_fn2_registration_free(void* r) {
    delete static_cast<libfreenect2::Registration*>(r);
}

// undistortDepth on a 512x424 float frame (mm): `out` gets 512 * 424 floats. 0 on success.
int av_fn2_undistort_depth(const void* r, const float* depth, float* out) {
    try {
        libfreenect2::Frame in(512, 424, 4, (unsigned char*)const_cast<float*>(depth));
        libfreenect2::Frame und(512, 424, 4, (unsigned char*)out);
        static_cast<const libfreenect2::Registration*>(r)->undistortDepth(&in, &und);
        return 0;
    } catch (...) {
        return -1;
    }
}

// Registration::apply: the colour pixel of undistorted depth pixel (dx, dy) at depth dz (mm).
int av_fn2_apply(const void* r, int dx, int dy, float dz, float* cx, float* cy) {
    try {
        static_cast<const libfreenect2::Registration*>(r)->apply(dx, dy, dz, *cx, *cy);
        return 0;
    } catch (...) {
        return -1;
    }
}

}
