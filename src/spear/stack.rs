//! Spears broken by an occluder, joined again. A leaf or a nearer spear
//! that hides a band of a spear splits its points into two clusters: the
//! part below the occluder gives a short model, the part above a fragment
//! (its lowest point above `max_base_height`), which the thesis' rule
//! drops (line ~8470). Section 6.2 (line ~8757) asks for clustering that
//! goes beyond spherical proximity; here a piece whose lowest point sits
//! just above a spear's top, and whose axis passes through that top,
//! continues that spear. Fragments left over are dropped as before.
//! `docs/experiments.md` ("Broken spears") has the measurements.

use glam::DVec3;

use super::{SpearModelConfig, SpearObservation};

/// Join every piece to the spear it continues ([`SpearModelConfig::stack_gap`],
/// `stack_offset`), lowest piece first, then drop the fragments left over.
/// Models keep their order; a joined one keeps its lower part's base,
/// bottom and cluster. Allocation-free.
pub fn stack_fragments(cfg: &SpearModelConfig, spears: &mut Vec<SpearObservation>) {
    if cfg.stack_gap > 0.0 {
        while let Some((a, b)) = next_joint(cfg, spears) {
            let piece = spears[b];
            join(&mut spears[a], &piece);
            spears.remove(b);
        }
    }
    spears.retain(|m| !cfg.is_fragment(m));
}

/// The piece with the lowest bottom that continues another model, and the
/// model whose top its axis passes closest: (that model, the piece).
fn next_joint(cfg: &SpearModelConfig, spears: &[SpearObservation]) -> Option<(usize, usize)> {
    let mut best: Option<((f64, f64), usize, usize)> = None;
    for (b, piece) in spears.iter().enumerate() {
        for (a, below) in spears.iter().enumerate() {
            if a == b {
                continue;
            }
            if let Some(off) = joint_offset(cfg, below, piece) {
                let key = (piece.bottom, off);
                if best.is_none_or(|(k, _, _)| key < k) {
                    best = Some((key, a, b));
                }
            }
        }
    }
    best.map(|(_, a, b)| (a, b))
}

/// How far `piece`'s axis passes `below`'s top, where the piece stands on
/// it: its lowest point between `stack_overlap` under that top and
/// `stack_gap` over it, above the lowest point below, its top higher.
/// `None` otherwise. For a fragment, the mean of that miss and the
/// distance between the two bases when the bases lie closer.
fn joint_offset(cfg: &SpearModelConfig, below: &SpearObservation, piece: &SpearObservation) -> Option<f64> {
    let gap = piece.bottom - below.z_height;
    if !(gap >= -(cfg.stack_overlap as f64)
        && gap <= cfg.stack_gap as f64
        && piece.z_height > below.z_height
        && piece.bottom > below.bottom
        && below.z_height > 0.0)
    {
        return None;
    }
    // The piece's axis runs from its base (height 0) to its top (its
    // z-height); its point at the height of the top below is level with it,
    // so their distance lies across the soil normal.
    let (base, top) = (DVec3::from_array(piece.base), DVec3::from_array(piece.top));
    let at = base + (top - base) * (below.z_height / piece.z_height);
    let across = (at - DVec3::from_array(below.top)).length();
    // The top below is its highest band's centroid, a short piece's
    // noisiest point; each base is a lean-prior fit's foot. A fragment's
    // axis is then also measured at the soil: the two lines' mean distance.
    let offset = if cfg.is_fragment(piece) {
        let feet = (base - DVec3::from_array(below.base)).length();
        across.min(0.5 * (across + feet))
    } else {
        across
    };
    (offset <= cfg.stack_offset as f64).then_some(offset)
}

