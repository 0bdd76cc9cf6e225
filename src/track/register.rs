//! The asparagus register, thesis section 4.3.3 and Table 4.1 (lines
//! ~5420-5530): one entry per unique spear, in the world frame. A detection
//! whose base point bp lies farther than d_T from every entry's base point
//! b̂P (eq. 4.5, ‖bp − b̂P‖ > d_T) is a primary detection and opens an entry;
//! otherwise it is a secondary detection of the nearest entry and joins its
//! point and length lists (a frame's detections are associated together,
//! at most one per entry: [`Register::detect_frame`]). The base point is the mean of the point list;
//! harvestable when the mean length reaches h_t (the thesis; by default
//! the median of the lengths, [`RegisterConfig::length_rule`]; of the lengths
//! measured: a spear whose top may be hidden is a sighting whose base counts
//! and whose length does not, [`Register::sighting`]); confirmed when the entry
//! has more than T_R detections (T_R shrinking with ground speed:
//! [`RegisterConfig::t_r_speed`]); entries are cropped once their base is
//! behind the reach of the arm.

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// The `[register]` section (thesis section 4.3.3, eq. 4.5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RegisterConfig {
    /// d_T of eq. 4.5, metres (default 0.03).
    pub d_t: f64,
    /// T_R: an entry is confirmed with more than this many detections
    /// (default 3), at ground speeds up to `t_r_speed`.
    pub t_r: usize,
    /// Faster than this, T_R shrinks with the frames a spear stays in view:
    /// T_R(V) = max(1, round(t_r x t_r_speed / V)), as the thesis lowered it
    /// by hand for 0.7 m/s (lines ~7705, ~7988), m/s (default 0.3; 0: T_R fixed).
    pub t_r_speed: f64,
    /// h_t: harvestable when the mean length (by default the median,
    /// `length_rule`; or height, `measure`) is at least this, metres (default 0.23, line ~1760).
    pub h_t: f64,
    /// One frame's detections are associated together and an entry takes at
    /// most one of them (default true; false: the thesis' one detection at a
    /// time, where two spears closer than d_T seen in one frame both join
    /// the first one's entry).
    pub one_per_frame: bool,
    /// After each frame, an entry that took a detection merges with another
    /// entry within d_T unless the two were ever seen apart in one frame
    /// (default true; false: the thesis, whose entries never merge). One
    /// spear's base estimates drift as it comes nearer and its range noise
    /// falls; a detection more than d_T from the mean then opens a second
    /// entry, and both are later confirmed (`eval harvest`'s duplicates).
    pub merge: bool,
    /// A detection under this fraction of the z-height of another of its
    /// frame whose base lies within d_T is that spear's fragment and is
    /// dropped before association (`src/track/fragments.rs`; default 0.5;
    /// 0: every detection counts, as in the thesis).
    pub fragment_ratio: f64,
    /// Two detections of one frame whose bases lie closer than this are
    /// one spear split between two overlapping boxes: they go to the
    /// register as one, the taller's, at their point-weighted mean base
    /// (`src/track/strips.rs`), metres (default 0.015, an assumption: two
    /// touching 15 mm spears' axes; 0: never).
    pub min_apart: f64,
    /// How an entry's measured lengths are read against h_t: "quantile"
    /// (default: the `length_quantile` quantile) or "mean" (the thesis).
    /// A length is cut short far more often than it is stretched (a
    /// partial box, a tip lost to the CP filter or the view's edge), so
    /// the mean sits under the true length and the median does not.
    pub length_rule: LengthRule,
    /// An entry is confirmed only while its detections are at least this
    /// share of the frames its base was in view ([`Register::in_view`];
    /// default 0.3, chosen on seeds 1-5: `docs/experiments.md`; 0: T_R
    /// alone, the thesis). A spear is detected in most
    /// frames it is in view; a clod's false box, a fragment or a stray base
    /// in few.
    pub min_rate: f64,
    /// Only frames with the base within this range of the camera (along
    /// its optical axis) count as in view for `min_rate`, metres (default
    /// 2.0, an assumption: beyond it range noise and flying pixels break
    /// a thin spear's cluster in many frames, `eval spears --max-range`).
    pub rate_range: f64,
    /// The quantile of "quantile" (default 0.5, the median, chosen on
    /// seeds 1-5 with broken spears joined, `[model] stack_gap`:
    /// `docs/experiments.md`, "The harvest test's length rule" and
    /// "Broken spears").
    pub length_quantile: f64,
    /// What each detection measures against h_t: "length" (default: base
    /// to top, the thesis' length list) or "height" (its top's height
    /// above the soil plane, the harvest criterion of the thesis' line
    /// ~249 and of its laser planes at 230 mm, line ~1760). A leaning spear
    /// is longer than it is tall. What each trades: `docs/experiments.md`,
    /// "Height or length".
    pub measure: Measure,
}

