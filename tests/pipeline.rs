//! The CPU frame pipeline (`pipeline::FramePipeline`, allocation-free) gives
//! exactly what the stage-by-stage reference (`spear::observe` after the
//! mask) gives: the same plane, the same spears bit for bit, on simulated
//! field frames with range noise and flying pixels, for each kind of mask.

use std::collections::HashSet;

use asparagus_vision::engine::truth_label_mask;
use asparagus_vision::frame::OrganisedCloud;
use asparagus_vision::pipeline::{Backend, BoxMask, CloudStage, FramePipeline};
use asparagus_vision::sim::{self, Profile, Simulator, TofConfig};
use asparagus_vision::spear::{observe, SpearPipelineConfig};

fn reference(
    cfg: &SpearPipelineConfig,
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
    for no_cp_filter in [false, true] {
        let cfg = SpearPipelineConfig {
            no_cp_filter,
            ..Default::default()
        };
        let mut pipe = FramePipeline::new(&calib, &Default::default(), cfg.clone()).unwrap();
        let mut stage = CloudStage::new(&Backend::Cpu, &calib, &Default::default()).unwrap();
        let (mut total, mut frames_with_spears) = (0, 0);
        for k in 0..12 {
            let frame = simu.frame(k * 7);
            let cloud = stage.run(&frame.depth).unwrap();
            let boxes = asparagus_vision::engine::detector_boxes(&mut det, &frame, 3, 0.5).unwrap();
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
