//! Strips of one spear: two detections of one frame whose bases lie closer
//! than two spears' axes can stand are one spear whose pixels two
//! overlapping boxes split between them (a pixel in several boxes goes to
//! the box whose centre is nearest in x, `cpu::mask_warp::tag`), each strip
//! its own cluster and model. Without this, the register's rule that
//! detections seen apart in one frame are two spears keeps the two strips'
//! entries apart for good (`eval harvest`'s duplicate entries).

use crate::spear::SpearObservation;

/// One frame's detection as the test sees it: its base in the world frame,
/// its z-height above the soil and its cluster's point count.
#[derive(Clone, Copy, Debug)]
pub struct Strip {
    pub base: [f64; 3],
    pub z_height: f64,
    pub points: usize,
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

/// For each of `dets`, the detection it joins (`Some(j)`: it is the lower
/// of a pair whose bases lie closer than `min_apart`; the taller one, `j`,
/// stands for both), else `None`. Pairs are taken nearest first and each
/// detection joins at most one pair. `min_apart` 0 joins none.
pub fn strips(dets: &[Strip], min_apart: f64) -> Vec<Option<usize>> {
    let mut pairs = Vec::new();
    for (i, a) in dets.iter().enumerate() {
        for (j, b) in dets.iter().enumerate().skip(i + 1) {
            let d = dist(a.base, b.base);
            if d < min_apart {
                pairs.push((d, i, j));
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    let mut out = vec![None; dets.len()];
    let mut used = vec![false; dets.len()];
    for (_, i, j) in pairs {
        if used[i] || used[j] {
            continue;
        }
        used[i] = true;
        used[j] = true;
        // The lower strip joins the taller (ties: the later joins the earlier).
        if dets[j].z_height > dets[i].z_height {
            out[i] = Some(j);
        } else {
            out[j] = Some(i);
        }
    }
    out
}

/// The base of a joined pair: the mean of the two strips' bases weighted by
/// their point counts (each strip's centroids sit off the axis on its own
/// side).
pub fn joined_base(a: &Strip, b: &Strip) -> [f64; 3] {
    let (wa, wb) = (a.points.max(1) as f64, b.points.max(1) as f64);
    std::array::from_fn(|i| (a.base[i] * wa + b.base[i] * wb) / (wa + wb))
}

/// One frame's models and their world bases with each pair of strips
/// joined ([`strips`]): the taller model, at [`joined_base`]; `joined`
/// counts the detections joined to another.
pub fn join_strips(
    spears: &[SpearObservation],
    mut bases: Vec<[f64; 3]>,
    min_apart: f64,
    joined: &mut u64,
) -> (Vec<SpearObservation>, Vec<[f64; 3]>) {
    let cut: Vec<Strip> = bases
        .iter()
        .zip(spears)
        .map(|(&base, m)| Strip {
            base,
            z_height: m.z_height,
            points: m.n_points,
        })
        .collect();
    let joins = strips(&cut, min_apart);
    for (i, j) in joins.iter().enumerate() {
        if let Some(j) = *j {
            bases[j] = joined_base(&cut[i], &cut[j]);
        }
    }
    *joined += joins.iter().filter(|j| j.is_some()).count() as u64;
    let (spears, bases) = spears
        .iter()
        .zip(bases)
        .zip(&joins)
        .filter(|(_, j)| j.is_none())
        .map(|((m, b), _)| (*m, b))
        .unzip();
    (spears, bases)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(x: f64, y: f64, z_height: f64, points: usize) -> Strip {
        Strip {
            base: [x, y, 0.0],
            z_height,
            points,
        }
    }

    #[test]
    fn two_strips_closer_than_min_apart_are_one_spear() {
        let dets = [
            s(1.0, 0.0, 0.30, 100),   // a spear's left strip
            s(1.014, 0.0, 0.29, 300), // its right strip, 14 mm away
            s(1.0, 0.1, 0.2, 50),     // a spear of its own
            s(1.0, 0.1151, 0.25, 50), // 15.1 mm from it: a neighbour
            s(2.0, 0.0, 0.2, 10),     // alone
        ];
        assert_eq!(strips(&dets, 0.015), vec![None, Some(0), None, None, None]);
        assert_eq!(strips(&dets, 0.0), vec![None; 5]);
        // 16 mm: the neighbours are one spear, the taller one stands for both.
        assert_eq!(strips(&dets, 0.016), vec![None, Some(0), Some(3), None, None]);
        let b = joined_base(&dets[0], &dets[1]);
        assert!((b[0] - 1.0105).abs() < 1e-12 && b[1] == 0.0, "{b:?}");
        assert!(strips(&[], 0.015).is_empty());
        // At exactly min_apart apart they stay two.
        let d = dist(dets[2].base, dets[3].base);
        assert_eq!(strips(&dets[2..4], d), vec![None, None]);
        assert_eq!(strips(&dets[2..4], d * (1.0 + 1e-12)), vec![Some(1), None]);
    }

    #[test]
    fn a_detection_joins_one_pair_the_nearest() {
        // Three in a line 10 mm apart: the nearest pair (b, c) joins; a stays.
        let dets = [s(0.0, 0.0, 0.2, 10), s(0.0101, 0.0, 0.2, 10), s(0.02, 0.0, 0.1, 10)];
        assert_eq!(strips(&dets, 0.015), vec![None, None, Some(1)]);
    }
}