/// See [`RegisterConfig::measure`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Measure {
    Height,
    Length,
}

/// See [`RegisterConfig::length_rule`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum LengthRule {
    Mean,
    Quantile,
}

impl RegisterConfig {
    /// Every field in range (section `[register]`).
    pub fn validate(&self) -> crate::error::Result<()> {
        use crate::check;
        check::positive("register", "d_t", self.d_t)?;
        check::range("register", "t_r", self.t_r, 0, 1000)?;
        check::non_negative("register", "t_r_speed", self.t_r_speed)?;
        check::non_negative("register", "h_t", self.h_t)?;
        check::range("register", "fragment_ratio", self.fragment_ratio, 0.0, 1.0)?;
        check::range("register", "min_apart", self.min_apart, 0.0, 0.1)?;
        check::range("register", "length_quantile", self.length_quantile, 0.0, 1.0)?;
        check::range("register", "min_rate", self.min_rate, 0.0, 1.0)?;
        check::positive("register", "rate_range", self.rate_range)
    }

    /// Confirmed: more than `t_r` detections, and at least `min_rate` of
    /// the frames in view.
    pub fn confirmed(&self, detections: usize, seen: u32, t_r: usize) -> bool {
        detections > t_r && detections as f64 >= self.min_rate * seen as f64
    }

    /// What a detection of this length and height measures against h_t (`measure`).
    pub fn measured(&self, length: f64, height: f64) -> f64 {
        match self.measure {
            Measure::Height => height,
            Measure::Length => length,
        }
    }

    /// Is an entry with these measured lengths harvestable (none measured: not yet)?
    pub fn harvestable(&self, lengths: &[f64]) -> bool {
        if lengths.is_empty() {
            return false;
        }
        let l = match self.length_rule {
            LengthRule::Mean => lengths.iter().sum::<f64>() / lengths.len() as f64,
            LengthRule::Quantile => {
                let mut v = lengths.to_vec();
                v.sort_by(f64::total_cmp);
                v[((v.len() - 1) as f64 * self.length_quantile).round() as usize]
            }
        };
        l >= self.h_t
    }
}

impl Default for RegisterConfig {
    fn default() -> Self {
        RegisterConfig {
            d_t: 0.03,
            t_r: 3,
            t_r_speed: 0.3,
            h_t: 0.23,
            one_per_frame: true,
            merge: true,
            fragment_ratio: 0.5,
            min_apart: 0.015,
            min_rate: 0.3,
            rate_range: 2.0,
            length_rule: LengthRule::Quantile,
            length_quantile: 0.5,
            measure: Measure::Length,
        }
    }
}

/// One spear (a row of Table 4.1).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Entry {
    pub id: u64,
    /// World-frame base points, primary detection first.
    pub points: Vec<[f64; 3]>,
    /// The robot's odometry x when each point was seen, as the engine
    /// corrected it and as the encoder read it ([`Register::set_odometry`]).
    pub odometry: Vec<[f64; 2]>,
    /// The measured lengths (a detection whose top may be hidden has none).
    pub lengths: Vec<f64>,
    /// Mean of `points`.
    pub base: [f64; 3],
    pub harvestable: bool,
    pub confirmed: bool,
    /// Set false by the scheduler when the arm cannot reach it in time.
    pub attainable: bool,
    /// The arm has gripped it (it stays until cropped, for the record).
    pub harvested: bool,
    /// Frames its base was in the camera's view ([`Register::in_view`]).
    pub seen: u32,
}

