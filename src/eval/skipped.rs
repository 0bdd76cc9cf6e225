//! The frames an evaluation could not use, counted by reason, so that no
//! figure silently leaves frames out.

use serde::Serialize;

/// At most this many distinct reasons are kept; later ones count as `other`.
const MAX_REASONS: usize = 16;

/// Skipped frames, by reason.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Skipped {
    pub frames: u64,
    pub reasons: Vec<Reason>,
}

/// One reason and how often it came.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Reason {
    pub why: String,
    pub frames: u64,
    /// The first frame it came at (the evaluation's own numbering).
    pub first_frame: u64,
}

impl Skipped {
    /// Frame `frame` was skipped because of `why`.
    pub fn add(&mut self, frame: u64, why: &str) {
        self.add_n(frame, why, 1);
    }

    fn add_n(&mut self, frame: u64, why: &str, n: u64) {
        self.frames += n;
        let why = if self.reasons.len() >= MAX_REASONS && !self.reasons.iter().any(|r| r.why == why) {
            "other"
        } else {
            why
        };
        match self.reasons.iter_mut().find(|r| r.why == why) {
            Some(r) => {
                r.frames += n;
                r.first_frame = r.first_frame.min(frame);
            }
            None => self.reasons.push(Reason {
                why: why.to_string(),
                frames: n,
                first_frame: frame,
            }),
        }
    }

    /// Add another evaluation part's skips.
    pub fn merge(&mut self, o: &Skipped) {
        for r in &o.reasons {
            self.add_n(r.first_frame, &r.why, r.frames);
        }
    }

    /// `none`, or `N (why: n, why: n)`.
    pub fn summary(&self) -> String {
        if self.frames == 0 {
            return "none".into();
        }
        let parts: Vec<String> = self
            .reasons
            .iter()
            .map(|r| format!("{}: {}", r.why, r.frames))
            .collect();
        format!("{} ({})", self.frames, parts.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reasons_are_counted_merged_and_capped() {
        let mut a = Skipped::default();
        assert_eq!(a.summary(), "none");
        a.add(7, "no soil plane");
        a.add(3, "no soil plane");
        a.add(9, "no cluster");
        assert_eq!(a.frames, 3);
        assert_eq!(a.reasons[0].frames, 2);
        assert_eq!(a.reasons[0].first_frame, 3);
        assert_eq!(a.summary(), "3 (no soil plane: 2, no cluster: 1)");
        let mut b = Skipped::default();
        b.add(1, "no cluster");
        b.add(2, "frame: corrupt");
        a.merge(&b);
        assert_eq!(a.frames, 5);
        assert_eq!(a.reasons[1].frames, 2);
        assert_eq!(a.reasons[1].first_frame, 1);
        assert_eq!(a.reasons[2].why, "frame: corrupt");
        let mut c = Skipped::default();
        for k in 0..MAX_REASONS as u64 + 5 {
            c.add(k, &format!("reason {k}"));
        }
        c.add(99, "reason 0");
        assert_eq!(c.frames, MAX_REASONS as u64 + 6);
        assert_eq!(c.reasons.len(), MAX_REASONS + 1);
        assert_eq!(c.reasons[0].frames, 2);
        assert_eq!(c.reasons[MAX_REASONS].why, "other");
        assert_eq!(c.reasons[MAX_REASONS].frames, 5);
        assert_eq!(c.reasons.iter().map(|r| r.frames).sum::<u64>(), c.frames);
    }
}
