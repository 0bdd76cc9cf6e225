//! Fragments at a spear's foot: a low detection whose base lies within d_T
//! of a taller detection of the same frame is a piece of that spear (its
//! foot tagged to a neighbour's box, a clod or soil crumb against it), not
//! a spear of its own. Without this, the register's rule that detections
//! seen apart in one frame are two spears gives every such piece an entry
//! of its own, which is then confirmed frame after frame (`eval harvest`'s
//! duplicate and phantom entries).

/// One frame's detection as the test sees it: its base in the world frame
/// and its z-height above the soil.
#[derive(Clone, Copy, Debug)]
pub struct Footprint {
    pub base: [f64; 3],
    pub z_height: f64,
}

/// Which of `dets` are fragments: those whose base lies within `d_t` of a
/// detection at least 1 / `ratio` times as tall. `ratio` 0 finds none.
pub fn fragments(dets: &[Footprint], d_t: f64, ratio: f64) -> Vec<bool> {
    dets.iter()
        .map(|a| {
            ratio > 0.0
                && a.z_height.is_finite()
                && dets.iter().any(|b| {
                    let d = (0..3).map(|i| (a.base[i] - b.base[i]).powi(2)).sum::<f64>().sqrt();
                    d <= d_t && a.z_height < ratio * b.z_height
                })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(x: f64, y: f64, z_height: f64) -> Footprint {
        Footprint {
            base: [x, y, 0.0],
            z_height,
        }
    }

    #[test]
    fn a_low_piece_at_a_tall_spears_foot_is_a_fragment() {
        let dets = [
            f(1.0, 0.0, 0.30),     // a spear
            f(1.02, 0.0, 0.05),    // a piece at its foot, 20 mm away
            f(1.0, 0.03, 0.149),   // 30 mm away, under half as tall: a piece
            f(1.0, -0.0301, 0.05), // just over d_T away: a spear of its own
            f(1.01, 0.01, 0.15),   // exactly half as tall: a spear of its own
            f(2.0, 0.0, 0.05),     // alone
        ];
        assert_eq!(
            fragments(&dets, 0.03, 0.5),
            vec![false, true, true, false, false, false]
        );
        assert_eq!(fragments(&dets, 0.03, 0.0), vec![false; 6]);
        // Two of the same height are not each other's fragments.
        assert_eq!(
            fragments(&[f(0.0, 0.0, 0.1), f(0.01, 0.0, 0.1)], 0.03, 0.5),
            vec![false, false]
        );
        assert!(fragments(&[], 0.03, 0.5).is_empty());
    }
}
