//! The Kinect v2 binding (feature `kinect2`; `scripts/install-libfreenect2`
//! builds libfreenect2): with no device, opening one is a clear error; and
//! libfreenect2's own `undistortDepth`, from the nominal IR parameters,
//! agrees with our Brown-Conrady model within half a pixel over the frame.

#![cfg(feature = "kinect2")]

use asparagus_vision::io::kinect2::{self, ColorParams, IrParams, Registration, HEIGHT, WIDTH};
use asparagus_vision::io::kinect2_model::ColourModel;

/// The nominal Kinect v2 IR parameters of `calibration/kinect_v2.toml`.
fn ir() -> IrParams {
    IrParams {
        fx: 365.456,
        fy: 365.456,
        cx: 254.878,
        cy: 205.395,
        k1: 0.0905474,
        k2: -0.26819,
        k3: 0.0950862,
        p1: 0.0,
        p2: 0.0,
    }
}

#[test]
fn kinect2_with_no_device_is_a_clear_error_at_once() {
    let t = std::time::Instant::now();
    assert_eq!(
        kinect2::device_count().unwrap(),
        0,
        "a Kinect v2 is attached: this test expects none"
    );
    let e = kinect2::open("").unwrap_err().to_string();
    assert!(e.contains("no Kinect v2 found: libfreenect2 saw 0 devices"), "{e}");
    // As a run's source, the same error.
    let opts = asparagus_vision::run::RunOptions {
        source: "kinect2:".into(),
        frames: 1,
        galil: "model".into(),
        ..Default::default()
    };
    let halt = std::sync::atomic::AtomicBool::new(false);
    let e = asparagus_vision::run::run(&Default::default(), &opts, &halt, &mut |_| {})
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no Kinect v2 found: libfreenect2 saw 0 devices"), "{e}");
    assert!(t.elapsed().as_secs() < 5, "{:?}", t.elapsed());
}

/// Each undistorted pixel takes the depth of the distorted pixel nearest our
/// model's distorted position: encode every source pixel's index in its
/// depth and read back which one each output pixel took.
#[test]
fn kinect2_undistortion_agrees_with_ours_within_half_a_pixel() {
    for p in [
        ir(),
        IrParams {
            p1: 0.002,
            p2: -0.001,
            ..ir()
        },
    ] {
        let reg = Registration::new(&p, &ColorParams::default()).unwrap();
        let n = (WIDTH * HEIGHT) as usize;
        let depth: Vec<f32> = (0..n).map(|i| (i + 1) as f32).collect();
        let out = reg.undistort_depth(&depth).unwrap();
        let calib = kinect2::ir_calibration(&p);
        let (mut mapped, mut worst, mut border) = (0usize, 0f64, 0usize);
        for (j, &v) in out.iter().enumerate() {
            let (u, w) = ((j % WIDTH as usize) as f64, (j / WIDTH as usize) as f64);
            let (xd, yd) = calib
                .distortion
                .distort((u - calib.cx) / calib.fx, (w - calib.cy) / calib.fy);
            let (ud, vd) = (calib.fx * xd + calib.cx, calib.fy * yd + calib.cy);
            if v == 0.0 {
                // Only where our model leaves the image too (to within rounding).
                assert!(
                    !(-0.5 + 1e-3..WIDTH as f64 - 0.5 - 1e-3).contains(&ud)
                        || !(-0.5 + 1e-3..HEIGHT as f64 - 0.5 - 1e-3).contains(&vd),
                    "pixel {j}: libfreenect2 has none, ours ({ud}, {vd})"
                );
                continue;
            }
            let src = v as usize - 1;
            let (su, sv) = ((src % WIDTH as usize) as f64, (src / WIDTH as usize) as f64);
            // libfreenect2 rounds with (int)(x + 0.5), which truncates towards
            // zero: a position in (-1, -0.5) lands on row or column 0.
            // Those border pixels are held to a pixel, the rest to half a one.
            let e = (su - ud).abs().max((sv - vd).abs());
            if ud < -0.5 || vd < -0.5 {
                assert!(
                    e < 1.0,
                    "border pixel ({u}, {w}): ours ({ud}, {vd}), libfreenect2 ({su}, {sv})"
                );
                border += 1;
                continue;
            }
            worst = worst.max(e);
            mapped += 1;
        }
        assert!(worst <= 0.5 + 1e-3, "{p:?}: {worst} px");
        assert!(mapped > n * 9 / 10, "{mapped} of {n} pixels mapped");
        eprintln!("{p:?}: {mapped} of {n} pixels within {worst:.4} px, {border} border pixels within 1 px");
    }
    assert!(Registration::new(&ir(), &ColorParams::default())
        .unwrap()
        .undistort_depth(&[0.0; 5])
        .is_err());
}

