//! The GPU frame pipeline (`perceive::gpu::GpuFramePipeline`: one submission,
//! one readback) against the CPU backend's (`perceive::cpu::FramePipeline`) on
//! simulated field frames with range noise and flying pixels, for each kind
//! of mask (boxes of this frame and of a pose 5 cm back), CP filter on and
//! off, RANSAC and MHM; and the count of submissions and readbacks per frame
//! with either. Runs on whatever adapter wgpu finds (lavapipe in CI); a
//! missing adapter fails with the install hint.

use std::collections::HashSet;
use std::sync::Arc;

use asparagus_vision::gpu::context::LAVAPIPE_HINT;
use asparagus_vision::gpu::{GpuContext, GpuOptions};
use asparagus_vision::mask::BoxMask;
use asparagus_vision::perceive::cpu::FramePipeline;
use asparagus_vision::perceive::gpu::{GpuFramePipeline, DEFAULT_MAX_CLUSTERS};
use asparagus_vision::perceive::PerceiveConfig;
use asparagus_vision::sim::{self, Profile, Simulator, TofConfig};
use asparagus_vision::soil::PlaneMethod;
use asparagus_vision::spear::SpearObservation;

mod common;

fn gpu() -> Arc<GpuContext> {
    match GpuContext::new(&GpuOptions {
        adapter: None,
        allow_software: true,
    }) {
        Ok(c) => Arc::new(c),
        Err(e) => panic!("the GPU frame tests need a Vulkan adapter: {e}\nTo run them on the CPU, {LAVAPIPE_HINT}."),
    }
}