/// `piece` on top of `m`: the top, z-height and upper widths are the
/// piece's, the length the straight line from `m`'s base to that top.
fn join(m: &mut SpearObservation, piece: &SpearObservation) {
    // Spears are straight: a hidden band, or two pieces side by side, adds
    // no length (the segment between two pieces' tops reads long).
    m.length = (DVec3::from_array(piece.top) - DVec3::from_array(m.base)).length();
    m.top = piece.top;
    m.z_height = piece.z_height;
    for &w in piece.widths.iter() {
        m.widths.push(w);
    }
    m.n_points += piece.n_points;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spear::Widths;

    /// A model of the part of a spear at x between heights `bottom` and
    /// `top_h` over the soil y = 0.3 (camera frame, up is −y), its axis
    /// leaning `lean` in x per metre of height.
    fn piece(x: f64, bottom: f64, top_h: f64, lean: f64, id: usize) -> SpearObservation {
        let at = |h: f64| [x + lean * h, 0.3 - h, 1.0];
        SpearObservation {
            base: at(0.0),
            top: at(top_h),
            length: top_h - bottom,
            z_height: top_h,
            widths: Widths::from_slice(&[0.01, 0.012]),
            n_points: 20,
            cluster_id: id,
            bottom,
        }
    }

    fn stacked(mut v: Vec<SpearObservation>) -> Vec<SpearObservation> {
        stack_fragments(&SpearModelConfig::default(), &mut v);
        v
    }

    /// A spear cut at 4-8 cm: one model from the ground to its true top,
    /// the lower part's base and cluster, both parts' points and widths.
    #[test]
    fn a_spear_cut_by_an_occluder_is_one_model() {
        let out = stacked(vec![piece(0.1, 0.08, 0.28, 0.0, 0), piece(0.1, 0.01, 0.04, 0.0, 1)]);
        assert_eq!(out.len(), 1, "{out:?}");
        let m = &out[0];
        assert_eq!((m.cluster_id, m.z_height, m.n_points, m.bottom), (1, 0.28, 40, 0.01));
        assert_eq!(m.base, [0.1, 0.3, 1.0]);
        assert!((m.top[1] - 0.02).abs() < 1e-12);
        // Base to top in a straight line (not the lower part's 3 cm plus
        // the 24 cm from its top to the piece's).
        assert!((m.length - 0.28).abs() < 1e-12, "{}", m.length);
        assert_eq!(m.widths.len(), 4);
    }

    /// Three pieces make one spear; a grounded piece that overlaps the top
    /// below it by up to `stack_overlap` (5 cm) joins too, one that starts
    /// lower than the spear below does not.
    #[test]
    fn pieces_stack_lowest_first() {
        let out = stacked(vec![
            piece(0.1, 0.2, 0.3, 0.0, 0),
            piece(0.1, 0.03, 0.15, 0.0, 1),
            piece(0.1, 0.0, 0.045, 0.0, 2),
        ]);
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!((out[0].cluster_id, out[0].z_height), (2, 0.3));
        // 5.1 cm under the top is too deep: two spears side by side; 4.9 cm joins.
        let out = stacked(vec![piece(0.1, 0.001, 0.2, 0.0, 0), piece(0.1, 0.0, 0.052, 0.0, 1)]);
        assert_eq!(out.len(), 2);
        let out = stacked(vec![piece(0.1, 0.001, 0.2, 0.0, 0), piece(0.1, 0.0, 0.05, 0.0, 1)]);
        assert_eq!(out.len(), 1);
        let out = stacked(vec![piece(0.1, 0.03, 0.2, 0.0, 0), piece(0.1, 0.0, 0.079, 0.0, 1)]);
        assert_eq!(out.len(), 1);
        // A whole spear whose foot is lower than a stub's is not the stub's
        // top: both stay, the spear with its own base.
        let out = stacked(vec![piece(0.1, 0.02, 0.06, 0.0, 0), piece(0.1, 0.015, 0.25, 0.0, 1)]);
        assert_eq!(out.len(), 2, "{out:?}");
        assert_eq!(out[1].z_height, 0.25);
        // Nor when both start level (at the soil band's edge, as grounded
        // neighbours do).
        let out = stacked(vec![piece(0.1, 0.015, 0.25, 0.0, 0), piece(0.1, 0.015, 0.04, 0.0, 1)]);
        assert_eq!(out.len(), 2, "{out:?}");
        // A piece that ends no higher than the top below continues nothing.
        let out = stacked(vec![piece(0.1, 0.035, 0.045, 0.0, 0), piece(0.1, 0.0, 0.045, 0.0, 1)]);
        assert_eq!(out.len(), 2);
    }

    /// The gap's bound: 8 cm joins, a little more does not (and the
    /// fragment is then dropped); with a gap of 0 nothing joins.
    #[test]
    fn the_gap_is_bounded() {
        let pair = |g: f64| vec![piece(0.1, 0.04 + g, 0.3, 0.0, 0), piece(0.1, 0.0, 0.04, 0.0, 1)];
        let out = stacked(pair(0.0799));
        assert_eq!((out.len(), out[0].z_height), (1, 0.3));
        let out = stacked(pair(0.0801));
        assert_eq!((out.len(), out[0].z_height), (1, 0.04), "the fragment dropped");
        let mut v = pair(0.02);
        let thesis = SpearModelConfig {
            stack_gap: 0.0,
            ..Default::default()
        };
        stack_fragments(&thesis, &mut v);
        assert_eq!((v.len(), v[0].z_height), (1, 0.04));
        for (gap, offset) in [(-0.01, 0.03), (1.01, 0.03), (0.08, -0.01), (0.08, 0.21)] {
            let bad = SpearModelConfig {
                stack_gap: gap,
                stack_offset: offset,
                ..Default::default()
            };
            assert!(bad.validate().is_err(), "{gap} {offset}");
        }
        assert!(thesis.validate().is_ok());
    }

    /// The axis must pass the top below within stack_offset: a piece 2.9 cm
    /// aside joins, 3.1 cm aside does not; a leaning piece is followed
    /// along its axis, not straight down from its lowest point.
    #[test]
    fn the_axis_must_pass_the_top_below() {
        let aside = |dx: f64| vec![piece(0.1 + dx, 0.08, 0.3, 0.0, 0), piece(0.1, 0.0, 0.05, 0.0, 1)];
        assert_eq!(stacked(aside(0.029))[0].z_height, 0.3);
        assert_eq!(stacked(aside(0.031)).len(), 1, "not joined: the fragment dropped");
        assert_eq!(stacked(aside(0.031))[0].z_height, 0.05);
        // Leaning 0.8 m per m: at 5 cm its axis is 4 cm over from its base.
        let lean = vec![piece(0.06, 0.08, 0.3, 0.8, 0), piece(0.1, 0.0, 0.05, 0.0, 1)];
        assert_eq!(stacked(lean)[0].z_height, 0.3);
        // Its base 4 cm aside, its axis 8 cm from the top below.
        let lean = vec![piece(0.14, 0.08, 0.3, 0.8, 0), piece(0.1, 0.0, 0.05, 0.0, 1)];
        assert_eq!(stacked(lean)[0].z_height, 0.05);
    }

    /// A fragment whose axis passes the top below 3.4 cm aside, but whose
    /// base lies 1 cm from the base below (a mean of 2.2 cm), joins; with
    /// its base 3 cm away (a mean of 3.2 cm) it does not, nor does a
    /// grounded piece, which is judged at the top alone.
    #[test]
    fn a_fragment_is_also_measured_at_its_base() {
        let below = || piece(0.1, 0.0, 0.05, 0.0, 1);
        // At the top below (5 cm up) both axes pass 0.134.
        let near_feet = vec![piece(0.11, 0.08, 0.3, 0.48, 0), below()];
        assert_eq!(stacked(near_feet)[0].z_height, 0.3);
        let far_feet = vec![piece(0.13, 0.08, 0.3, 0.08, 0), below()];
        assert_eq!(stacked(far_feet)[0].z_height, 0.05);
        let grounded = stacked(vec![piece(0.11, 0.04, 0.3, 0.48, 0), below()]);
        assert_eq!(grounded.len(), 2, "{grounded:?}");
        // Bases farther apart than the miss at the top (4.5 against 2.5 cm)
        // do not count against it.
        let apart_feet = vec![piece(0.145, 0.08, 0.3, -0.4, 0), below()];
        assert_eq!(stacked(apart_feet)[0].z_height, 0.3);
    }

    /// Two grounded spears side by side stay two, whatever their heights,
    /// and a lone fragment is dropped; the order of what stays is kept.
    #[test]
    fn grounded_neighbours_stay_apart() {
        let out = stacked(vec![
            piece(0.1, 0.0, 0.25, 0.0, 0),
            piece(0.3, 0.1, 0.2, 0.0, 1),
            piece(0.105, 0.01, 0.1, 0.0, 2),
        ]);
        assert_eq!(out.iter().map(|m| m.cluster_id).collect::<Vec<_>>(), [0, 2]);
    }
}
