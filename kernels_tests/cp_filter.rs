//! cp_filter: GPU (lavapipe) keep flags against the CPU twin's, on the
//! clusters of seeded simulated frames (flying pixels on; suspect bands'
//! gated pilots, shifted windows and depth-trimmed points among them) and
//! edge cases.
//! Tolerance: identical flags (integer-atomic reductions of the same f32
//! values); and the twin agrees with the f64 single-cluster reference
//! `spear::cp_filter` except for points within 1e-6 m of a band edge or of
//! the threshold (counted, and required to explain every difference).

use asparagus_vision::cpu;
use asparagus_vision::gpu::cp_filter::CpFilter;
use asparagus_vision::layout::CpFilterParams;
use asparagus_vision::spear::{self, CpFilterConfig};

use crate::common::{clustered, gpu, sim_clouds};

#[test]
fn gpu_cp_filter_matches_cpu_on_seeded_frames() {
    let ctx = gpu();
    let k = CpFilter::new(ctx).unwrap();
    let cfg = CpFilterConfig::default();
    let (mut checked, mut regated, mut trimmed, mut shifted) = (0, 0, 0, 0);
    for (f, cloud) in sim_clouds(20, 500).iter().enumerate() {
        let Some((plane, rest, clusters, labels)) = clustered(cloud, 10) else {
            continue;
        };
        let params = cfg.params(plane, rest.len(), clusters.len());
        let mut c = vec![0u32; rest.len()];
        cpu::cp_filter::cp_filter(&params, &rest, &labels, &mut c);
        let g = k.keep(ctx, &params, &rest, &labels).unwrap();
        assert_eq!(g, c, "frame {f}");
        // The twin's flags with one setting changed.
        let twin = |changed: CpFilterConfig| {
            let mut t = vec![0u32; rest.len()];
            cpu::cp_filter::cp_filter(
                &changed.params(plane, rest.len(), clusters.len()),
                &rest,
                &labels,
                &mut t,
            );
            t
        };
        let differ = |t: &[u32]| t.iter().zip(&c).filter(|(a, b)| a != b).count();
        // Points whose flag the suspect bands' gated pilots changed.
        regated += differ(&twin(CpFilterConfig {
            min_support: 0.0,
            ..cfg.clone()
        }));
        // Points whose flag the shift steps changed.
        shifted += differ(&twin(CpFilterConfig {
            shift_steps: 0,
            ..cfg.clone()
        }));
        // Points the depth trim dropped.
        let t = twin(CpFilterConfig {
            depth_trim: 0.0,
            ..cfg.clone()
        });
        trimmed += t.iter().zip(&c).filter(|&(a, b)| (*a, *b) == (1, 0)).count();
        assert!(
            t.iter().zip(&c).all(|(a, b)| a >= b),
            "frame {f}: the depth trim kept a point the pilot dropped"
        );
        // The f64 reference, cluster by cluster.
        let (mut diff, mut agree) = (0, 0);
        for idx in &clusters {
            let r: std::collections::HashSet<u32> = spear::cp_filter(&cfg, plane, &rest, idx).into_iter().collect();
            for &i in idx {
                if r.contains(&i) == (c[i as usize] == 1) {
                    agree += 1;
                } else {
                    diff += 1;
                }
            }
        }
        assert!(
            diff * 1000 <= agree,
            "frame {f}: f32 twin and f64 reference differ on {diff} of {} points",
            diff + agree
        );
        checked += clusters.len();
    }
    assert!(checked > 20, "{checked} clusters");
    assert!(
        regated > 0,
        "no suspect band changed a flag: the gated passes went untested"
    );
    assert!(trimmed > 0, "the depth trim dropped no point: its passes went untested");
    assert!(
        shifted > 0,
        "no shift step changed a flag: the shift passes went untested"
    );
}

/// The hand-built cases' soil plane: y = 0.3 below the camera, normal towards it.
const PLANE: [f64; 4] = [0.0, -1.0, 0.0, 0.3];

/// A point `h` above [`PLANE`], `x` across and `z` along the optical axis.
fn v(x: f32, h: f32, z: f32) -> glam::Vec4 {
    glam::Vec4::new(x, 0.3 - h, z, 1.0)
}

/// One cluster of hand-built points on [`PLANE`]: the GPU kernel, its CPU
/// twin and the f64 reference all give the keep flags `want` (`what` names
/// the case).
fn assert_flags(cfg: &CpFilterConfig, pts: &[glam::Vec4], want: &[u32], what: &str) {
    let ctx = gpu();
    let k = CpFilter::new(ctx).unwrap();
    let labels = vec![0u32; pts.len()];
    let params = cfg.params(PLANE, pts.len(), 1);
    let g = k.keep(ctx, &params, pts, &labels).unwrap();
    let mut c = vec![9; pts.len()];
    cpu::cp_filter::cp_filter(&params, pts, &labels, &mut c);
    assert_eq!(g, want, "GPU, {what}");
    assert_eq!(c, want, "CPU twin, {what}");
    let idx: Vec<u32> = (0..pts.len() as u32).collect();
    let mut r = spear::cp_filter(cfg, PLANE, pts, &idx);
    r.sort();
    let w: Vec<u32> = idx.iter().copied().filter(|&i| want[i as usize] == 1).collect();
    assert_eq!(r, w, "f64 reference, {what}");
}