/// The register.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Register {
    pub cfg: RegisterConfig,
    pub entries: Vec<Entry>,
    next_id: u64,
    /// Ground speed, m/s, for T_R(V) ([`Register::set_ground_speed`]).
    speed: f64,
    /// The robot's odometry x, m, that this frame's points are stamped
    /// with: corrected, and as the encoder read it.
    odometry_x: [f64; 2],
    /// Pairs of entry ids (smaller first) that took detections in one frame
    /// within 2 d_T of each other: two spears, never merged.
    #[serde(skip)]
    apart: std::collections::HashSet<(u64, u64)>,
    /// Merged entries' ids and the entry they went into, so that an id the
    /// arm holds still finds its spear ([`Register::get`]).
    #[serde(skip)]
    merged_into: std::collections::HashMap<u64, u64>,
    /// Merges so far.
    pub merges: u64,
}

/// What a detection did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Detection {
    Primary(u64),
    Secondary(u64),
    /// Not finite: ignored.
    Rejected,
}

impl Register {
    pub fn new(cfg: RegisterConfig) -> Self {
        Register {
            cfg,
            entries: Vec::new(),
            next_id: 1,
            speed: 0.0,
            ..Default::default()
        }
    }

    /// The robot's ground speed now (the engine sets it every frame).
    pub fn set_ground_speed(&mut self, v: f64) {
        self.speed = if v.is_finite() { v.abs() } else { 0.0 };
    }

    /// The robot's odometry x now, corrected and as the encoder read it
    /// (the engine sets it every frame): each point this frame adds is
    /// stamped with it (`track::slip_estimate`).
    pub fn set_odometry(&mut self, x: f64, raw: f64) {
        self.odometry_x = [x, raw];
    }

    /// T_R at the current ground speed (see [`RegisterConfig::t_r_speed`]).
    pub fn t_r(&self) -> usize {
        let (t_r, v0, v) = (self.cfg.t_r, self.cfg.t_r_speed, self.speed);
        if v0 > 0.0 && v > v0 {
            ((t_r as f64 * v0 / v).round() as usize).clamp(1, t_r.max(1))
        } else {
            t_r
        }
    }

    /// After a frame: each entry whose base `inside` says was in the
    /// camera's view counts the frame, and confirmation is read again.
    pub fn in_view(&mut self, inside: &dyn Fn([f64; 3]) -> bool) {
        let t_r = self.t_r();
        for e in &mut self.entries {
            if inside(e.base) {
                e.seen = e.seen.saturating_add(1);
            }
            e.confirmed = self.cfg.confirmed(e.points.len(), e.seen, t_r);
        }
    }

    /// Add one detection: a base point in the world frame and a length.
    pub fn detect(&mut self, base: [f64; 3], length: f64) -> Detection {
        self.sighting(base, Some(length))
    }

    /// Add one detection whose length may be unknown (`None`: the spear's top
    /// may be hidden, behind something nearer or beyond the frame's edge, so
    /// its base counts and its length does not).
    pub fn sighting(&mut self, base: [f64; 3], length: Option<f64>) -> Detection {
        if !finite(&(base, length)) {
            return Detection::Rejected;
        }
        let bp = DVec3::from_array(base);
        let nearest = self
            .entries
            .iter()
            .enumerate()
            .map(|(k, e)| (DVec3::from_array(e.base).distance(bp), k))
            .filter(|(d, _)| *d <= self.cfg.d_t)
            .min_by(|a, b| a.0.total_cmp(&b.0));
        match nearest {
            Some((_, k)) => self.join(k, base, length),
            None => self.open(base, length),
        }
    }

    /// Add one frame's detections (base point, length). With
    /// `one_per_frame` (the default) every detection follows eq. 4.5 against
    /// the entries as they stood before the frame, with one constraint the
    /// thesis' one-at-a-time rule lacks: spears seen apart in one frame are
    /// different spears, so an entry takes at most one detection of a frame.
    /// (detection, entry) pairs within d_T are taken nearest first; a
    /// detection left without an entry is primary and opens one. Without
    /// `one_per_frame` this is [`Register::detect`] in order. Returns what
    /// each detection did, in order. A length of `None` is a sighting
    /// without a length ([`Register::sighting`]).
    pub fn detect_frame(&mut self, dets: &[([f64; 3], Option<f64>)]) -> Vec<Detection> {
        let out = self.associate(dets);
        if self.cfg.merge {
            let touched: Vec<u64> = out
                .iter()
                .filter_map(|d| match *d {
                    Detection::Primary(id) | Detection::Secondary(id) => Some(id),
                    Detection::Rejected => None,
                })
                .collect();
            self.merge_after(&touched);
        }
        out
    }

