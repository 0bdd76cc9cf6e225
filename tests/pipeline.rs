//! The CPU frame pipeline (`perceive::cpu::FramePipeline`, allocation-free) gives
//! exactly what the stage-by-stage reference (`perceive::staged::observe` after the
//! mask) gives: the same plane, the same spears bit for bit, on simulated
//! field frames with range noise and flying pixels, for each kind of mask.

use std::collections::HashSet;

use asparagus_vision::frame::OrganisedCloud;
use asparagus_vision::mask::truth_label_mask;
use asparagus_vision::mask::BoxMask;
use asparagus_vision::perceive::cpu::FramePipeline;
use asparagus_vision::perceive::staged::observe;
use asparagus_vision::perceive::PerceiveConfig;
use asparagus_vision::sim::{self, Profile, Simulator, TofConfig};
use asparagus_vision::soil::PlaneMethod;
use asparagus_vision::{Backend, CloudStage};

fn reference(
    cfg: &PerceiveConfig,
    cloud: &OrganisedCloud,
    mask: &BoxMask,
) -> (Option<[f64; 4]>, Vec<asparagus_vision::spear::SpearObservation>) {
    let mut masked = cloud.clone();
    match mask {
        BoxMask::None => {}
        BoxMask::Labels { labels, spears } => truth_label_mask(labels, spears, &mut masked),
        BoxMask::Boxes {
            boxes, rgb_of, margin, ..
        } => {
            let params = asparagus_vision::layout::MaskWarpParams {
                n_pixels: cloud.points.len() as u32,
                n_boxes: boxes.len() as u32,
                margin: *margin,
                _pad: 0,
            };
            asparagus_vision::cpu::mask_warp::mask_warp(&params, rgb_of, boxes, &cloud.points, &mut masked.points)
                .unwrap();
        }
    }
    observe(cfg, &Backend::Cpu, cloud, &masked).unwrap()
}

#[test]
fn frame_pipeline_equals_the_stage_by_stage_reference() {
    let simu = Simulator::new(Profile::parse("field-nz").unwrap(), TofConfig::default(), 3, 12).unwrap();
    let calib = sim::kinect_v2();
    let rgb_of = asparagus_vision::cpu::mask_warp::rgb_table(&simu.homography, calib.width, calib.height).unwrap();
    let mut det = asparagus_vision::detect::sim::SimDetector::new("perfect").unwrap();
    let spears: HashSet<u16> = simu.spear_labels();
    // MHM reads the organised cloud, RANSAC its valid columns alone (the
    // cloud is then not written): each on each kind of mask in turn.
    for (no_cp_filter, method) in [
        (false, PlaneMethod::Ransac),
        (true, PlaneMethod::Ransac),
        (false, PlaneMethod::Mhm),
    ] {
        let mut cfg = PerceiveConfig {
            no_cp_filter,
            ..Default::default()
        };
        cfg.soil.method = method;
        let mut pipe = FramePipeline::new(&calib, &Default::default(), cfg.clone()).unwrap();
        let mut stage = CloudStage::new(&Backend::Cpu, &calib, &Default::default()).unwrap();
        let (mut total, mut frames_with_spears) = (0, 0);
        for k in 0..12 {
            let frame = simu.frame(k * 7);
            let cloud = stage.run(&frame.depth).unwrap();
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
            ];
            for (m, mask) in masks.iter().enumerate() {
                let want = reference(&cfg, &cloud, mask);
                let got = pipe.run(&frame.depth, mask).unwrap();
                assert_eq!(got.plane, want.0, "frame {k} mask {m}: plane");
                assert_eq!(got.spears, want.1, "frame {k} mask {m}: spears");
                if m == 2 {
                    total += got.spears.len();
                    frames_with_spears += !got.spears.is_empty() as usize;
                }
            }
        }
        // The comparison means something: spears were found through the box mask.
        assert!(
            total >= 12 && frames_with_spears >= 8,
            "{total} spears in {frames_with_spears} frames"
        );
    }
}

