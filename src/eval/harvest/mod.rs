//! `eval harvest`: the thesis' field trial of AHR-2 (section 5.4.2, Table
//! 5.4) on simulated `field-nz` rows, the engine end to end on the CPU
//! backend against the rails' kinematic model; Table 5.4's three
//! perspectives per ground speed. `docs/experiments.md` says how the trial
//! and its ground truth are read.

pub mod score;
pub mod table_5_4;

use std::collections::HashSet;

use serde::Serialize;

pub use score::{Block, Unmatched};
use score::{Sighting, TruthSpear};

use crate::engine::{Engine, EngineConfig, Mount};
use crate::error::{Error, Result};
use crate::eval::skipped::Skipped;
use crate::mask::BoxMask;
use crate::sim::scene::ObjectClass;
use crate::sim::{Profile, Simulator, TofConfig};
use crate::track::arm::SimRails;

/// What to run.
#[derive(Clone, Debug)]
pub struct HarvestEval {
    pub speeds: Vec<f64>,
    pub sections: usize,
    pub section_length: f64,
    /// Metres before each section cleared of spears (the thesis' protocol);
    /// `None`: the rails' workspace length along the row (the arm's reach).
    pub cleared: Option<f64>,
    /// More `field-nz` profile overrides (`key=value,…`; empty for none).
    pub row: String,
    /// Camera frame rate, frames/s.
    pub fps: f64,
    pub seed: u64,
    /// `thesis` or `perfect` (the simulated detector's boxes in RGB, warped
    /// through the homography), or `truth` (the truth's spear boxes in depth space).
    pub detector: String,
    /// C_t for the simulated detector's boxes.
    pub confidence: f32,
}

/// One speed's figures.
#[derive(Clone, Debug, Serialize)]
pub struct SpeedResult {
    pub speed: f64,
    pub spears: usize,
    pub eligible: usize,
    pub all_detections: Block,
    pub targets_only: Block,
    pub harvests: Block,
    /// Median distance (x, y) of matched entries' base points from the truth, mm.
    pub base_error_median_mm: f64,
    /// Mean detections per matched entry.
    pub frames_per_spear: f64,
    pub frames: u64,
    /// Frames the engine dropped (counted in `frames`), and why.
    pub dropped_frames: u64,
    pub skipped: Skipped,
    pub targets: u64,
    pub grips: usize,
    /// Entries and grips with no spear of their own (in the blocks' `fp`).
    pub unmatched: Unmatched,
    /// Eligible spears harvested per metre of test section (throughput).
    pub harvested_per_m: f64,
    /// Eligible spears never detected (Targets Only FN), by what the truth
    /// says of them: planted in a close pair (CE2), hidden behind another
    /// (CE1), malformed (CE3), or none of these.
    pub undetected_eligible: Undetected,
}

/// Why eligible spears went undetected, as far as the truth can say.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Undetected {
    pub pair: usize,
    pub hidden: usize,
    pub malformed: usize,
    pub other: usize,
}

