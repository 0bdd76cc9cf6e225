//! `eval cp-filter`: the thesis' dowel experiment (section 3.5.4, Table 3.2)
//! on the `dowel-grid` profile, base points and all points before and after
//! the CP filter. `docs/experiments.md` says how H_λ and the "four nearest
//! neighbours" are read.

use serde::Serialize;

use crate::backend::Backend;
use crate::cloud::CloudStage;
use crate::error::Result;
use crate::eval::skipped::Skipped;
use crate::sim::{Profile, Simulator, TofConfig};
use crate::spear::{cp_filter, spear_model, CpFilterConfig, SpearModelConfig};

/// One row of the table.
#[derive(Clone, Debug, Serialize)]
pub struct CpFilterRow {
    /// `base points` (one per frame) or `all points`.
    pub gathered: &'static str,
    /// `unfiltered` or `filtered`.
    pub points: &'static str,
    pub positions: usize,
    pub frames_per_position: usize,
    /// µ̄(σ(H)), mm.
    pub spread_mm: f64,
    /// µ̄(R), mm.
    pub neighbour_distance_mm: f64,
    /// σ̄(µ(R)), mm.
    pub neighbour_sigma_mm: f64,
    /// Mean |µ(H) − true axis|, mm.
    pub truth_error_mm: f64,
}

/// The rows, and the frames left out of them.
#[derive(Clone, Debug, Serialize)]
pub struct CpFilterEval {
    pub rows: Vec<CpFilterRow>,
    /// Frames (numbered position x frames + frame) that gave no plane, no
    /// cluster or no spear model: they add nothing to the rows.
    pub skipped: Skipped,
}

