//! `eval harvest`: the thesis' field trial of AHR-2 (section 5.4.2, Table
//! 5.4) on simulated `field-nz` rows, the engine end to end on the CPU
//! backend against the rails' kinematic model; Table 5.4's three
//! perspectives per ground speed. `docs/experiments.md` says how the trial
//! and its ground truth are read.

pub mod odometry;
pub mod score;
pub mod table_5_4;

use serde::Serialize;

use odometry::OdometryLog;
pub use score::{Block, Lost, Unmatched};
use score::{Sighting, TruthSpear};

use crate::engine::{Engine, EngineConfig, Mount};
use crate::error::{Error, Result};
use crate::eval::skipped::Skipped;
use crate::mask::BoxMask;
use crate::sim::miscalibration::{Miscalibration, WheelEncoder};
use crate::sim::vehicle::SimVehicle;
use crate::sim::{Profile, Simulator};
use crate::track::arm::SimRails;
use crate::track::ground_speed::{GroundSpeed, SpeedControl};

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
    /// Top speeds of runs under ground-speed regulation
    /// ([`crate::track::ground_speed`]): the engine commands the speed and
    /// the simulated vehicle follows within `[ground_speed] accel`. They
    /// run on the first constant speed's rows (compared on the same spears).
    pub adaptive: Vec<f64>,
}

/// One speed's figures.
#[derive(Clone, Debug, Serialize)]
pub struct SpeedResult {
    /// The constant ground speed, or the top speed under regulation, m/s.
    pub speed: f64,
    /// "constant" or "adaptive".
    pub control: &'static str,
    /// Mean ground speed while the arm's home crossed the sections, m/s.
    pub mean_speed: f64,
    /// Eligible spears harvested per hour the arm's home spent in the sections.
    pub harvested_per_hour: f64,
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
    /// Eligible spears not harvested, by the stage that lost them.
    pub lost_eligible: Lost,
    /// Per section: the rig's calibration error and what was left of its
    /// tilt and height error once the engine tracked the soil plane.
    pub calibration: Vec<SectionCalibration>,
}