/// Angle between two planes' normals (radians) and the difference of their d.
fn plane_gap(a: [f64; 4], b: [f64; 4]) -> (f64, f64) {
    // atan2(|a x b|, a . b): well conditioned near 0, blind to an f32 normal's length error.
    let (a3, b3) = (glam::DVec3::new(a[0], a[1], a[2]), glam::DVec3::new(b[0], b[1], b[2]));
    (a3.cross(b3).length().atan2(a3.dot(b3)), (a[3] - b[3]).abs())
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn gap(g: &SpearObservation, c: &SpearObservation) -> f64 {
    dist(g.base, c.base)
        .max(dist(g.top, c.top))
        .max((g.length - c.length).abs())
}

/// GPU spears without a CPU spear within `tol_m` (base, top and length), and
/// CPU spears without a GPU one.
fn unmatched(gpu: &[SpearObservation], cpu: &[SpearObservation], tol_m: f64) -> usize {
    let lonely = |a: &[SpearObservation], b: &[SpearObservation]| {
        a.iter().filter(|x| !b.iter().any(|y| gap(x, y) <= tol_m)).count()
    };
    lonely(gpu, cpu) + lonely(cpu, gpu)
}

/// The two frames on `frames` simulated field frames, each under every mask,
/// CP filter on and off, the soil plane by `method`: every frame within the
/// tolerances below; returns (compared, exact, matched, total).
fn agree_on_field_frames(method: PlaneMethod, frames: usize) -> (usize, usize, usize, usize) {
    let ctx = gpu();
    let simu = Simulator::new(Profile::parse("field-nz").unwrap(), TofConfig::default(), 3, 12).unwrap();
    let calib = sim::kinect_v2();
    let rgb_of = asparagus_vision::cpu::mask_warp::rgb_table(&simu.homography, calib.width, calib.height).unwrap();
    let mut det = asparagus_vision::detect::sim::SimDetector::new("perfect").unwrap();
    let spears: HashSet<u16> = simu.spear_labels();
    let (mut compared, mut exact, mut matched, mut total) = (0, 0, 0, 0);
    let mut worst = (0f64, 0f64);
    for no_cp_filter in [false, true] {
        let mut cfg = PerceiveConfig {
            no_cp_filter,
            ..Default::default()
        }
        .for_field();
        cfg.soil.method = method;
        let mut cpu = FramePipeline::new(&calib, &Default::default(), cfg.clone()).unwrap();
        let mut gpu =
            GpuFramePipeline::new(ctx.clone(), &calib, &Default::default(), cfg, DEFAULT_MAX_CLUSTERS).unwrap();
        for k in 0..frames {
            let frame = simu.frame(k * 11);
            let boxes = asparagus_vision::detect::sim::detector_boxes(&mut det, &frame, 3, 0.5).unwrap();
            let masks = [
                BoxMask::None,
                BoxMask::Labels {
                    labels: &frame.depth_labels,
                    spears: &spears,
                },
                BoxMask::Boxes {
                    boxes: &boxes,
                    rgb_of: &rgb_of,
                    margin: 4.0,
                    shift: [0.0; 3],
                },
                BoxMask::Boxes {
                    boxes: &boxes,
                    rgb_of: &rgb_of,
                    margin: 4.0,
                    shift: [0.0, -0.035, 0.035],
                },
            ];
            for (m, mask) in masks.iter().enumerate() {
                let want = cpu.run(&frame.depth, mask).unwrap().clone();
                let got = gpu.run(&frame.depth, mask).unwrap();
                let what = format!("{method:?}, cp filter {}, frame {k}, mask {m}", !no_cp_filter);
                let (Some(gp), Some(cp)) = (got.plane, want.plane) else {
                    panic!("{what}: plane gpu {:?} cpu {:?}", got.plane, want.plane);
                };
                let (angle, dd) = plane_gap(gp, cp);
                worst = (worst.0.max(angle), worst.1.max(dd));
                // f32 against f64 solves of the same inliers.
                assert!(angle < 2e-5 && dd < 2e-5, "{what}: planes {gp:?} / {cp:?}");
                // The residual and the clusters follow from the plane: a point
                // within f32 rounding of the band's edge may fall either way,
                // and may change a cluster's size (its rank) or bridge two.
                let dres = got.residual.abs_diff(want.residual);
                assert!(
                    dres * 1000 <= want.residual.max(1),
                    "{what}: residual {} / {}",
                    got.residual,
                    want.residual
                );
                assert!(
                    got.clusters.abs_diff(want.clusters) <= dres,
                    "{what}: clusters {} / {}",
                    got.clusters,
                    want.clusters
                );
                let lost = unmatched(&got.spears, &want.spears, 1e-3);
                assert!(
                    lost <= 2 * dres,
                    "{what}: {lost} spears unmatched, residual differs by {dres}"
                );
                if dres == 0 {
                    // The same points: the same clusters in the same order, the
                    // same spears to f32 rounding.
                    assert_eq!(got.clusters, want.clusters, "{what}");
                    assert_eq!(got.spears.len(), want.spears.len(), "{what}");
                    for (g, c) in got.spears.iter().zip(&want.spears) {
                        // A point at f32 rounding of a CP band's edge may fall
                        // either way: the model then moves by that point.
                        let tol = if g.n_points == c.n_points { 1e-4 } else { 1e-3 };
                        assert!(gap(g, c) <= tol, "{what}: {g:?} / {c:?}");
                        assert_eq!(g.cluster_id, c.cluster_id, "{what}");
                        assert!(g.n_points.abs_diff(c.n_points) <= 1, "{what}: {g:?} / {c:?}");
                        assert_eq!(g.widths.len(), c.widths.len(), "{what}: {g:?} / {c:?}");
                    }
                    exact += 1;
                }
                matched += got.spears.len() + want.spears.len() - lost;
                total += got.spears.len() + want.spears.len();
                compared += 1;
            }
        }
    }
    eprintln!(
        "{method:?}: {compared} frames compared, {exact} with the same residual; {matched} of {total} spears matched; \
         planes apart by at most {:.1e} rad and {:.1e} m",
        worst.0, worst.1
    );
    assert_eq!(compared, 8 * frames);
    (compared, exact, matched, total)
}

#[test]
fn gpu_frame_agrees_with_the_cpu_frame() {
    let (compared, exact, matched, total) = agree_on_field_frames(PlaneMethod::Ransac, 6);
    // Most frames see the very same residual points, and nearly every spear
    // has its twin.
    assert!(
        exact * 3 >= compared * 2,
        "only {exact} of {compared} frames with the same residual"
    );
    assert!(
        total >= 60 && matched * 100 >= total * 97,
        "{matched} of {total} spears matched"
    );
}

/// MHM in the one-submission frame (l_max, the members' plane and its
/// refinement on the GPU) against the CPU frame's MHM (f64 fits).
#[test]
fn gpu_frame_agrees_with_the_cpu_frame_with_mhm() {
    let (compared, exact, matched, total) = agree_on_field_frames(PlaneMethod::Mhm, 3);
    assert!(
        exact * 3 >= compared * 2,
        "only {exact} of {compared} frames with the same residual"
    );
    assert!(
        total >= 30 && matched * 100 >= total * 97,
        "{matched} of {total} spears matched"
    );
}

/// Real data with more residual points than lavapipe's 65,535-iteration loop
/// limit: the three vendored OpenNI frames (640x480, ~75k points above the
/// floor, clusters of up to 25,000 points), PCL's clustering parameters.
#[test]
fn gpu_frame_agrees_with_the_cpu_frame_on_the_openni_frames() {
    let ctx = gpu();
    let (calib, frames, _) = asparagus_vision::bench::pipeline_frames(640, 480, 3).unwrap();
    let mut cfg = PerceiveConfig::default();
    cfg.cluster.min_size = 100;
    let mut cpu = FramePipeline::new(&calib, &Default::default(), cfg.clone()).unwrap();
    let mut gpu = GpuFramePipeline::new(ctx, &calib, &Default::default(), cfg, DEFAULT_MAX_CLUSTERS).unwrap();
    let mut most = 0;
    for (k, f) in frames.iter().enumerate() {
        let want = cpu.run(f, &BoxMask::None).unwrap().clone();
        let got = gpu.run(f, &BoxMask::None).unwrap();
        let (Some(gp), Some(cp)) = (got.plane, want.plane) else {
            panic!("frame {k}: plane gpu {:?} cpu {:?}", got.plane, want.plane);
        };
        let (angle, dd) = plane_gap(gp, cp);
        assert!(angle < 2e-5 && dd < 2e-5, "frame {k}: planes {gp:?} / {cp:?}");
        let dres = got.residual.abs_diff(want.residual);
        assert!(
            dres * 1000 <= want.residual,
            "frame {k}: residual {} / {}",
            got.residual,
            want.residual
        );
        assert!(got.clusters.abs_diff(want.clusters) <= dres, "frame {k}: clusters");
        let lost = unmatched(&got.spears, &want.spears, 2e-3);
        assert!(
            lost <= 2 * dres,
            "frame {k}: {lost} models unmatched, residual differs by {dres}"
        );
        most = most.max(want.residual);
    }
    assert!(most > 65_535, "the frames leave {most} points");
}

/// `n` frames, `step` apart, of a simulated field of `length` frames and
/// seed `seed`, with the "thesis" detector's boxes and the depth → RGB table.
#[allow(clippy::type_complexity)] // ok: a test's three parallel inputs
fn boxed_frames(
    seed: u64,
    length: usize,
    n: usize,
    step: usize,
) -> (Vec<sim::SimFrame>, Vec<Vec<glam::Vec4>>, Vec<glam::Vec2>) {
    let simu = Simulator::new(Profile::parse("field-nz").unwrap(), TofConfig::default(), seed, length).unwrap();
    let calib = sim::kinect_v2();
    let rgb_of = asparagus_vision::cpu::mask_warp::rgb_table(&simu.homography, calib.width, calib.height).unwrap();
    let mut det = asparagus_vision::detect::sim::SimDetector::new("thesis").unwrap();
    let frames: Vec<_> = (0..n).map(|k| simu.frame(k * step)).collect();
    let boxes = frames
        .iter()
        .map(|f| asparagus_vision::detect::sim::detector_boxes(&mut det, f, seed, 0.94).unwrap())
        .collect();
    (frames, boxes, rgb_of)
}

#[test]
fn one_submission_and_one_readback_per_frame() {
    let ctx = gpu();
    let calib = sim::kinect_v2();
    let (frames, boxes, rgb_of) = boxed_frames(5, 4, 4, 5);
    let mask = |i: usize| BoxMask::Boxes {
        boxes: &boxes[i],
        rgb_of: &rgb_of,
        margin: 4.0,
        shift: [0.0; 3],
    };
    for method in [PlaneMethod::Ransac, PlaneMethod::Mhm] {
        let mut cfg = PerceiveConfig::default().for_field();
        cfg.soil.method = method;
        let mut pipe =
            GpuFramePipeline::new(ctx.clone(), &calib, &Default::default(), cfg, DEFAULT_MAX_CLUSTERS).unwrap();
        pipe.run(&frames[0].depth, &mask(0)).unwrap(); // the first frame uploads the table
        let (s0, r0) = (ctx.submissions(), ctx.readbacks());
        let mut spears = 0;
        for f in 0..12 {
            let out = pipe.run(&frames[f % 4].depth, &mask(f % 4)).unwrap();
            assert!(out.plane.is_some(), "{method:?}, frame {f}: a plane");
            spears += out.spears.len();
            // Per-stage GPU times ride in the same readback where the adapter stamps.
            let m = out.ms;
            if ctx.timestamps {
                assert!(m.cloud > 0.0 && m.plane > 0.0 && m.cluster > 0.0, "{m:?}");
            } else {
                assert_eq!(m, Default::default());
            }
        }
        assert_eq!(
            ctx.submissions() - s0,
            12,
            "{method:?}: queue submissions over 12 frames"
        );
        assert_eq!(ctx.readbacks() - r0, 12, "{method:?}: readbacks over 12 frames");
        assert!(spears > 0, "{method:?}: the frames found spears");
    }
}

/// Three frames in flight (each slot its own buffers, the oldest collected
/// when all three are busy) give exactly the outputs of one frame at a time,
/// with one submission and one readback per frame; a fourth submission while
/// three are in flight and a bad frame are errors that leave the queue as it
/// was.
#[test]
fn frames_in_flight_give_what_one_frame_at_a_time_gives() {
    let ctx = gpu();
    let calib = sim::kinect_v2();
    let (frames, boxes, rgb_of) = boxed_frames(7, 8, 6, 3);
    // Masks change from frame to frame: boxes, none, boxes from a shifted pose.
    let mask = |i: usize| match i % 3 {
        1 => BoxMask::None,
        m => BoxMask::Boxes {
            boxes: &boxes[i],
            rgb_of: &rgb_of,
            margin: 4.0,
            shift: [0.0, -0.035 * m as f32 / 2.0, 0.0],
        },
    };
    let untimed = |o: &asparagus_vision::perceive::FrameOutput| {
        let mut o = o.clone();
        o.ms = Default::default();
        o
    };
    for method in [PlaneMethod::Ransac, PlaneMethod::Mhm] {
        let mut cfg = PerceiveConfig::default().for_field();
        cfg.soil.method = method;
        let mut one = GpuFramePipeline::new(ctx.clone(), &calib, &Default::default(), cfg.clone(), 0).unwrap();
        let want: Vec<_> = (0..frames.len())
            .map(|i| untimed(one.run(&frames[i].depth, &mask(i)).unwrap()))
            .collect();
        let mut three =
            GpuFramePipeline::with_frames_in_flight(ctx.clone(), &calib, &Default::default(), cfg, 0, 3).unwrap();
        let (s0, r0) = (ctx.submissions(), ctx.readbacks());
        let mut got = Vec::new();
        let small = asparagus_vision::frame::DepthFrame::new(4, 4, vec![1000; 16]).unwrap();
        for i in 0..frames.len() {
            if i == 4 {
                let e = three.submit(&small, &BoxMask::None).unwrap_err().to_string();
                assert!(e.contains("4x4"), "{e}");
            }
            three.submit(&frames[i].depth, &mask(i)).unwrap();
            if three.in_flight() == 3 {
                let e = three.submit(&frames[0].depth, &BoxMask::None).unwrap_err().to_string();
                assert!(e.contains("3 GPU frames are in flight"), "{e}");
                got.push(untimed(three.collect().unwrap().unwrap()));
            }
        }
        while let Some(o) = three.collect().unwrap() {
            got.push(untimed(o));
        }
        assert_eq!(three.in_flight(), 0);
        assert_eq!(got.len(), want.len(), "{method:?}");
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert_eq!(g, w, "{method:?}, frame {i}");
        }
        assert!(
            want.iter().any(|o| !o.spears.is_empty()),
            "{method:?}: the frames see spears"
        );
        let frames = frames.len() as u64;
        assert_eq!(ctx.submissions() - s0, frames, "{method:?}: one submission per frame");
        assert_eq!(ctx.readbacks() - r0, frames, "{method:?}: one readback per frame");
        assert!(GpuFramePipeline::with_frames_in_flight(
            ctx.clone(),
            &calib,
            &Default::default(),
            Default::default(),
            0,
            5
        )
        .is_err());
    }
}

