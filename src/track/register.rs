//! The asparagus register, thesis section 4.3.3 and Table 4.1 (lines
//! ~5420-5530): one entry per unique spear, in the world frame. A detection
//! whose base point bp lies farther than d_T from every entry's base point
//! b̂P (eq. 4.5, ‖bp − b̂P‖ > d_T) is a primary detection and opens an entry;
//! otherwise it is a secondary detection of the nearest entry and joins its
//! point and length lists. The base point is the mean of the point list;
//! harvestable when the mean length reaches h_t; confirmed when the entry
//! has more than T_R detections; entries are cropped once their base is
//! behind the reach of the arm.

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RegisterConfig {
    /// d_T of eq. 4.5, metres (default 0.03).
    pub d_t: f64,
    /// T_R: an entry is confirmed with more than this many detections (default 3).
    pub t_r: usize,
    /// h_t: harvestable when the mean length is at least this, metres (default 0.23, line ~1760).
    pub h_t: f64,
}

impl Default for RegisterConfig {
    fn default() -> Self {
        RegisterConfig {
            d_t: 0.03,
            t_r: 3,
            h_t: 0.23,
        }
    }
}

/// One spear (a row of Table 4.1).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Entry {
    pub id: u64,
    /// World-frame base points, primary detection first.
    pub points: Vec<[f64; 3]>,
    pub lengths: Vec<f64>,
    /// Mean of `points`.
    pub base: [f64; 3],
    pub harvestable: bool,
    pub confirmed: bool,
    /// Set false by the scheduler when the arm cannot reach it in time.
    pub attainable: bool,
    /// The arm has gripped it (it stays until cropped, for the record).
    pub harvested: bool,
}

/// The register.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Register {
    pub cfg: RegisterConfig,
    pub entries: Vec<Entry>,
    next_id: u64,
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
        }
    }

    /// Add one detection: a base point in the world frame and a length.
    pub fn detect(&mut self, base: [f64; 3], length: f64) -> Detection {
        if !(base.iter().all(|v| v.is_finite()) && length.is_finite()) {
            return Detection::Rejected;
        }
        let bp = DVec3::from_array(base);
        let nearest = self
            .entries
            .iter_mut()
            .map(|e| (DVec3::from_array(e.base).distance(bp), e))
            .filter(|(d, _)| *d <= self.cfg.d_t)
            .min_by(|a, b| a.0.total_cmp(&b.0));
        match nearest {
            Some((_, e)) => {
                e.points.push(base);
                e.lengths.push(length);
                let n = e.points.len() as f64;
                let m = e.points.iter().map(|p| DVec3::from_array(*p)).sum::<DVec3>() / n;
                e.base = m.to_array();
                e.harvestable = e.lengths.iter().sum::<f64>() / n >= self.cfg.h_t;
                e.confirmed = e.points.len() > self.cfg.t_r;
                Detection::Secondary(e.id)
            }
            None => {
                let id = self.next_id;
                self.next_id += 1;
                self.entries.push(Entry {
                    id,
                    points: vec![base],
                    lengths: vec![length],
                    base,
                    harvestable: length >= self.cfg.h_t,
                    confirmed: 1 > self.cfg.t_r,
                    attainable: true,
                    harvested: false,
                });
                Detection::Primary(id)
            }
        }
    }

    /// Take out every entry whose base x (along the row) is below
    /// `x_behind`: behind the arm's reach. Returns them.
    pub fn crop(&mut self, x_behind: f64) -> Vec<Entry> {
        let (gone, kept) = std::mem::take(&mut self.entries)
            .into_iter()
            .partition(|e| e.base[0] < x_behind);
        self.entries = kept;
        gone
    }

    pub fn get(&self, id: u64) -> Option<&Entry> {
        self.entries.iter().find(|e| e.id == id)
    }

    pub fn get_mut(&mut self, id: u64) -> Option<&mut Entry> {
        self.entries.iter_mut().find(|e| e.id == id)
    }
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
}