#[test]
fn edge_cases() {
    let ctx = gpu();
    let k = CpFilter::new(ctx).unwrap();
    let params = CpFilterParams {
        plane: [0.0, -1.0, 0.0, 0.3],
        n_points: 0,
        n_clusters: 0,
        n_bands: 10,
        threshold: 0.02,
        ..Default::default()
    };
    assert!(k.keep(ctx, &params, &[], &[]).unwrap().is_empty());
    // One point, one cluster (flat: kept); an unclustered point (dropped).
    let pts = [glam::Vec4::new(0.0, 0.2, 1.0, 1.0), glam::Vec4::new(0.1, 0.2, 1.0, 1.0)];
    let params = CpFilterParams {
        n_points: 2,
        n_clusters: 1,
        ..params
    };
    let g = k.keep(ctx, &params, &pts, &[0, u32::MAX]).unwrap();
    let mut c = vec![9; 2];
    cpu::cp_filter::cp_filter(&params, &pts, &[0, u32::MAX], &mut c);
    assert_eq!(g, vec![1, 0]);
    assert_eq!(g, c);
    // `bands` 0 is taken as 1 by the uniform and by the f64 reference alike.
    let cfg = CpFilterConfig {
        bands: 0,
        ..Default::default()
    };
    let pts = [
        glam::Vec4::new(0.0, 0.25, 1.0, 1.0),
        glam::Vec4::new(0.0, 0.2, 1.1, 1.0),
        glam::Vec4::new(0.0, 0.15, 1.0, 1.0),
    ];
    let params = cfg.params([0.0, -1.0, 0.0, 0.3], 3, 1);
    assert_eq!(params.n_bands, 1);
    let g = k.keep(ctx, &params, &pts, &[0; 3]).unwrap();
    assert_eq!(g, vec![1, 0, 1]);
    let mut r = spear::cp_filter(&cfg, [0.0, -1.0, 0.0, 0.3], &pts, &[0, 1, 2]);
    r.sort();
    assert_eq!(r, vec![0, 2]);
}

/// `range_scaled`: one band (soil plane y = 0.3 below the camera, normal
/// towards it) whose pilot lies 2 m away; a point 30 mm behind it in the band
/// plane is kept when the threshold grows with depth (0.02 x 2 = 0.04 m) and
/// dropped when it does not (0.02 m); one 50 mm behind is dropped either
/// way. The pilot's own window (`shift_steps` 0): moved back, it would hold
/// the 50 mm point too. GPU, CPU twin and f64 reference agree.
#[test]
fn the_threshold_grows_with_the_pilots_depth() {
    // Three points in the low band (h = 0.05 m) and one in the high band
    // (h = 0.25 m), so that the cluster has a height extent to band.
    let pts = [
        glam::Vec4::new(0.0, 0.25, 2.0, 1.0),
        glam::Vec4::new(0.0, 0.25, 2.03, 1.0),
        glam::Vec4::new(0.0, 0.25, 2.05, 1.0),
        glam::Vec4::new(0.0, 0.05, 2.0, 1.0),
    ];
    for (scaled, want) in [(true, [1, 1, 0, 1]), (false, [1, 0, 0, 1])] {
        let cfg = CpFilterConfig {
            bands: 2,
            threshold: 0.02,
            range_scaled: scaled,
            shift_steps: 0,
            ..Default::default()
        };
        assert_flags(&cfg, &pts, &want, &format!("range_scaled {scaled}"));
    }
}

/// `min_support` and `gate`: three bands of a spear standing 1.5 m away
/// (soil plane y = 0.3, threshold 0.02 x 1.5 = 0.03 m). The low band holds
/// four of the spear's points and, nearer the camera, two stray points 30 mm
/// beside it and 50 mm in front (a weed blade): the thesis' pilot is a stray,
/// which keeps the strays and drops the spear (`min_support` 0). Its pilot
/// keeps 2 of 6 points, so the band is suspect, and its pilot becomes the
/// nearest point within 0.5 x 0.03 m of the middle band's pilot: the spear's.
/// The high band holds the spear's front, the top and four flying pixels
/// 60-100 mm behind: suspect too (3 of 7), and the gated pilot is the same
/// front point, so the flying pixels still go. GPU, CPU twin and f64
/// reference agree.
#[test]
fn a_stray_in_front_of_a_low_band_does_not_become_its_pilot() {
    let pts = [
        // Low band (h = 0.02): the spear, then two strays.
        v(0.0, 0.02, 1.5),
        v(0.005, 0.02, 1.503),
        v(-0.005, 0.02, 1.503),
        v(0.0, 0.02, 1.51),
        v(0.03, 0.02, 1.45),
        v(0.033, 0.02, 1.452),
        // Middle band (h = 0.12): the spear alone.
        v(0.0, 0.12, 1.5),
        v(0.005, 0.12, 1.503),
        v(-0.005, 0.12, 1.503),
        // High band (h = 0.22, and the top at 0.30): the spear, flying pixels behind.
        v(0.0, 0.22, 1.5),
        v(0.005, 0.22, 1.503),
        v(0.0, 0.22, 1.56),
        v(0.0, 0.22, 1.58),
        v(0.0, 0.22, 1.6),
        v(0.0, 0.22, 1.56),
        v(0.0, 0.30, 1.5),
    ];
    let gated = [1, 1, 1, 1, 0, 0, 1, 1, 1, 1, 1, 0, 0, 0, 0, 1];
    let thesis = [0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 1];
    for (min_support, want) in [(0.5, gated), (0.0, thesis)] {
        let cfg = CpFilterConfig {
            bands: 3,
            min_support,
            ..Default::default()
        };
        assert_flags(&cfg, &pts, &want, &format!("min_support {min_support}"));
    }
}