    fn associate(&mut self, dets: &[([f64; 3], Option<f64>)]) -> Vec<Detection> {
        if !self.cfg.one_per_frame {
            return dets.iter().map(|&(b, l)| self.sighting(b, l)).collect();
        }
        let mut out = vec![Detection::Rejected; dets.len()];
        let mut pairs = Vec::new();
        for (i, d) in dets.iter().enumerate().filter(|(_, d)| finite(d)) {
            let bp = DVec3::from_array(d.0);
            for (k, e) in self.entries.iter().enumerate() {
                let dist = DVec3::from_array(e.base).distance(bp);
                if dist <= self.cfg.d_t {
                    pairs.push((dist, i, k));
                }
            }
        }
        // Nearest first; ties by detection, then entry, so the result does not
        // depend on the sort.
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut taken = vec![false; self.entries.len()];
        let mut assigned = vec![None; dets.len()];
        for (_, i, k) in pairs {
            if assigned[i].is_none() && !taken[k] {
                assigned[i] = Some(k);
                taken[k] = true;
            }
        }
        for (i, &(b, l)) in dets.iter().enumerate() {
            if !finite(&(b, l)) {
                continue;
            }
            out[i] = match assigned[i] {
                Some(k) => self.join(k, b, l),
                None => self.open(b, l),
            };
        }
        out
    }

    /// The frame's entries `touched` were seen apart; then each of them
    /// takes in every entry within d_T that it was never seen apart from,
    /// nearest first.
    fn merge_after(&mut self, touched: &[u64]) {
        let pos = |r: &Register, id: u64| r.entries.iter().position(|e| e.id == id);
        let base = |r: &Register, k: usize| DVec3::from_array(r.entries[k].base);
        for (i, &a) in touched.iter().enumerate() {
            for &b in &touched[i + 1..] {
                if let (Some(ka), Some(kb)) = (pos(self, a), pos(self, b)) {
                    if base(self, ka).distance(base(self, kb)) <= 2.0 * self.cfg.d_t {
                        self.apart.insert(key(a, b));
                    }
                }
            }
        }
        for &id in touched {
            while let Some(k) = pos(self, self.resolve(id)) {
                let me = self.entries[k].id;
                let other = (0..self.entries.len())
                    .filter(|&m| m != k && !self.apart.contains(&key(me, self.entries[m].id)))
                    .map(|m| (base(self, m).distance(base(self, k)), m))
                    .filter(|(d, _)| *d <= self.cfg.d_t)
                    .min_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
                let Some((_, m)) = other else { break };
                self.merge_pair(k, m);
            }
        }
    }

    /// Merge entries `k` and `m`: the one with more detections (the older on
    /// a tie) takes the other's detections and flags.
    fn merge_pair(&mut self, k: usize, m: usize) {
        let (nk, nm) = (self.entries[k].points.len(), self.entries[m].points.len());
        let keep_k = nk > nm || (nk == nm && self.entries[k].id < self.entries[m].id);
        let (keep, gone) = if keep_k { (k, m) } else { (m, k) };
        let g = self.entries.remove(gone);
        let keep = if gone < keep { keep - 1 } else { keep };
        let t_r = self.t_r();
        let e = &mut self.entries[keep];
        e.points.extend(&g.points);
        e.odometry.extend(&g.odometry);
        e.lengths.extend(&g.lengths);
        let n = e.points.len() as f64;
        e.base = (e.points.iter().map(|p| DVec3::from_array(*p)).sum::<DVec3>() / n).to_array();
        e.harvestable = self.cfg.harvestable(&e.lengths);
        e.seen = e.seen.max(g.seen);
        e.confirmed = self.cfg.confirmed(e.points.len(), e.seen, t_r);
        e.attainable = e.attainable && g.attainable;
        e.harvested = e.harvested || g.harvested;
        let into = e.id;
        // What was kept of the merged entry now holds for the one it went into.
        let pairs: Vec<(u64, u64)> = self
            .apart
            .iter()
            .copied()
            .filter(|p| p.0 == g.id || p.1 == g.id)
            .collect();
        for p in pairs {
            self.apart.remove(&p);
            let other = if p.0 == g.id { p.1 } else { p.0 };
            if other != into {
                self.apart.insert(key(other, into));
            }
        }
        for v in self.merged_into.values_mut() {
            if *v == g.id {
                *v = into;
            }
        }
        self.merged_into.insert(g.id, into);
        self.merges += 1;
    }

