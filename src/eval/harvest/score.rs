//! Table 5.4's three perspectives for one test section, from the truth, the
//! register's confirmed entries and the arm's grips; with the counts the
//! thesis' per-spear tally cannot see (entries with no spear of their own,
//! grips that closed on nothing) added to the false positives.

use serde::Serialize;

/// A register entry is a spear's when it lies this close to the base (m).
pub const MATCH_RADIUS: f64 = 0.05;
/// The jaws take a spear whose base is this close along and across the row
/// (m; an assumed capture window for the thesis' 30 x 20 mm jaws).
pub const JAW_WINDOW: [f64; 2] = [0.03, 0.02];

/// TP, FP, FN and the ratios.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Block {
    pub entries: usize,
    pub tp: usize,
    /// Every false positive, `unmatched` among them.
    pub fp: usize,
    pub fn_: usize,
    /// False positives with no spear of their own: register entries (All
    /// Detections; Targets Only: those classified harvestable) or grips
    /// (Harvests).
    pub unmatched: usize,
    pub precision: f64,
    pub recall: f64,
}

impl Block {
    pub fn finish(mut self) -> Self {
        self.entries = self.tp + self.fp + self.fn_;
        self.precision = self.tp as f64 / (self.tp + self.fp).max(1) as f64;
        self.recall = self.tp as f64 / (self.tp + self.fn_).max(1) as f64;
        self
    }

    pub fn add(&mut self, o: &Block) {
        self.tp += o.tp;
        self.fp += o.fp;
        self.fn_ += o.fn_;
        self.unmatched += o.unmatched;
    }
}

/// A spear of the row (the whole row, not only the section: entries and
/// grips near the section's ends may be a neighbour's).
#[derive(Clone, Copy, Debug)]
pub struct TruthSpear {
    /// Base, world x (along the row) and y, m.
    pub base: [f64; 2],
    pub eligible: bool,
}

/// A confirmed register entry.
#[derive(Clone, Copy, Debug)]
pub struct Sighting {
    pub base: [f64; 2],
    pub harvestable: bool,
}

/// Why an entry or a grip has no spear of its own.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Unmatched {
    /// Confirmed entries in the section with no spear within [`MATCH_RADIUS`].
    pub phantom_entries: usize,
    /// Confirmed entries in the section whose spears were matched to nearer entries.
    pub duplicate_entries: usize,
    /// Of the two above, those classified harvestable.
    pub harvestable: usize,
    /// Grips in the section with no spear in the jaws' window.
    pub empty_grips: usize,
    /// Grips in the section whose spear an earlier grip took.
    pub repeat_grips: usize,
}

impl Unmatched {
    pub fn add(&mut self, o: &Unmatched) {
        self.phantom_entries += o.phantom_entries;
        self.duplicate_entries += o.duplicate_entries;
        self.harvestable += o.harvestable;
        self.empty_grips += o.empty_grips;
        self.repeat_grips += o.repeat_grips;
    }
}

/// Why the section's eligible spears were not harvested, each at the first
/// stage that lost it.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Lost {
    /// No confirmed entry matched it (Targets Only FN).
    pub undetected: usize,
    /// Its entry was classified not harvestable (too short).
    pub classified_short: usize,
    /// Its entry was a target, but no grip closed within [`MATCH_RADIUS`]
    /// of its base: the arm did not go (out of reach or out of time).
    pub not_attempted: usize,
    /// A grip closed within [`MATCH_RADIUS`] of it, but not on it: the
    /// jaws were off by more than [`JAW_WINDOW`] or took a neighbour.
    pub missed: usize,
}

impl Lost {
    pub fn add(&mut self, o: &Lost) {
        self.undetected += o.undetected;
        self.classified_short += o.classified_short;
        self.not_attempted += o.not_attempted;
        self.missed += o.missed;
    }
}