/// Run every speed; `progress(done, total)` after each section.
pub fn run(e: &HarvestEval, cfg: &EngineConfig, mut progress: impl FnMut(usize, usize)) -> Result<Vec<SpeedResult>> {
    if e.speeds.is_empty() || e.sections == 0 || !(e.fps > 0.0) || !(e.section_length > 0.0) {
        return Err(Error::Config(
            "eval harvest needs speeds, at least one section, a positive fps and section length".into(),
        ));
    }
    if e.sections > 1000 || e.speeds.len() > 100 {
        return Err(Error::Config(
            "eval harvest takes at most 1000 sections and 100 speeds".into(),
        ));
    }
    let total = e.speeds.len() * e.sections;
    let mut out = Vec::new();
    for (si, &speed) in e.speeds.iter().enumerate() {
        if !(speed > 0.0 && speed < 3.0) {
            return Err(Error::Config(format!("speed {speed} m/s is outside (0, 3)")));
        }
        let mut blocks = [Block::default(), Block::default(), Block::default()];
        let (mut errs, mut dets, mut spears, mut eligible) = (Vec::new(), Vec::new(), 0, 0);
        let (mut frames, mut dropped, mut targets, mut grips) = (0, 0, 0, 0);
        let mut undetected = Undetected::default();
        let (mut unmatched, mut skipped) = (Unmatched::default(), Skipped::default());
        for s in 0..e.sections {
            let r = section(e, cfg, speed, section_seed(e.seed, si, s))?;
            for (b, o) in blocks.iter_mut().zip(&r.blocks) {
                b.add(o);
            }
            undetected.pair += r.undetected.pair;
            undetected.hidden += r.undetected.hidden;
            undetected.malformed += r.undetected.malformed;
            undetected.other += r.undetected.other;
            unmatched.add(&r.unmatched);
            skipped.merge(&r.skipped);
            errs.extend(r.base_errors);
            dets.extend(r.detections);
            spears += r.spears;
            eligible += r.eligible;
            frames += r.frames;
            dropped += r.dropped;
            targets += r.targets;
            grips += r.grips;
            progress(si * e.sections + s + 1, total);
        }
        errs.sort_by(f64::total_cmp);
        let [a, t, h] = blocks;
        let h = h.finish();
        out.push(SpeedResult {
            speed,
            spears,
            eligible,
            all_detections: a.finish(),
            targets_only: t.finish(),
            harvests: h.clone(),
            base_error_median_mm: errs.get(errs.len() / 2).copied().unwrap_or(f64::NAN),
            frames_per_spear: dets.iter().sum::<f64>() / dets.len().max(1) as f64,
            frames,
            dropped_frames: dropped,
            skipped,
            targets,
            grips,
            unmatched,
            harvested_per_m: h.tp as f64 / (e.sections as f64 * e.section_length),
            undetected_eligible: undetected,
        });
    }
    Ok(out)
}

/// The row of section `s` at the `si`-th speed: no two seeds share a row
/// (for up to 1000 sections and 100 speeds), so that seeds chosen for
/// tuning and seeds held out are different rows.
fn section_seed(seed: u64, si: usize, s: usize) -> u64 {
    seed.wrapping_mul(100_000).wrapping_add(1000 * si as u64 + s as u64)
}

struct SectionResult {
    blocks: [Block; 3],
    undetected: Undetected,
    unmatched: Unmatched,
    skipped: Skipped,
    base_errors: Vec<f64>,
    detections: Vec<f64>,
    spears: usize,
    eligible: usize,
    frames: u64,
    dropped: u64,
    targets: u64,
    grips: usize,
}

