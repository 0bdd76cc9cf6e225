//! The Kinect v2 binding (feature `kinect2`; `scripts/install-libfreenect2`
//! builds libfreenect2): with no device, opening one is a clear error; and
//! libfreenect2's own `undistortDepth`, from the nominal IR parameters,
//! agrees with our Brown-Conrady model within half a pixel over the frame.

#![cfg(feature = "kinect2")]

use asparagus_vision::io::kinect2::{self, ColorParams, IrParams, Registration, HEIGHT, WIDTH};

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