/// One section's rig error.
#[derive(Clone, Debug, Serialize)]
pub struct SectionCalibration {
    pub drawn: Miscalibration,
    /// The engine's tracked tilt and height at the section's end minus the truth.
    pub tracked_tilt_error_deg: f64,
    pub tracked_height_error_m: f64,
    /// Planes the tracker refused (outside its gate).
    pub planes_refused: u64,
    /// The engine's slip correction ŝ at the section's end, and the
    /// encoder's mean over-read of the run ((1 + slip)(1 + λ's error) − 1,
    /// from the odometry log).
    pub slip_estimate: f64,
    pub odometry_over_read: f64,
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
    if (e.speeds.is_empty() && e.adaptive.is_empty()) || e.sections == 0 || !(e.fps > 0.0) || !(e.section_length > 0.0)
    {
        return Err(Error::Config(
            "eval harvest needs speeds, at least one section, a positive fps and section length".into(),
        ));
    }
    if e.sections > 1000 || e.speeds.len() + e.adaptive.len() > 100 {
        return Err(Error::Config(
            "eval harvest takes at most 1000 sections and 100 speeds".into(),
        ));
    }
    // (speed, regulated, rows): the regulated runs take the first speed's rows.
    let runs: Vec<(f64, bool, usize)> = (e.speeds.iter().enumerate().map(|(si, &v)| (v, false, si)))
        .chain(e.adaptive.iter().map(|&v| (v, true, 0)))
        .collect();
    let total = runs.len() * e.sections;
    let mut out = Vec::new();
    for (ri, &(speed, adaptive, si)) in runs.iter().enumerate() {
        if !(speed > 0.0 && speed < 3.0) {
            return Err(Error::Config(format!("speed {speed} m/s is outside (0, 3)")));
        }
        let mut blocks = [Block::default(), Block::default(), Block::default()];
        let (mut errs, mut dets, mut spears, mut eligible) = (Vec::new(), Vec::new(), 0, 0);
        let (mut frames, mut dropped, mut targets, mut grips) = (0, 0, 0, 0);
        let mut undetected = Undetected::default();
        let mut lost = Lost::default();
        let (mut unmatched, mut skipped) = (Unmatched::default(), Skipped::default());
        let mut seconds = 0.0;
        let mut calibration = Vec::new();
        for s in 0..e.sections {
            let r = section(e, cfg, speed, adaptive, section_seed(e.seed, si, s))?;
            for (b, o) in blocks.iter_mut().zip(&r.blocks) {
                b.add(o);
            }
            undetected.pair += r.undetected.pair;
            undetected.hidden += r.undetected.hidden;
            undetected.malformed += r.undetected.malformed;
            undetected.other += r.undetected.other;
            unmatched.add(&r.unmatched);
            lost.add(&r.lost);
            skipped.merge(&r.skipped);
            errs.extend(r.base_errors);
            dets.extend(r.detections);
            spears += r.spears;
            eligible += r.eligible;
            frames += r.frames;
            dropped += r.dropped;
            targets += r.targets;
            grips += r.grips;
            seconds += r.seconds;
            calibration.push(r.calibration);
            progress(ri * e.sections + s + 1, total);
        }
        errs.sort_by(f64::total_cmp);
        let [a, t, h] = blocks;
        let h = h.finish();
        let metres = e.sections as f64 * e.section_length;
        out.push(SpeedResult {
            speed,
            control: if adaptive { "adaptive" } else { "constant" },
            mean_speed: metres / seconds,
            harvested_per_hour: h.tp as f64 / seconds * 3600.0,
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
            harvested_per_m: h.tp as f64 / metres,
            undetected_eligible: undetected,
            lost_eligible: lost,
            calibration,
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
    lost: Lost,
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
    /// Seconds the arm's home took from the section's start to its end.
    seconds: f64,
    calibration: SectionCalibration,
}

fn section(e: &HarvestEval, cfg: &EngineConfig, speed: f64, adaptive: bool, seed: u64) -> Result<SectionResult> {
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
    let tof = profile.tof();
    let mut sim = Simulator::new(profile, tof, seed, frames)?;
    let (start_x, counts_per_metre) = (sim.profile.start_x, sim.profile.counts_per_metre);
    // What the engine is told of the rig is off by the run's calibration
    // error; the encoder slips (`sim::miscalibration`). The configured
    // camera_ahead is what the engine is told: the true one is off by the
    // hand-eye error.
    let mis = Miscalibration::draw(&sim.profile.miscalibration, seed);
    let mut encoder = WheelEncoder::new(&sim.profile.miscalibration, &mis, seed);
    let mut odometry = OdometryLog::default();
    let mut mount = Mount::of(&sim.profile);
    mount.height += mis.height;
    mount.tilt_deg += mis.tilt_deg;
    let modulus = 1u32 << 24;
    let rails = SimRails::new(cfg.arm.rails.clone());
    let mut cfg = cfg.clone();
    // Under regulation the vehicle starts at the top speed and follows the engine.
    let mut vehicle = None;
    let mut last_frame = frames;
    if adaptive {
        cfg.ground_speed.control = SpeedControl::Adaptive;
        cfg.ground_speed.max_speed = speed;
        cfg.ground_speed.validate()?;
        vehicle = Some(SimVehicle::new(start_x, speed, cfg.ground_speed.accel, speed));
        last_frame = (x_end / cfg.ground_speed.min_speed * e.fps).ceil() as usize + 1;
    }
    let mut engine = Engine::new(
        cfg.clone(),
        crate::backend::Backend::Cpu,
        crate::sim::kinect_v2(),
        mount,
        1.0 / counts_per_metre,
        modulus,
        rails,
    )?;
    engine.keep_history(true); // the entries and grips are matched against the truth
    let spear_labels = sim.spear_labels();
    let mut detector = match e.detector.as_str() {
        "truth" => None,
        other => Some(crate::detect::sim::SimDetector::new(other)?),
    };
    let cam = sim.depth_camera(0);
    let rgb_of = crate::cpu::mask_warp::rgb_table(&mis.homography(&sim.homography), cam.calib.width, cam.calib.height)?;
    let mut skipped = Skipped::default();
    // When the arm's home crosses the section's start and end.
    let (mut t_a, mut t_b) = (None, None);
    let mut last_k = 0;
    for k in 0..last_frame {
        if let Some(v) = &vehicle {
            if v.x > x_end {
                break;
            }
            sim.drive(k, v.x)?;
        }
        last_k = k;
        let t = k as f64 / e.fps;
        let robot_x = sim.robot_x(k);
        let home = robot_x - cfg.arm.camera_ahead;
        if home >= a && t_a.is_none() {
            t_a = Some(t);
        }
        if home >= b && t_b.is_none() {
            t_b = Some(t);
        }
        let counts = (encoder.advance(robot_x, 1.0 / e.fps) * counts_per_metre).round() as i64;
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
        // Where the engine put the camera this frame (its slip-corrected odometry).
        odometry.push(t, robot_x, engine.robot_x);
        let t_tick = t + 0.5 / e.fps;
        engine.tick_arm(t_tick, &mut |r: &mut SimRails, t| r.now = t)?;
        if let Some(v) = vehicle.as_mut() {
            if let Some(c) = engine.ground_speed_command(t_tick) {
                v.command(c)?;
            }
            v.advance(1.0 / e.fps);
        }
    }
    let seconds = match (t_a, t_b) {
        (Some(ta), Some(tb)) if tb > ta => tb - ta,
        _ => {
            return Err(Error::Config(format!(
                "eval harvest: the arm did not cross the section {a:.1}-{b:.1} m within {last_frame} frames"
            )))
        }
    };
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
    // Into the truth's frame: a base point by the mean odometry error of
    // the frames that had it in view (as the engine's mount puts it), else
    // by that of the frame that saw it in the middle of the view (`ahead`
    // of the camera); a grip by that of its frame and by the hand-eye error.
    let ahead = sim.profile.camera_height / sim.profile.tilt_deg.to_radians().tan();
    let (seen_by, range) = (engine.mount(), cfg.register.rate_range);
    let to_truth = |b: [f64; 3]| {
        let seen = |x_hat: f64| crate::engine::in_view(&cam.calib, seen_by.tilt_deg, seen_by.height, x_hat, range)(b);
        let e = odometry.mean_error_where(seen);
        b[0] - e.unwrap_or_else(|| odometry.error_at_engine_x(b[0] - ahead))
    };
    let confirmed: Vec<_> = engine.all_entries().filter(|e| e.confirmed).collect();
    let sightings: Vec<Sighting> = confirmed
        .iter()
        .map(|e| Sighting {
            base: [to_truth(e.base), e.base[1]],
            harvestable: e.harvestable,
        })
        .collect();
    let grips: Vec<[f64; 2]> = engine
        .arm
        .grips
        .iter()
        .map(|g| {
            [
                g.jaws[0] - odometry.error_at_time(g.t) - mis.hand_eye[0],
                g.jaws[1] - mis.hand_eye[1],
            ]
        })
        .collect();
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
        lost: tally.lost.clone(),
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
        seconds,
        calibration: SectionCalibration {
            drawn: mis,
            tracked_tilt_error_deg: engine.mount().tilt_deg - sim.profile.tilt_deg,
            tracked_height_error_m: engine.mount().height - sim.profile.camera_height,
            planes_refused: engine.mount_estimate().refused,
            slip_estimate: engine.slip_estimate().slip,
            odometry_over_read: encoder.distance / (sim.robot_x(last_k) - start_x) - 1.0,
        },
    })
}

/// Recall and precision against speed, one panel per perspective, ours
/// (lines with markers) and the thesis' Table 5.4 (crosses); y from 0 to 1.
pub fn plot(results: &[SpeedResult], path: &std::path::Path) -> Result<()> {
    use super::plot::{write_panels, Marker, Panel, Series};
    // Constant speeds as lines; regulated runs as points at their mean speed.
    let ours = |f: &dyn Fn(&SpeedResult) -> &Block, recall: bool, adaptive: bool| Series {
        label: format!(
            "{}{}",
            if adaptive { "ADAPTIVE " } else { "" },
            if recall { "RECALL" } else { "PRECISION" }
        ),
        color: match (adaptive, recall) {
            (false, true) => [200, 40, 40],
            (false, false) => [40, 40, 200],
            (true, true) => [230, 130, 0],
            (true, false) => [0, 150, 150],
        },
        dashed: !recall,
        marker: Marker::Square,
        no_line: adaptive,
        points: results
            .iter()
            .filter(|r| (r.control == "adaptive") == adaptive)
            .map(|r| {
                let x = if adaptive { r.mean_speed } else { r.speed };
                (x, if recall { f(r).recall } else { f(r).precision })
            })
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
            series: [
                ours(f, true, false),
                ours(f, false, false),
                ours(f, true, true),
                ours(f, false, true),
                thesis(t, true),
                thesis(t, false),
            ]
            .into_iter()
            .filter(|s| !s.points.is_empty())
            .collect(),
        })
        .collect();
    write_panels(path, &panels)
}