fn section(e: &HarvestEval, cfg: &EngineConfig, speed: f64, seed: u64) -> Result<SectionResult> {
    let run_up = 3.0;
    let (a, b) = (run_up, run_up + e.section_length);
    // Run until the arm's home has passed the section's end.
    let x_end = b + cfg.arm.camera_ahead + 0.5;
    let frames = (x_end / speed * e.fps).ceil() as usize + 1;
    let ws = &cfg.arm.rails.workspace;
    let cleared = e.cleared.unwrap_or(ws.max[0] - ws.min[0]).max(0.0);
    let extra = if e.row.is_empty() {
        String::new()
    } else {
        format!(",{}", e.row)
    };
    let profile = Profile::parse(&format!(
        "field-nz:speed={speed},fps={},length={},clear_from={},clear_to={a}{extra}",
        e.fps,
        x_end + 4.0,
        a - cleared,
    ))?;
    let sim = Simulator::new(profile, TofConfig::default(), seed, frames)?;
    let p = &sim.profile;
    let mount = Mount::of(p);
    let modulus = 1u32 << 24;
    let rails = SimRails::new(cfg.arm.rails.clone());
    let mut engine = Engine::new(
        cfg.clone(),
        crate::backend::Backend::Cpu,
        crate::sim::kinect_v2(),
        mount,
        1.0 / p.counts_per_metre,
        modulus,
        rails,
    )?;
    engine.keep_history(true); // the entries and grips are matched against the truth
    let spear_labels: HashSet<u16> = sim
        .scene
        .objects
        .iter()
        .filter(|o| o.class == ObjectClass::Spear)
        .map(|o| o.label)
        .collect();
    let mut detector = match e.detector.as_str() {
        "truth" => None,
        other => Some(crate::detect::sim::SimDetector::new(other)?),
    };
    let cam = sim.depth_camera(0);
    let rgb_of = crate::cpu::mask_warp::rgb_table(&sim.homography, cam.calib.width, cam.calib.height)?;
    let mut skipped = Skipped::default();
    for k in 0..frames {
        let t = k as f64 / e.fps;
        let counts = ((sim.robot_x(k) - p.start_x) * p.counts_per_metre).round() as i64;
        let count = counts.rem_euclid(modulus as i64) as u32;
        // A dropped frame is counted by the engine; the run goes on.
        match detector.as_mut() {
            None => {
                let (depth, labels) = sim.depth_frame_labelled(k);
                let mask = BoxMask::Labels {
                    labels: &labels,
                    spears: &spear_labels,
                };
                if let Err(err) = engine.frame(t, &depth, count, mask) {
                    skipped.add(k as u64, &err.to_string());
                }
            }
            Some(d) => {
                let frame = sim.frame(k);
                let boxes = crate::detect::sim::detector_boxes(d, &frame, seed, e.confidence)?;
                let mask = BoxMask::Boxes {
                    boxes: &boxes,
                    rgb_of: &rgb_of,
                    margin: 4.0,
                    shift: [0.0; 3],
                };
                if let Err(err) = engine.frame(t, &frame.depth, count, mask) {
                    skipped.add(k as u64, &err.to_string());
                }
            }
        }
        engine.tick_arm(t + 0.5 / e.fps, &mut |r: &mut SimRails, t| r.now = t)?;
    }
    // The truth: every spear of the row (entries and grips near the ends
    // may be a neighbour's); the section's are counted.
    let h_t = cfg.register.h_t;
    let truth: Vec<TruthSpear> = sim
        .scene
        .spears
        .iter()
        .map(|s| TruthSpear {
            base: [s.base.x, s.base.y],
            eligible: s.z_height >= h_t,
        })
        .collect();
    let confirmed: Vec<_> = engine.all_entries().filter(|e| e.confirmed).collect();
    let sightings: Vec<Sighting> = confirmed
        .iter()
        .map(|e| Sighting {
            base: [e.base[0], e.base[1]],
            harvestable: e.harvestable,
        })
        .collect();
    let grips: Vec<[f64; 2]> = engine.arm.grips.iter().map(|g| g.jaws).collect();
    let tally = score::score(&truth, &sightings, &grips, a, b);
    let mut undetected = Undetected::default();
    let in_section: Vec<usize> = (0..truth.len())
        .filter(|&i| (a..b).contains(&truth[i].base[0]))
        .collect();
    let mut detections = Vec::new();
    for &ti in &in_section {
        match tally.matched[ti] {
            Some(ei) => detections.push(confirmed[ei].points.len() as f64),
            None if truth[ti].eligible => {
                let f = &sim.scene.spears[ti].flags;
                match (f.pair, f.hidden, f.malformed) {
                    (true, _, _) => undetected.pair += 1,
                    (_, true, _) => undetected.hidden += 1,
                    (_, _, true) => undetected.malformed += 1,
                    _ => undetected.other += 1,
                }
            }
            None => {}
        }
    }
    Ok(SectionResult {
        blocks: tally.blocks,
        undetected,
        unmatched: tally.unmatched,
        skipped,
        base_errors: tally.base_errors.iter().map(|d| d * 1e3).collect(),
        detections,
        spears: in_section.len(),
        eligible: in_section.iter().filter(|&&i| truth[i].eligible).count(),
        frames: engine.stats.frames,
        dropped: engine.stats.dropped,
        targets: engine.arm.targets,
        grips: engine.arm.grips.len(),
    })
}