/// Colour parameters of the form a Kinect v2 reports (`getColorCameraParams`):
/// values libfreenect2 users have posted from a device (an assumption: no
/// Kinect here to read its own).
fn colour() -> ColorParams {
    ColorParams {
        fx: 1081.372,
        fy: 1081.372,
        cx: 959.5,
        cy: 539.5,
        shift_d: 863.0,
        shift_m: 52.0,
        mx: [
            0.000449294,
            1.91656e-05,
            4.82909e-05,
            0.000353673,
            -2.44043e-05,
            -1.19426e-05,
            0.000988431,
            0.642474,
            0.00500649,
            0.142021,
        ],
        my: [
            4.42793e-06,
            0.000724863,
            0.000398557,
            4.90383e-05,
            0.000136024,
            0.00107291,
            -1.75609e-05,
            -0.00554287,
            0.641834,
            0.0100612,
        ],
    }
}

fn model(ir: &IrParams, c: &ColorParams) -> ColourModel {
    let f = |a: [f32; 10]| a.map(|v| v as f64);
    ColourModel {
        ir_cx: ir.cx as f64,
        ir_cy: ir.cy as f64,
        fx: c.fx as f64,
        cx: c.cx as f64,
        cy: c.cy as f64,
        shift_d: c.shift_d as f64,
        shift_m: c.shift_m as f64,
        mx: f(c.mx),
        my: f(c.my),
    }
}

/// The working depth range (thesis: the camera 1.3-1.5 m above the soil;
/// the 0.8-3 m), mm.
const DEPTHS_MM: [f32; 8] = [800.0, 1000.0, 1200.0, 1400.0, 1600.0, 2000.0, 2500.0, 3000.0];

/// Our depth → colour model against `Registration::apply` over the whole
/// frame and 0.8-3 m: the same pixel within 0.01 px (libfreenect2 computes in
/// single precision). And the thesis' homography H_p, fitted as `calibrate
/// homography` fits it to apply's pairs at 1.4 m, holds there to a pixel but
/// not over the range: a plane's homography has no parallax, and the colour
/// camera's 52 mm offset moves a point by f_x s_m |1/z − 1/1400| colour
/// pixels away from 1.4 m (tens of pixels at 0.8 m); the test states it.
#[test]
fn kinect2_depth_to_colour_agrees_with_registration_apply() {
    let (ir, c) = (ir(), colour());
    let reg = Registration::new(&ir, &c).unwrap();
    let ours = model(&ir, &c);
    let mut worst = 0f64;
    let mut n = 0;
    for y in (0..HEIGHT).step_by(3) {
        for x in (0..WIDTH).step_by(3) {
            for z in DEPTHS_MM {
                let (u, v) = reg.apply(x, y, z).unwrap();
                let (mu, mv) = ours.colour_pixel(x as f64, y as f64, z as f64).unwrap();
                worst = worst.max((mu - u as f64).abs().max((mv - v as f64).abs()));
                n += 1;
            }
        }
    }
    eprintln!("ours vs Registration::apply: {n} points, worst {worst:.5} colour px");
    assert!(worst < 0.01, "{worst} px");

    // H_p: RGB pixel -> depth pixel, fitted at 1.4 m on a grid.
    let at = |z: f32| -> Vec<asparagus_vision::homography::Pair> {
        let mut p = Vec::new();
        for y in (10..HEIGHT - 10).step_by(20) {
            for x in (10..WIDTH - 10).step_by(20) {
                let (u, v) = reg.apply(x, y, z).unwrap();
                if (0.0..1920.0).contains(&u) && (0.0..1080.0).contains(&v) {
                    p.push(((u as f64, v as f64), (x as f64, y as f64)));
                }
            }
        }
        p
    };
    let fit = at(1400.0);
    let h = asparagus_vision::homography::fit(&fit).unwrap();
    let at_fit = asparagus_vision::homography::rmse(&h, &fit);
    eprintln!("H_p fitted at 1.4 m: {} pairs, rmse {at_fit:.3} depth px", fit.len());
    assert!(at_fit < 1.0, "{at_fit}");
    // Away from 1.4 m the error is the parallax, in depth pixels: the colour
    // shift f_x s_m |1/z − 1/1400| over the colour/depth scale (about 2.97).
    for z in DEPTHS_MM {
        let pairs = at(z);
        let e = asparagus_vision::homography::rmse(&h, &pairs);
        let parallax = c.fx as f64 * c.shift_m as f64 * (1.0 / z as f64 - 1.0 / 1400.0).abs();
        let bound = at_fit + parallax / (1081.372 / 365.456) * 1.2;
        eprintln!(
            "  at {:.1} m: rmse {e:.2} depth px (parallax bound {bound:.2})",
            z / 1000.0
        );
        assert!(e <= bound + 0.05, "{z} mm: {e} > {bound}");
    }
}