/// The figures the plot draws, ours and the thesis', one row per
/// perspective, run and source (`speed_m_s`: the constant speed, or the
/// top speed of a regulated run).
pub fn csv(results: &[SpeedResult]) -> String {
    let mut s = String::from(
        "perspective,speed_m_s,control,mean_speed_m_s,harvested_per_hour,source,entries,tp,fp,fn,unmatched,precision,recall\n",
    );
    let picks: [fn(&SpeedResult) -> &Block; 3] = [|r| &r.all_detections, |r| &r.targets_only, |r| &r.harvests];
    for ((name, t), f) in table_5_4::PERSPECTIVES.iter().zip(picks) {
        for r in results {
            let b = f(r);
            s += &format!(
                "{name},{},{},{:.4},{:.1},ours,{},{},{},{},{},{:.4},{:.4}\n",
                r.speed,
                r.control,
                r.mean_speed,
                r.harvested_per_hour,
                b.entries,
                b.tp,
                b.fp,
                b.fn_,
                b.unmatched,
                b.precision,
                b.recall
            );
        }
        for row in t {
            s += &format!(
                "{name},{},constant,{},,thesis,{},,,,,{:.3},{:.3}\n",
                row.0, row.0, row.1, row.2, row.3
            );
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
            control: "constant",
            mean_speed: 0.5,
            harvested_per_hour: 3600.0,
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
            lost_eligible: Lost::default(),
            calibration: Vec::new(),
        };
        let csv = csv(&[r]);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 1 + 3 * (1 + 3));
        assert_eq!(
            lines[1],
            "All Detections,0.5,constant,0.5000,3600.0,ours,11,8,2,1,0,0.8000,0.8889"
        );
        assert!(lines.contains(&"Harvests,0.5,constant,0.5000,3600.0,ours,4,2,0,2,0,1.0000,0.5000"));
        assert!(lines.contains(&"Targets Only,0.3,constant,0.3,,thesis,96,,,,,0.745,0.972"));
        assert!(lines.contains(&"Harvests,0.7,constant,0.7,,thesis,86,,,,,0.905,0.226"));
        assert_eq!(table_5_4::at(&table_5_4::HARVESTS, 0.5).map(|t| t.2), Some(0.957));
        assert!(table_5_4::at(&table_5_4::HARVESTS, 0.4).is_none());
    }
}