/// Run the experiment: the unfiltered and filtered rows.
pub fn run(
    frames: usize,
    seed: u64,
    tof: &TofConfig,
    cp: &CpFilterConfig,
    model: &SpearModelConfig,
    soil: &crate::soil::SoilConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<CpFilterEval> {
    if frames == 0 {
        return Err(crate::Error::Config(
            "eval cp-filter needs at least one frame per position".into(),
        ));
    }
    let cluster_cfg = crate::cluster::ClusterConfig {
        tolerance: 0.02,
        min_size: 15,
        max_size: 100_000,
    };
    // Crop to the plate around the grid (bed frame from the camera's foot), as
    // the thesis cropped its scenes; remove a soil band of 3 cm above the plate
    // (the range noise at 1.3 m is over a centimetre) and everything below it.
    let crop = crate::cloud::CropBox::from_mount(0.9, 45.0, [0.35, -0.3, -0.1], [1.45, 0.3, 0.4]);
    let cloud_cfg = crate::cloud::CloudConfig {
        crop: Some(crop),
        ..Default::default()
    };
    let mut soil = soil.clone();
    soil.band_above = soil.band_above.max(0.03);
    // Everything below the band is plate noise, not dowel.
    soil.band_below = 1.0;
    let soil = &soil;
    let mut stage = CloudStage::new(&Backend::Cpu, &crate::sim::kinect_v2(), &cloud_cfg)?;
    // Per position: gathered (x, y) — base points and all points, each before
    // and after the filter — and the true axis.
    let mut sets: [Vec<Vec<(f64, f64)>>; 4] = Default::default();
    let model_cfg = model;
    let mut axes = Vec::new();
    let mut skipped = Skipped::default();
    for pos in 0..45 {
        progress(pos, 45);
        let sim = Simulator::new(
            Profile::parse(&format!("dowel-grid:pos={pos}"))?,
            tof.clone(),
            seed + pos as u64,
            frames,
        )?;
        let cam = sim.depth_camera(0);
        let dowel = &sim.scene.spears[0];
        axes.push((dowel.base.x, dowel.base.y));
        let mut h: [Vec<(f64, f64)>; 4] = Default::default();
        for k in 0..frames {
            let frame_no = (pos * frames + k) as u64;
            let cloud = stage.run(&sim.depth_frame(k))?;
            let Some(plane) = crate::soil::fit_plane(&Backend::Cpu, soil.method, soil, &cloud)?.plane else {
                skipped.add(frame_no, "no soil plane");
                continue;
            };
            let (rest, _) = crate::soil::remove_plane_cpu(plane, soil.band_below, soil.band_above, &cloud.points);
            let clusters = crate::cluster::extract(&Backend::Cpu, &cluster_cfg, &rest)?;
            let Some(c) = clusters.first() else {
                skipped.add(frame_no, "no cluster");
                continue;
            };
            let kept = cp_filter(cp, plane, &rest, c);
            for (s, idx) in [(0, c.as_slice()), (1, kept.as_slice())] {
                match spear_model(model_cfg, plane, &rest, idx, 0) {
                    Some(m) => {
                        let w = cam.to_world(glam::DVec3::from_array(m.base));
                        h[s].push((w.x, w.y));
                    }
                    None => skipped.add(
                        frame_no,
                        ["no spear model (unfiltered)", "no spear model (filtered)"][s],
                    ),
                }
                for &i in idx {
                    let p = rest[i as usize];
                    let w = cam.to_world(glam::DVec3::new(p.x as f64, p.y as f64, p.z as f64));
                    h[2 + s].push((w.x, w.y));
                }
            }
        }
        for (set, hs) in sets.iter_mut().zip(h) {
            set.push(hs);
        }
    }
    let mut rows = Vec::new();
    for (s, gathered, name) in [
        (0, "base points", "unfiltered"),
        (1, "base points", "filtered"),
        (2, "all points", "unfiltered"),
        (3, "all points", "filtered"),
    ] {
        if sets[s].iter().any(|h| h.is_empty()) {
            return Err(crate::Error::Frame(format!(
                "eval cp-filter: a dowel position gave no {gathered} ({name}) in {frames} frames"
            )));
        }
        let means: Vec<(f64, f64)> = sets[s]
            .iter()
            .map(|h| {
                let n = h.len().max(1) as f64;
                (
                    h.iter().map(|p| p.0).sum::<f64>() / n,
                    h.iter().map(|p| p.1).sum::<f64>() / n,
                )
            })
            .collect();
        let d = |a: (f64, f64), b: (f64, f64)| ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
        let spread = sets[s]
            .iter()
            .zip(&means)
            .map(|(h, &m)| h.iter().map(|&p| d(p, m)).sum::<f64>() / h.len().max(1) as f64)
            .sum::<f64>()
            / means.len() as f64;
        let (mut mu_r, mut sd_r) = (0.0, 0.0);
        for (i, &m) in means.iter().enumerate() {
            let four: Vec<f64> = grid_neighbours(i).map(|j| d(m, means[j])).collect();
            let mean = four.iter().sum::<f64>() / four.len() as f64;
            mu_r += mean;
            sd_r += (four.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / four.len() as f64).sqrt();
        }
        let n = means.len() as f64;
        let truth = means.iter().zip(&axes).map(|(&m, &a)| d(m, a)).sum::<f64>() / n;
        rows.push(CpFilterRow {
            gathered,
            points: name,
            positions: means.len(),
            frames_per_position: frames,
            spread_mm: spread * 1e3,
            neighbour_distance_mm: mu_r / n * 1e3,
            neighbour_sigma_mm: sd_r / n * 1e3,
            truth_error_mm: truth * 1e3,
        });
    }
    Ok(CpFilterEval { rows, skipped })
}

/// Grid neighbours (up, down, left, right) of position `i` of the 9 x 5
/// grid (row-major, 5 across), as the profile numbers them.
fn grid_neighbours(i: usize) -> impl Iterator<Item = usize> {
    let (r, c) = ((i / 5) as i64, (i % 5) as i64);
    [(-1, 0), (1, 0), (0, -1), (0, 1)]
        .into_iter()
        .map(move |(dr, dc)| (r + dr, c + dc))
        .filter(|&(r, c)| (0..9).contains(&r) && (0..5).contains(&c))
        .map(|(r, c)| (r * 5 + c) as usize)
}

#[cfg(test)]
mod tests {
    use super::grid_neighbours;

    #[test]
    fn grid_neighbours_are_the_adjacent_positions() {
        assert_eq!(grid_neighbours(0).collect::<Vec<_>>(), vec![5, 1]);
        assert_eq!(grid_neighbours(7).collect::<Vec<_>>(), vec![2, 12, 6, 8]);
        assert_eq!(grid_neighbours(44).collect::<Vec<_>>(), vec![39, 43]);
        // 4 corners x 2 + 20 border x 3 + 21 interior x 4 neighbours.
        assert_eq!(
            (0..45).map(|i| grid_neighbours(i).count()).sum::<usize>(),
            4 * 2 + 20 * 3 + 21 * 4
        );
    }
}