#[test]
fn bad_frames_are_errors_and_the_next_frame_still_runs() {
    let ctx = gpu();
    let simu = Simulator::new(Profile::parse("field-nz").unwrap(), TofConfig::default(), 3, 2).unwrap();
    let calib = sim::kinect_v2();
    let mut pipe = GpuFramePipeline::new(ctx, &calib, &Default::default(), Default::default(), 64).unwrap();
    let small = asparagus_vision::frame::DepthFrame::new(4, 4, vec![1000; 16]).unwrap();
    let e = pipe.run(&small, &BoxMask::None).unwrap_err().to_string();
    assert!(e.contains("4x4") && e.contains("512x424"), "{e}");
    let short = vec![glam::Vec2::ZERO; 10];
    let frame = simu.frame(0);
    let e = pipe
        .run(
            &frame.depth,
            &BoxMask::Boxes {
                boxes: &[],
                rgb_of: &short,
                margin: 4.0,
                shift: [0.0; 3],
            },
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("mask table has 10 pixels"), "{e}");
    let empty = asparagus_vision::frame::DepthFrame::new(512, 424, vec![0; 512 * 424]).unwrap();
    let out = pipe.run(&empty, &BoxMask::None).unwrap();
    assert!(
        out.plane.is_none() && out.spears.is_empty() && out.residual == 0,
        "{out:?}"
    );
    let out = pipe.run(&frame.depth, &BoxMask::None).unwrap();
    assert!(out.plane.is_some(), "{out:?}");
    // More clusters than the readback holds: an error naming both numbers.
    let mut tiny = GpuFramePipeline::new(gpu(), &calib, &Default::default(), Default::default(), 2).unwrap();
    let e = tiny.run(&frame.depth, &BoxMask::None).unwrap_err().to_string();
    assert!(e.contains("clusters in one frame") && e.contains("at most 2"), "{e}");
    // An MHM sample grid over one dispatch row is refused at construction.
    let mut mhm = PerceiveConfig::default();
    mhm.soil.method = PlaneMethod::Mhm;
    let huge = asparagus_vision::calib::CameraCalibration {
        width: 4097,
        height: 4096,
        ..calib.clone()
    };
    mhm.soil.mhm.alpha = 1;
    mhm.soil.mhm.beta = 1;
    let e = GpuFramePipeline::new(gpu(), &huge, &Default::default(), mhm, 8)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("sample grid") && e.contains("alpha or beta"), "{e}");
}