    /// The id entry `id` lives on under (itself unless it was merged).
    pub fn resolve(&self, id: u64) -> u64 {
        self.merged_into.get(&id).copied().unwrap_or(id)
    }

    /// A secondary detection of entry `k`.
    fn join(&mut self, k: usize, base: [f64; 3], length: Option<f64>) -> Detection {
        let t_r = self.t_r();
        let e = &mut self.entries[k];
        e.points.push(base);
        e.odometry.push(self.odometry_x);
        e.lengths.extend(length);
        let n = e.points.len() as f64;
        let m = e.points.iter().map(|p| DVec3::from_array(*p)).sum::<DVec3>() / n;
        e.base = m.to_array();
        e.harvestable = self.cfg.harvestable(&e.lengths);
        e.confirmed = self.cfg.confirmed(e.points.len(), e.seen, t_r);
        Detection::Secondary(e.id)
    }

    /// A primary detection: a new entry.
    fn open(&mut self, base: [f64; 3], length: Option<f64>) -> Detection {
        let id = self.next_id;
        self.next_id += 1;
        let lengths: Vec<f64> = length.into_iter().collect();
        self.entries.push(Entry {
            id,
            points: vec![base],
            odometry: vec![self.odometry_x],
            harvestable: self.cfg.harvestable(&lengths),
            lengths,
            base,
            confirmed: self.cfg.confirmed(1, 0, self.t_r()),
            attainable: true,
            harvested: false,
            seen: 0,
        });
        Detection::Primary(id)
    }

    /// Take out every entry whose base x (along the row) is below
    /// `x_behind`: behind the arm's reach. Returns them.
    pub fn crop(&mut self, x_behind: f64) -> Vec<Entry> {
        let (gone, kept): (Vec<Entry>, Vec<Entry>) = std::mem::take(&mut self.entries)
            .into_iter()
            .partition(|e| e.base[0] < x_behind);
        self.entries = kept;
        if !gone.is_empty() {
            let live: std::collections::HashSet<u64> = self.entries.iter().map(|e| e.id).collect();
            self.apart.retain(|p| live.contains(&p.0) && live.contains(&p.1));
            self.merged_into.retain(|_, v| live.contains(v));
        }
        gone
    }

    /// Entry `id`, or the entry it was merged into.
    pub fn get(&self, id: u64) -> Option<&Entry> {
        let id = self.resolve(id);
        self.entries.iter().find(|e| e.id == id)
    }

    pub fn get_mut(&mut self, id: u64) -> Option<&mut Entry> {
        let id = self.resolve(id);
        self.entries.iter_mut().find(|e| e.id == id)
    }
}

fn key(a: u64, b: u64) -> (u64, u64) {
    (a.min(b), a.max(b))
}