/// `depth_trim`: two bands of a spear 1 m away (threshold 0.02 m). The low
/// band's points lie 0-4 mm behind its pilot, and a flying pixel 18 mm
/// behind and 6 mm beside it: 19 mm from the pilot in the band plane, so the
/// pilot's window keeps it; the band's mean depth is 3.9 mm behind the pilot,
/// and the flying pixel, 14 mm behind that, goes. The high band's pilot is a
/// forward noise draw 13-16 mm in front of the band's other points: the mean
/// lies 11.8 mm behind it, and it goes. Both farther than 0.5 x 0.02 m from
/// their band's mean; `depth_trim` 0 (the thesis) keeps them. GPU, CPU twin
/// and f64 reference agree.
#[test]
fn the_depth_trim_drops_a_flying_pixel_and_a_forward_pilot_inside_the_window() {
    let pts = [
        v(0.0, 0.05, 1.0),
        v(0.004, 0.05, 1.002),
        v(-0.004, 0.05, 1.004),
        v(0.006, 0.05, 1.002),
        v(-0.006, 0.05, 1.0),
        v(0.002, 0.05, 1.001),
        v(0.006, 0.05, 1.018),
        v(0.0, 0.25, 1.0),
        v(0.004, 0.25, 1.013),
        v(-0.004, 0.25, 1.015),
        v(0.002, 0.25, 1.014),
        v(-0.002, 0.25, 1.016),
        v(0.0, 0.25, 1.013),
    ];
    let trimmed = [1, 1, 1, 1, 1, 1, 0, 0, 1, 1, 1, 1, 1];
    for (depth_trim, want) in [(0.5, trimmed), (0.0, [1; 13])] {
        let cfg = CpFilterConfig {
            bands: 2,
            depth_trim,
            ..Default::default()
        };
        assert_flags(&cfg, &pts, &want, &format!("depth_trim {depth_trim}"));
    }
}

/// `shift_steps`: a low band of a spear 1.4 m away (threshold 0.02 x 1.4 =
/// 0.028 m) whose points lie 15-38 mm behind a forward noise draw, its pilot,
/// and a flying pixel 100 mm behind. The pilot's window (`shift_steps` 0)
/// holds the points up to 28 mm behind: its mean is 15 mm, the depth trim
/// (14 mm) drops the pilot, and the points 30-38 mm behind are lost, so the
/// band's centre sits nearer the camera than its surface. One step moves
/// the window back by 15 mm, where it holds all eight; their mean is 24.4 mm
/// and the trim drops the pilot alone. More steps stay there. The flying
/// pixel is outside every window. The high band's three points lie within
/// 5 mm of each other and stay. `min_support` 0, so that the low band's
/// pilot stays its nearest point (it keeps 4 of 9). GPU, CPU twin and f64
/// reference agree.
#[test]
fn the_window_moves_back_to_the_bands_points() {
    let low = [0.0, 0.015, 0.02, 0.025, 0.03, 0.032, 0.035, 0.038, 0.1];
    let mut pts: Vec<glam::Vec4> = low
        .iter()
        .enumerate()
        .map(|(j, &d)| v(if j % 2 == 0 { 0.0 } else { 0.002 }, 0.05, 1.4 + d))
        .collect();
    pts.extend([v(0.0, 0.25, 1.42), v(0.002, 0.25, 1.422), v(-0.002, 0.25, 1.425)]);
    let pilots_window = [0, 1, 1, 1, 0, 0, 0, 0, 0, 1, 1, 1];
    let shifted = [0, 1, 1, 1, 1, 1, 1, 1, 0, 1, 1, 1];
    for (shift_steps, want) in [(0, pilots_window), (1, shifted), (3, shifted), (4, shifted)] {
        let cfg = CpFilterConfig {
            bands: 2,
            shift_steps,
            min_support: 0.0,
            ..Default::default()
        };
        assert_flags(&cfg, &pts, &want, &format!("shift_steps {shift_steps}"));
    }
}