/// A GPU fault at frame k (the device destroyed under the engine, as a lost
/// device): the frames before it give the GPU run's spears exactly, frame k is
/// dropped and counted, the engine reports the CPU backend and the fault, and
/// the frames after it give the CPU run's spears exactly (which agree with
/// the GPU run's as the twins do).
#[test]
fn a_gpu_fault_drops_its_frame_and_the_engine_goes_on_on_the_cpu() {
    use asparagus_vision::io::source::FrameSource;
    use asparagus_vision::{Backend, Error};
    const FRAMES: usize = 8;
    const K: usize = 4;
    let run = |backend: Backend, fault: Option<&Arc<GpuContext>>| {
        let (mut engine, mut source, spears) = common::sim_engine(backend, 3, FRAMES);
        let mut out = Vec::new();
        for k in 0..FRAMES {
            let f = source.next_frame().unwrap().unwrap();
            if k == K {
                if let Some(ctx) = fault {
                    ctx.device.destroy();
                }
            }
            let mask = BoxMask::Labels {
                labels: f.labels.as_deref().unwrap(),
                spears: &spears,
            };
            let count = f.encoder_counts.unwrap().rem_euclid(1 << 24) as u32;
            let r = engine.frame(f.depth.timestamp, &f.depth, count, mask);
            out.push(r.map(|()| engine.last_output().spears.clone()));
        }
        (out, engine.stats.clone(), engine.perceiver())
    };
    let (gpu_run, gpu_stats, _) = run(Backend::Gpu(gpu()), None);
    let (cpu_run, ..) = run(Backend::Cpu, None);
    let ctx = gpu();
    let (faulted, stats, perceiver) = run(Backend::Gpu(ctx.clone()), Some(&ctx));
    assert_eq!(gpu_stats.dropped, 0);
    assert_eq!(stats.dropped, 1, "frame {K} dropped and counted");
    let (at, why) = stats.gpu_fault.clone().expect("the fault is reported");
    assert_eq!(at, K as u64, "{why}");
    eprintln!("the fault: {why}");
    assert_eq!(
        perceiver, "the whole frame on the CPU",
        "the backend is reported as changed"
    );
    let mut spears = 0;
    for k in 0..FRAMES {
        let want_gpu = gpu_run[k].as_ref().unwrap();
        match (&faulted[k], k) {
            (Err(e), K) => assert!(matches!(e, Error::Gpu(_)), "frame {K}: {e}"),
            (Ok(s), k) if k < K => assert_eq!(s, want_gpu, "frame {k}: as the run without the fault"),
            (Ok(s), k) if k > K => {
                assert_eq!(s, cpu_run[k].as_ref().unwrap(), "frame {k}: as the CPU run");
                assert!(unmatched(s, want_gpu, 1e-3) <= 1, "frame {k}: the twins disagree");
                spears += s.len();
            }
            (r, k) => panic!("frame {k}: {:?}", r.as_ref().map(|s| s.len())),
        }
    }
    assert!(spears > 0, "the frames after the fault see spears");
}