/// Recall and precision against speed, one panel per perspective, ours
/// (lines with markers) and the thesis' Table 5.4 (crosses); y from 0 to 1.
pub fn plot(results: &[SpeedResult], path: &std::path::Path) -> Result<()> {
    use super::plot::{write_panels, Marker, Panel, Series};
    let ours = |f: &dyn Fn(&SpeedResult) -> &Block, recall: bool| Series {
        label: if recall { "RECALL" } else { "PRECISION" }.into(),
        color: if recall { [200, 40, 40] } else { [40, 40, 200] },
        dashed: !recall,
        marker: Marker::Square,
        no_line: false,
        points: results
            .iter()
            .map(|r| (r.speed, if recall { f(r).recall } else { f(r).precision }))
            .collect(),
    };
    let thesis = |t: &[table_5_4::Row; 3], recall: bool| Series {
        label: if recall { "THESIS RECALL" } else { "THESIS PRECISION" }.into(),
        color: if recall { [230, 140, 140] } else { [130, 130, 230] },
        dashed: false,
        marker: Marker::Cross,
        no_line: true,
        points: t.iter().map(|r| (r.0, if recall { r.3 } else { r.2 })).collect(),
    };
    let picks: [&dyn Fn(&SpeedResult) -> &Block; 3] = [&|r| &r.all_detections, &|r| &r.targets_only, &|r| &r.harvests];
    let panels: Vec<Panel> = table_5_4::PERSPECTIVES
        .iter()
        .zip(picks)
        .map(|((name, t), f)| Panel {
            title: name.to_uppercase(),
            x_label: "SPEED M/S".into(),
            y_label: "RATIO".into(),
            y_max: Some(1.0),
            series: vec![ours(f, true), ours(f, false), thesis(t, true), thesis(t, false)],
        })
        .collect();
    write_panels(path, &panels)
}

/// The figures the plot draws, ours and the thesis', one row per
/// perspective, speed and source.
pub fn csv(results: &[SpeedResult]) -> String {
    let mut s = String::from("perspective,speed_m_s,source,entries,tp,fp,fn,unmatched,precision,recall\n");
    let picks: [fn(&SpeedResult) -> &Block; 3] = [|r| &r.all_detections, |r| &r.targets_only, |r| &r.harvests];
    for ((name, t), f) in table_5_4::PERSPECTIVES.iter().zip(picks) {
        for r in results {
            let b = f(r);
            s += &format!(
                "{name},{},ours,{},{},{},{},{},{:.4},{:.4}\n",
                r.speed, b.entries, b.tp, b.fp, b.fn_, b.unmatched, b.precision, b.recall
            );
        }
        for row in t {
            s += &format!("{name},{},thesis,{},,,,,{:.3},{:.3}\n", row.0, row.1, row.2, row.3);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_csv_holds_ours_and_the_thesis() {
        let b = |tp, fp, fn_| {
            Block {
                tp,
                fp,
                fn_,
                ..Default::default()
            }
            .finish()
        };
        let r = SpeedResult {
            speed: 0.5,
            spears: 10,
            eligible: 4,
            all_detections: b(8, 2, 1),
            targets_only: b(3, 1, 0),
            harvests: b(2, 0, 2),
            base_error_median_mm: 3.0,
            frames_per_spear: 10.0,
            frames: 100,
            dropped_frames: 0,
            skipped: Skipped::default(),
            targets: 3,
            grips: 2,
            unmatched: Unmatched::default(),
            harvested_per_m: 0.2,
            undetected_eligible: Undetected::default(),
        };
        let csv = csv(&[r]);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 1 + 3 * (1 + 3));
        assert_eq!(lines[1], "All Detections,0.5,ours,11,8,2,1,0,0.8000,0.8889");
        assert!(lines.contains(&"Harvests,0.5,ours,4,2,0,2,0,1.0000,0.5000"));
        assert!(lines.contains(&"Targets Only,0.3,thesis,96,,,,,0.745,0.972"));
        assert!(lines.contains(&"Harvests,0.7,thesis,86,,,,,0.905,0.226"));
        assert_eq!(table_5_4::at(&table_5_4::HARVESTS, 0.5).map(|t| t.2), Some(0.957));
        assert!(table_5_4::at(&table_5_4::HARVESTS, 0.4).is_none());
    }
}