/// One section's tally.
#[derive(Clone, Debug, Default)]
pub struct Tally {
    /// All Detections, Targets Only, Harvests (not finished).
    pub blocks: [Block; 3],
    pub unmatched: Unmatched,
    /// Per truth spear, the entry matched to it.
    pub matched: Vec<Option<usize>>,
    /// Per truth spear, whether a grip took it.
    pub gripped: Vec<bool>,
    /// Distances of the section's matched entries from their spears, m.
    pub base_errors: Vec<f64>,
    pub lost: Lost,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Score a section `[from, to)` along the row: a truth spear counts when its
/// base lies in it, an unmatched entry or grip when it does.
pub fn score(truth: &[TruthSpear], entries: &[Sighting], grips: &[[f64; 2]], from: f64, to: f64) -> Tally {
    let inside = |x: f64| (from..to).contains(&x);
    // Entries matched to spears, nearest pairs first, one to one.
    let mut pairs = Vec::new();
    for (ti, t) in truth.iter().enumerate() {
        for (ei, e) in entries.iter().enumerate() {
            let d = dist(e.base, t.base);
            if d <= MATCH_RADIUS {
                pairs.push((d, ti, ei));
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    let mut matched = vec![None; truth.len()];
    let mut e_used = vec![false; entries.len()];
    let mut base_errors = Vec::new();
    for (d, ti, ei) in pairs {
        if matched[ti].is_none() && !e_used[ei] {
            matched[ti] = Some(ei);
            e_used[ei] = true;
            if inside(truth[ti].base[0]) {
                base_errors.push(d);
            }
        }
    }
    let mut un = Unmatched::default();
    for (ei, e) in entries.iter().enumerate() {
        if e_used[ei] || !inside(e.base[0]) {
            continue;
        }
        if truth.iter().any(|t| dist(e.base, t.base) <= MATCH_RADIUS) {
            un.duplicate_entries += 1;
        } else {
            un.phantom_entries += 1;
        }
        un.harvestable += e.harvestable as usize;
    }
    // Each grip takes the nearest spear in the jaws' window, if an earlier grip has not.
    let mut gripped = vec![false; truth.len()];
    for g in grips {
        let hit = truth
            .iter()
            .enumerate()
            .filter(|(_, t)| (t.base[0] - g[0]).abs() <= JAW_WINDOW[0] && (t.base[1] - g[1]).abs() <= JAW_WINDOW[1])
            .min_by(|x, y| dist(x.1.base, *g).total_cmp(&dist(y.1.base, *g)));
        match hit {
            Some((ti, _)) if !gripped[ti] => gripped[ti] = true,
            Some(_) if inside(g[0]) => un.repeat_grips += 1,
            None if inside(g[0]) => un.empty_grips += 1,
            _ => {}
        }
    }
    let mut b = [Block::default(), Block::default(), Block::default()];
    let mut lost = Lost::default();
    for (ti, t) in truth.iter().enumerate() {
        if !inside(t.base[0]) {
            continue;
        }
        let green = matched[ti].map(|ei| entries[ei].harvestable);
        if t.eligible && !gripped[ti] {
            match green {
                None => lost.undetected += 1,
                Some(false) => lost.classified_short += 1,
                Some(true) if grips.iter().any(|g| dist(*g, t.base) <= MATCH_RADIUS) => lost.missed += 1,
                Some(true) => lost.not_attempted += 1,
            }
        }
        match green {
            Some(g) if g == t.eligible => b[0].tp += 1,
            Some(_) => b[0].fp += 1,
            None => b[0].fn_ += 1,
        }
        match (t.eligible, green) {
            (true, Some(true)) => b[1].tp += 1,
            (false, Some(true)) => b[1].fp += 1,
            (true, None) => b[1].fn_ += 1,
            _ => {}
        }
        match (t.eligible, gripped[ti]) {
            (true, true) => b[2].tp += 1,
            (false, true) => b[2].fp += 1,
            (true, false) => b[2].fn_ += 1,
            _ => {}
        }
    }
    b[0].unmatched = un.phantom_entries + un.duplicate_entries;
    b[1].unmatched = un.harvestable;
    b[2].unmatched = un.empty_grips + un.repeat_grips;
    for blk in &mut b {
        blk.fp += blk.unmatched;
    }
    Tally {
        blocks: b,
        unmatched: un,
        matched,
        gripped,
        base_errors,
        lost,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(x: f64, y: f64, eligible: bool) -> TruthSpear {
        TruthSpear { base: [x, y], eligible }
    }
    fn e(x: f64, y: f64, harvestable: bool) -> Sighting {
        Sighting {
            base: [x, y],
            harvestable,
        }
    }

    #[test]
    fn a_clean_section_is_the_thesis_tally() {
        // Section [1, 3): spears at 1.0 (eligible), 2.0 (short), 2.999 (eligible,
        // undetected); one outside at 3.0.
        let truth = [
            t(1.0, 0.0, true),
            t(2.0, 0.1, false),
            t(2.999, 0.0, true),
            t(3.0, 0.0, true),
        ];
        let entries = [e(1.01, 0.0, true), e(2.0, 0.14, false), e(3.0, 0.0, true)];
        let grips = [[1.02, 0.01], [3.0, 0.0]];
        let s = score(&truth, &entries, &grips, 1.0, 3.0);
        assert_eq!(s.unmatched, Unmatched::default());
        let [a, to, h] = s.blocks.map(Block::finish);
        assert_eq!((a.tp, a.fp, a.fn_, a.entries), (2, 0, 1, 3));
        assert_eq!((to.tp, to.fp, to.fn_), (1, 0, 1));
        assert_eq!((h.tp, h.fp, h.fn_), (1, 0, 1));
        assert_eq!(s.matched, vec![Some(0), Some(1), None, Some(2)]);
        assert_eq!(s.base_errors.len(), 2);
        // The 40 mm match is within the radius, a 50.1 mm one is not.
        let far = score(&truth, &[e(2.0, 0.1501, false)], &[], 1.0, 3.0);
        assert_eq!(far.unmatched.phantom_entries, 1);
        assert_eq!(far.matched[1], None);
    }

    #[test]
    fn phantoms_duplicates_and_empty_grips_are_false_positives() {
        let truth = [t(1.5, 0.0, true), t(2.5, 0.0, false)];
        let entries = [
            e(1.5, 0.0, true),
            e(1.52, 0.0, true),  // a second entry for the same spear
            e(2.0, 0.3, true),   // a weed
            e(2.2, -0.3, false), // soil
            e(2.5, 0.0, false),
            e(0.5, 0.0, true), // before the section: not counted
        ];
        let grips = [
            [1.5, 0.0],
            [1.51, 0.0], // the same spear again
            [2.0, 0.3],  // the weed
            [3.5, 0.0],  // after the section
        ];
        let s = score(&truth, &entries, &grips, 1.0, 3.0);
        assert_eq!(
            s.unmatched,
            Unmatched {
                phantom_entries: 2,
                duplicate_entries: 1,
                harvestable: 2,
                empty_grips: 1,
                repeat_grips: 1,
            }
        );
        let [a, to, h] = s.blocks.map(Block::finish);
        // Both spears detected and classified right, three entries of nothing.
        assert_eq!((a.tp, a.fp, a.fn_, a.unmatched), (2, 3, 0, 3));
        assert!((a.precision - 0.4).abs() < 1e-12);
        assert_eq!((to.tp, to.fp, to.unmatched), (1, 2, 2));
        assert_eq!((h.tp, h.fp, h.fn_, h.unmatched), (1, 2, 0, 2));
        assert!((h.precision - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.gripped, vec![true, false]);
    }

    #[test]
    fn each_lost_eligible_spear_has_one_stage() {
        // Eligible spears at 1.0 (gripped), 1.2 (undetected), 1.4 (short),
        // 1.6 (a target, no grip near), 1.8 (a grip 35 mm along: near, not in
        // the window); 2.0 is not eligible and 3.5 is outside the section.
        let truth = [
            t(1.0, 0.0, true),
            t(1.2, 0.0, true),
            t(1.4, 0.0, true),
            t(1.6, 0.0, true),
            t(1.8, 0.0, true),
            t(2.0, 0.0, false),
            t(3.5, 0.0, true),
        ];
        let entries = [
            e(1.0, 0.0, true),
            e(1.4, 0.0, false),
            e(1.6, 0.0, true),
            e(1.8, 0.0, true),
            e(2.0, 0.0, false),
        ];
        let grips = [[1.0, 0.0], [1.835, 0.0], [1.6501, 0.0]];
        let s = score(&truth, &entries, &grips, 1.0, 3.0);
        let want = Lost {
            undetected: 1,
            classified_short: 1,
            not_attempted: 1,
            missed: 1,
        };
        assert_eq!(s.lost, want);
        // A grip 49.9 mm from the untaken target makes it a miss.
        let s = score(&truth, &entries, &[[1.0, 0.0], [1.835, 0.0], [1.6499, 0.0]], 1.0, 3.0);
        assert_eq!((s.lost.not_attempted, s.lost.missed), (0, 2));
    }

    #[test]
    fn the_jaws_window_and_nearest_spear() {
        // 30 mm along and 20 mm across take the spear at the origin; a hair more does not.
        let one = [t(0.0, 0.0, true)];
        for (g, took) in [
            ([0.03, 0.0], true),
            ([-0.03, 0.02], true),
            ([0.0301, 0.0], false),
            ([0.0, -0.0201], false),
        ] {
            let s = score(&one, &[], &[g], -1.0, 1.0);
            assert_eq!(s.gripped, vec![took], "{g:?}");
            assert_eq!(s.unmatched.empty_grips, !took as usize, "{g:?}");
        }
        // Of two spears in the window, the nearer.
        let two = [t(0.0, 0.0, true), t(0.05, 0.0, true)];
        assert_eq!(score(&two, &[], &[[0.024, 0.0]], -1.0, 1.0).gripped, vec![true, false]);
        assert_eq!(score(&two, &[], &[[0.026, 0.0]], -1.0, 1.0).gripped, vec![false, true]);
    }
}