#[test]
fn bad_frames_are_errors_and_the_next_frame_still_runs() {
    let simu = Simulator::new(Profile::parse("field-nz").unwrap(), TofConfig::default(), 3, 2).unwrap();
    let calib = sim::kinect_v2();
    let mut pipe = FramePipeline::new(&calib, &Default::default(), Default::default()).unwrap();
    let frame = simu.frame(0);
    // A frame of another size.
    let small = asparagus_vision::frame::DepthFrame::new(4, 4, vec![1000; 16]).unwrap();
    let e = pipe.run(&small, &BoxMask::None).unwrap_err().to_string();
    assert!(e.contains("4x4") && e.contains("512x424"), "{e}");
    // A depth → RGB table shorter than the frame.
    let short = vec![glam::Vec2::ZERO; 10];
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
    // A frame with no returns at all: no plane, no spears, no error.
    let empty = asparagus_vision::frame::DepthFrame::new(512, 424, vec![0; 512 * 424]).unwrap();
    let out = pipe.run(&empty, &BoxMask::None).unwrap();
    assert!(out.plane.is_none() && out.spears.is_empty());
    // The pipeline is unharmed.
    let out = pipe.run(&frame.depth, &BoxMask::None).unwrap();
    assert!(out.plane.is_some(), "{out:?}");
}

/// Boxes made ten frames (10 cm of travel) ago, shifted by where the
/// camera was then, find three in four of the spears the present frame's
/// boxes find; without the shift many more are lost. Lost either way:
/// spears that entered the view since, and spears whose old box differs
/// from the present one (a point takes the tag of the box it lay in then,
/// so such a spear can be cut where a neighbour's old box covered it). The
/// shift is the engine's formula (the mount's rotation transposed, times
/// the travel), checked against the simulator's posed cameras.
#[test]
fn boxes_of_an_earlier_pose_follow_the_odometry() {
    let simu = Simulator::new(Profile::parse("field-nz").unwrap(), TofConfig::default(), 4, 200).unwrap();
    let calib = sim::kinect_v2();
    let rgb_of = asparagus_vision::cpu::mask_warp::rgb_table(&simu.homography, calib.width, calib.height).unwrap();
    let mut det = asparagus_vision::detect::sim::SimDetector::new("perfect").unwrap();
    let cfg = PerceiveConfig::default().for_field();
    let mut pipe = FramePipeline::new(&calib, &Default::default(), cfg).unwrap();
    let tilt = simu.profile.tilt_deg;
    let (mut found_now, mut found_shifted, mut found_stale) = (0, 0, 0);
    for k in (20..200).step_by(30) {
        let (then, now) = (simu.frame(k - 10), simu.frame(k));
        let (c0, c1) = (simu.depth_camera(k - 10), simu.depth_camera(k));
        let posed = c1.world_from_cam.transpose() * (c1.position - c0.position);
        let dx = simu.robot_x(k) - simu.robot_x(k - 10);
        let shift = asparagus_vision::engine::camera_shift(tilt, dx);
        let formula = glam::DVec3::new(shift[0] as f64, shift[1] as f64, shift[2] as f64);
        assert!((posed - formula).length() < 1e-6, "{posed} / {formula}");
        assert!(dx > 0.05, "the robot moved {dx} m");
        let old = asparagus_vision::detect::sim::detector_boxes(&mut det, &then, 4, 0.5).unwrap();
        let cur = asparagus_vision::detect::sim::detector_boxes(&mut det, &now, 4, 0.5).unwrap();
        let mut run = |boxes: &[glam::Vec4], shift: [f32; 3]| {
            let mask = BoxMask::Boxes {
                boxes,
                rgb_of: &rgb_of,
                margin: 4.0,
                shift,
            };
            pipe.run(&now.depth, &mask).unwrap().spears.clone()
        };
        let reference = run(&cur, [0.0; 3]);
        let near = |s: &[asparagus_vision::spear::SpearObservation]| {
            reference
                .iter()
                .filter(|r| {
                    s.iter()
                        .any(|m| (0..3).map(|i| (m.base[i] - r.base[i]).powi(2)).sum::<f64>().sqrt() < 0.01)
                })
                .count()
        };
        found_now += reference.len();
        found_shifted += near(&run(&old, shift));
        found_stale += near(&run(&old, [0.0; 3]));
    }
    eprintln!("present boxes find {found_now}; shifted old boxes {found_shifted}; unshifted {found_stale}");
    assert!(found_now >= 10, "{found_now} spears");
    assert!(
        found_shifted * 4 >= found_now * 3 && (found_shifted - found_stale) * 10 >= found_now,
        "present boxes find {found_now}; shifted old boxes {found_shifted}; unshifted {found_stale}"
    );
}