/// A detection usable by the register: a finite base point and a finite
/// length, or none.
fn finite(&(b, l): &([f64; 3], Option<f64>)) -> bool {
    b.iter().all(|v| v.is_finite()) && l.is_none_or(f64::is_finite)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primary_and_secondary_detections_by_eq_4_5() {
        let mut r = Register::new(RegisterConfig::default());
        assert_eq!(r.detect([1.0, 0.0, 0.0], 0.20), Detection::Primary(1));
        // 20 mm away: within d_T = 30 mm, the same spear.
        assert_eq!(r.detect([1.02, 0.0, 0.0], 0.26), Detection::Secondary(1));
        // The base is now the mean (1.01, 0, 0); 1.045 is 35 mm from it: a new spear.
        assert_eq!(r.detect([1.045, 0.0, 0.0], 0.30), Detection::Primary(2));
        let e = r.get(1).unwrap();
        assert!((e.base[0] - 1.01).abs() < 1e-12);
        // Mean length (0.20 + 0.26) / 2 = 0.23 = h_t: harvestable (at least h_t).
        assert!(e.harvestable);
        assert_eq!(e.lengths, vec![0.20, 0.26]);
        assert!(!e.confirmed);
        // Exactly d_T away is secondary (eq. 4.5 needs strictly more).
        let mut q = Register::new(RegisterConfig::default());
        q.detect([0.0, 0.0, 0.0], 0.1);
        assert_eq!(q.detect([0.0, 0.03, 0.0], 0.1), Detection::Secondary(1));
        assert_eq!(q.detect([f64::NAN, 0.0, 0.0], 0.1), Detection::Rejected);
    }

    #[test]
    fn t_r_shrinks_with_ground_speed() {
        let mut r = Register::new(RegisterConfig::default());
        for (v, t_r) in [
            (0.0, 3),
            (0.3, 3),
            (0.35, 3),
            (0.5, 2),
            (0.7, 1),
            (2.0, 1),
            (f64::NAN, 3),
        ] {
            r.set_ground_speed(v);
            assert_eq!(r.t_r(), t_r, "at {v} m/s");
        }
        // At 0.7 m/s two detections confirm (more than T_R = 1).
        r.set_ground_speed(0.7);
        r.detect([1.0, 0.0, 0.0], 0.3);
        assert!(!r.get(1).unwrap().confirmed);
        r.detect([1.0, 0.001, 0.0], 0.3);
        assert!(r.get(1).unwrap().confirmed);
        let mut fixed = Register::new(RegisterConfig {
            t_r_speed: 0.0,
            ..Default::default()
        });
        fixed.set_ground_speed(0.7);
        assert_eq!(fixed.t_r(), 3);
    }

    #[test]
    fn a_sighting_without_a_length_moves_the_base_but_not_the_length() {
        let mut r = Register::new(RegisterConfig::default());
        // Top hidden: no length yet, so not harvestable.
        assert_eq!(r.sighting([1.0, 0.0, 0.0], None), Detection::Primary(1));
        assert!(!r.get(1).unwrap().harvestable);
        r.sighting([1.002, 0.0, 0.0], Some(0.25));
        // Two views with the top hidden, had they counted 0.10 each, would
        // have made the mean 0.15 < h_t.
        r.sighting([1.004, 0.0, 0.0], None);
        r.sighting([1.006, 0.0, 0.0], None);
        let e = r.get(1).unwrap();
        assert_eq!(e.lengths, vec![0.25]);
        assert_eq!(e.points.len(), 4);
        assert!((e.base[0] - 1.003).abs() < 1e-12);
        assert!(e.harvestable && e.confirmed);
        assert_eq!(r.sighting([1.0, 0.0, 0.0], Some(f64::INFINITY)), Detection::Rejected);
    }

    #[test]
    fn one_frame_two_spears_closer_than_d_t_are_two_entries() {
        // Two spears 25 mm apart (closer than d_T = 30 mm), seen apart in one frame.
        let frame = [([1.0, 0.0, 0.0], Some(0.30)), ([1.025, 0.0, 0.0], Some(0.20))];
        let mut thesis = Register::new(RegisterConfig {
            one_per_frame: false,
            ..Default::default()
        });
        thesis.detect_frame(&frame);
        // One at a time, the second joins the first's entry.
        assert_eq!(thesis.entries.len(), 1);
        let mut r = Register::new(RegisterConfig::default());
        assert_eq!(
            r.detect_frame(&frame),
            vec![Detection::Primary(1), Detection::Primary(2)]
        );
        // Next frame, listed the other way round and 2 mm on: each joins its own
        // entry, nearest pairs first, although both lie within d_T of both.
        let next = [([1.027, 0.0, 0.0], Some(0.22)), ([1.002, 0.0, 0.0], Some(0.32))];
        assert_eq!(
            r.detect_frame(&next),
            vec![Detection::Secondary(2), Detection::Secondary(1)]
        );
        assert_eq!(r.get(1).unwrap().lengths, vec![0.30, 0.32]);
        assert_eq!(r.get(2).unwrap().lengths, vec![0.20, 0.22]);
        assert!((r.get(1).unwrap().base[0] - 1.001).abs() < 1e-12);
        // Three detections near one entry of a fresh register: the nearest
        // joins it, the others open entries; a non-finite one is rejected.
        let mut q = Register::new(RegisterConfig::default());
        q.detect_frame(&[([0.0, 0.0, 0.0], Some(0.1))]);
        let d = q.detect_frame(&[
            ([0.02, 0.0, 0.0], Some(0.1)),
            ([f64::NAN, 0.0, 0.0], Some(0.1)),
            ([0.0, 0.01, 0.0], Some(0.1)),
            ([0.0, -0.025, 0.0], Some(0.1)),
        ]);
        assert_eq!(
            d,
            vec![
                Detection::Primary(2),
                Detection::Rejected,
                Detection::Secondary(1),
                Detection::Primary(3)
            ]
        );
        assert_eq!(q.entries.len(), 3);
    }

    #[test]
    fn confirmed_after_more_than_t_r_detections_and_cropped_behind() {
        let mut r = Register::new(RegisterConfig::default());
        for k in 0..4 {
            r.detect([2.0 + 0.001 * k as f64, 0.1, 0.0], 0.1);
            assert_eq!(r.get(1).unwrap().confirmed, k + 1 > 3, "after {} detections", k + 1);
        }
        assert!(!r.get(1).unwrap().harvestable);
        r.detect([0.5, 0.0, 0.0], 0.3);
        assert_eq!(r.crop(1.0).len(), 1);
        assert_eq!(r.entries.len(), 1);
        assert_eq!(r.entries[0].id, 1);
        // Each detection goes to the nearest entry within d_T.
        r.detect([2.05, 0.1, 0.0], 0.1);
        assert_eq!(r.detect([2.03, 0.1, 0.0], 0.1), Detection::Secondary(3));
    }

    fn frame(r: &mut Register, xs: &[f64]) -> Vec<Detection> {
        let dets: Vec<_> = xs.iter().map(|&x| ([x, 0.0, 0.0], Some(0.3))).collect();
        r.detect_frame(&dets)
    }

    #[test]
    fn an_entry_split_by_drift_merges_back() {
        let mut r = Register::new(RegisterConfig::default());
        for _ in 0..4 {
            frame(&mut r, &[1.0]);
        }
        // 35 mm on: more than d_T from entry 1, a second entry.
        assert_eq!(frame(&mut r, &[1.035]), vec![Detection::Primary(2)]);
        assert_eq!(r.entries.len(), 2);
        // 20 mm on joins entry 2 (15 mm), whose mean 1.0275 is then within d_T of entry 1.
        assert_eq!(frame(&mut r, &[1.02]), vec![Detection::Secondary(2)]);
        assert_eq!(r.entries.len(), 1);
        assert_eq!(r.merges, 1);
        let e = r.get(2).expect("entry 2 lives on in entry 1");
        assert_eq!(e.id, 1);
        assert_eq!(e.points.len(), 6);
        assert!((e.base[0] - (4.0 + 1.035 + 1.02) / 6.0).abs() < 1e-12);
        assert!(e.confirmed);
        // Without merging, the thesis' register keeps both.
        let mut t = Register::new(RegisterConfig {
            merge: false,
            ..Default::default()
        });
        for xs in [[1.0]; 4].iter().chain(&[[1.035], [1.02]]) {
            frame(&mut t, xs);
        }
        assert_eq!(t.entries.len(), 2);
        assert!(t.get(3).is_none());
    }

    #[test]
    fn entries_seen_apart_in_one_frame_never_merge() {
        let mut r = Register::new(RegisterConfig::default());
        // Two spears 25 mm apart, seen apart once.
        frame(&mut r, &[1.0, 1.025]);
        // Then seen one at a time, each pulled towards the other.
        for _ in 0..5 {
            frame(&mut r, &[1.01]);
            frame(&mut r, &[1.015]);
        }
        assert_eq!(r.entries.len(), 2);
        assert_eq!(r.merges, 0);
        // Seen apart 55 mm apart (within 2 d_T, so remembered), then drawn within d_T.
        let mut q = Register::new(RegisterConfig::default());
        frame(&mut q, &[1.0, 1.055]);
        frame(&mut q, &[1.028]); // joins entry 2: 1.0415
        frame(&mut q, &[1.02]); // joins entry 1: 1.01
        frame(&mut q, &[1.02]); // entry 1 at 1.0133, 28 mm from entry 2
        let gap = q.entries[1].base[0] - q.entries[0].base[0];
        assert!(gap < q.cfg.d_t, "{gap}");
        assert_eq!(q.entries.len(), 2, "{:?}", q.entries);
    }

    #[test]
    fn a_merge_keeps_flags_and_crop_forgets_merged_ids() {
        let mut r = Register::new(RegisterConfig::default());
        frame(&mut r, &[1.0]);
        frame(&mut r, &[1.035]);
        r.get_mut(1).unwrap().attainable = false;
        r.get_mut(2).unwrap().harvested = true;
        frame(&mut r, &[1.02]);
        assert_eq!(r.entries.len(), 1);
        // Entry 2 had more detections after this frame's: it stays.
        let e = r.get(1).unwrap();
        assert_eq!(e.id, 2);
        assert!(e.harvested && !e.attainable);
        assert_eq!(r.resolve(1), 2);
        // A merged entry's id goes with the entry it went into.
        assert_eq!(r.crop(2.0).len(), 1);
        assert!(r.get(1).is_none());
        assert_eq!(r.resolve(1), 1);
    }

    #[test]
    fn a_high_quantile_reads_through_lengths_cut_short() {
        let mut cfg = RegisterConfig {
            length_quantile: 0.75,
            ..Default::default()
        };
        // Eight sightings of a 0.25 m spear, four of them cut short (a partial box).
        let lengths = [0.10, 0.12, 0.15, 0.25, 0.18, 0.251, 0.249, 0.25];
        // Sorted: .10 .12 .15 .18 .249 .25 .25 .251; the 0.75 quantile is index round(5.25) = 5.
        assert!(cfg.harvestable(&lengths));
        assert!(
            !cfg.harvestable(&lengths[..4]),
            "one full length of four: quantile index 2"
        );
        cfg.length_quantile = 0.25;
        assert!(!cfg.harvestable(&lengths), "index round(1.75) = 2: 0.15");
        // The median: index round(3.5) = 4, 0.249; at least h_t is harvestable.
        cfg.length_quantile = 0.5;
        cfg.h_t = 0.249;
        assert!(cfg.harvestable(&lengths));
        cfg.h_t = 0.2495;
        assert!(!cfg.harvestable(&lengths));
        cfg.length_rule = LengthRule::Mean;
        cfg.h_t = 0.23;
        assert!(!cfg.harvestable(&lengths), "the thesis' mean, 0.196");
        assert!(!cfg.harvestable(&[]));
        let mut r = Register::new(RegisterConfig::default());
        for (i, &l) in lengths.iter().enumerate() {
            r.detect([1.0 + 0.001 * i as f64, 0.0, 0.0], l);
        }
        assert!(r.get(1).unwrap().harvestable);
        cfg.length_quantile = 1.5;
        assert!(cfg.validate().unwrap_err().to_string().contains("length_quantile"));
    }

    #[test]
    fn an_entry_detected_in_few_of_its_frames_in_view_is_not_confirmed() {
        let mut r = Register::new(RegisterConfig {
            min_rate: 0.5,
            ..Default::default()
        });
        let at = |k: usize| [1.0 + 0.001 * k as f64, 0.0, 0.0];
        // Eight frames in view, detected in four (more than T_R = 3): half of them.
        for k in 0..8 {
            if k % 2 == 0 {
                r.detect_frame(&[(at(k), Some(0.25))]);
            }
            r.in_view(&|_| true);
        }
        let e = r.get(1).unwrap();
        assert_eq!((e.points.len(), e.seen), (4, 8));
        assert!(e.confirmed, "4 >= 0.5 x 8");
        // One more frame in view without a detection: 4 < 4.5.
        r.in_view(&|_| true);
        assert!(!r.get(1).unwrap().confirmed);
        // Out of view, frames do not count against it.
        r.in_view(&|_| false);
        assert_eq!(r.get(1).unwrap().seen, 9);
        r.detect_frame(&[(at(9), Some(0.25))]);
        assert!(r.get(1).unwrap().confirmed, "5 of 9");
        // With min_rate 0 (the thesis) T_R alone decides.
        let mut t = Register::new(RegisterConfig {
            min_rate: 0.0,
            ..Default::default()
        });
        for k in 0..4 {
            t.detect_frame(&[(at(k), None)]);
        }
        for _ in 0..100 {
            t.in_view(&|_| true);
        }
        assert!(t.get(1).unwrap().confirmed);
        assert!(RegisterConfig {
            min_rate: 1.1,
            ..Default::default()
        }
        .validate()
        .is_err());
    }
}
