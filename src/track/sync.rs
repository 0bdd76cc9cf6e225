//! Software frame synchronisation, thesis section 4.3.1 (lines ~4960-5000).
//! The depth camera is the slowest sensor; every other sensor (RGB camera,
//! wheel encoders) feeds a FIFO of timestamped entries, and each depth frame
//! is matched to one entry of every other buffer:
//!
//! 1. take the oldest depth frame P, timestamp T_P;
//! 2. trim every other buffer of the entries older than T_P;
//! 3. in every other buffer look for an entry within t_max of T_P; when all
//!    have one, P and those entries form a data frame;
//! 4. P leaves the depth buffer (matched or not);
//! 5. repeat while depth frames remain.
//!
//! Two additions a live system needs, both off the thesis' path: a depth
//! frame waits (step 3 neither matches nor drops) while some buffer has no
//! entry past T_P + t_max yet and the frame is younger than `max_wait`, since
//! the slower streams' entries for it may still be in flight; and
//! `trim_within_t_max` keeps entries up to t_max *before* T_P (the thesis'
//! step 2 discards them, so an RGB image 1 ms older than the depth frame can
//! never match; the default follows the thesis). Entries that arrive out of
//! order are put in timestamp order; an entry older than the last depth frame
//! already decided is late and dropped. Every drop is counted.

use std::collections::VecDeque;

/// Settings.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SyncConfig {
    /// Largest |t − T_P| of a match, seconds (default 0.02).
    pub t_max: f64,
    /// Entries per buffer; the oldest goes when it is full (default 64).
    pub capacity: usize,
    /// How long a depth frame waits for the other streams, seconds (default 0.1).
    pub max_wait: f64,
    /// Keep entries up to t_max older than T_P in step 2 (default false: the thesis).
    pub trim_within_t_max: bool,
}

impl Default for SyncConfig {
    fn default() -> Self {
        SyncConfig {
            t_max: 0.02,
            capacity: 64,
            max_wait: 0.1,
            trim_within_t_max: false,
        }
    }
}

/// A timestamped entry.
#[derive(Clone, Debug, PartialEq)]
pub struct Stamped<T> {
    /// Seconds, on the clock every sensor is stamped with.
    pub t: f64,
    pub data: T,
}

/// A depth frame with one entry from every other buffer.
#[derive(Clone, Debug, PartialEq)]
pub struct DataFrame<P, S> {
    pub primary: Stamped<P>,
    /// One per secondary stream, in the order the streams were declared.
    pub secondary: Vec<Stamped<S>>,
}

/// What was dropped, and why.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SyncStats {
    pub matched: u64,
    /// Depth frames with no entry within t_max in some stream.
    pub unmatched: u64,
    /// Entries pushed out of a full buffer, all streams.
    pub overflow: u64,
    /// Entries older than a depth frame already decided.
    pub late: u64,
    /// Entries with a timestamp that is not finite.
    pub bad_timestamp: u64,
}

/// The synchroniser: primary entries of type P, secondary of type S (an
/// enum of the other sensors' data, say).
#[derive(Debug)]
pub struct FrameSync<P, S> {
    cfg: SyncConfig,
    primary: VecDeque<Stamped<P>>,
    secondary: Vec<VecDeque<Stamped<S>>>,
    decided_until: f64,
    pub stats: SyncStats,
}

fn insert_sorted<T>(buf: &mut VecDeque<Stamped<T>>, e: Stamped<T>, capacity: usize, overflow: &mut u64) {
    let at = buf.iter().rposition(|x| x.t <= e.t).map_or(0, |i| i + 1);
    buf.insert(at, e);
    while buf.len() > capacity.max(1) {
        buf.pop_front();
        *overflow += 1;
    }
}

impl<P, S: Clone> FrameSync<P, S> {
    /// A synchroniser with `streams` secondary streams.
    pub fn new(cfg: SyncConfig, streams: usize) -> Self {
        FrameSync {
            cfg,
            primary: VecDeque::new(),
            secondary: (0..streams).map(|_| VecDeque::new()).collect(),
            decided_until: f64::NEG_INFINITY,
            stats: SyncStats::default(),
        }
    }

    /// A depth frame arrives.
    pub fn push_primary(&mut self, t: f64, data: P) {
        if !t.is_finite() {
            self.stats.bad_timestamp += 1;
        } else if t <= self.decided_until {
            self.stats.late += 1;
        } else {
            insert_sorted(
                &mut self.primary,
                Stamped { t, data },
                self.cfg.capacity,
                &mut self.stats.overflow,
            );
        }
    }

    /// An entry of secondary stream `stream` arrives (an unknown stream is counted as bad).
    pub fn push(&mut self, stream: usize, t: f64, data: S) {
        let lo = if self.cfg.trim_within_t_max {
            self.decided_until - self.cfg.t_max
        } else {
            self.decided_until
        };
        if !t.is_finite() || stream >= self.secondary.len() {
            self.stats.bad_timestamp += 1;
        } else if t < lo {
            self.stats.late += 1;
        } else {
            insert_sorted(
                &mut self.secondary[stream],
                Stamped { t, data },
                self.cfg.capacity,
                &mut self.stats.overflow,
            );
        }
    }

    /// Entries waiting in stream `stream` (`None`: the depth buffer).
    pub fn pending(&self, stream: Option<usize>) -> usize {
        match stream {
            None => self.primary.len(),
            Some(s) => self.secondary.get(s).map_or(0, |b| b.len()),
        }
    }

    /// Steps 1-5 at time `now`: the data frames that can be decided.
    pub fn poll(&mut self, now: f64) -> Vec<DataFrame<P, S>> {
        let mut out = Vec::new();
        while let Some(tp) = self.primary.front().map(|p| p.t) {
            // Step 2.
            let lo = if self.cfg.trim_within_t_max {
                tp - self.cfg.t_max
            } else {
                tp
            };
            for b in &mut self.secondary {
                while b.front().is_some_and(|e| e.t < lo) {
                    b.pop_front();
                }
            }
            // Step 3: the nearest entry within t_max in each stream.
            let mut picks = Vec::with_capacity(self.secondary.len());
            let mut waiting = false;
            for b in &self.secondary {
                let best = b
                    .iter()
                    .enumerate()
                    .filter(|(_, e)| (e.t - tp).abs() <= self.cfg.t_max)
                    .min_by(|a, c| (a.1.t - tp).abs().total_cmp(&(c.1.t - tp).abs()));
                match best {
                    Some((i, _)) => picks.push(Some(i)),
                    None => {
                        // Something may still arrive unless the stream is past the window.
                        let past = b.back().is_some_and(|e| e.t > tp + self.cfg.t_max);
                        waiting |= !past;
                        picks.push(None);
                    }
                }
            }
            let complete = picks.iter().all(Option::is_some);
            if !complete && waiting && now - tp < self.cfg.max_wait {
                break;
            }
            // Step 4.
            let p = self.primary.pop_front().expect("front checked above"); // ok: the loop saw a front
            self.decided_until = tp;
            if complete {
                let secondary = picks
                    .iter()
                    .zip(&self.secondary)
                    .map(|(i, b)| b[i.expect("complete")].clone()) // ok: every pick is Some when complete
                    .collect();
                self.stats.matched += 1;
                out.push(DataFrame { primary: p, secondary });
            } else {
                self.stats.unmatched += 1;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sync() -> FrameSync<u32, &'static str> {
        FrameSync::new(SyncConfig::default(), 2)
    }

    #[test]
    fn matches_each_depth_frame_to_the_nearest_entries() {
        let mut s = sync();
        // RGB at 50 fps, encoder at 80 Hz, depth at 30 fps (thesis rates).
        for k in 0..10 {
            s.push(0, 0.001 + k as f64 / 50.0, "rgb");
            s.push(1, 0.002 + k as f64 / 80.0, "enc");
        }
        s.push_primary(0.0, 0);
        s.push_primary(1.0 / 30.0, 1);
        let f = s.poll(0.2);
        assert_eq!(f.len(), 2);
        assert_eq!(f[0].secondary[0].t, 0.001);
        assert_eq!(f[0].secondary[1].t, 0.002);
        // Frame 1 at 33.3 ms: RGB at 41 ms (the one at 21 ms is older than T_P: trimmed by
        // step 2), encoder at 39.5 ms.
        assert!((f[1].secondary[0].t - 0.041).abs() < 1e-12, "{:?}", f[1]);
        assert!((f[1].secondary[1].t - 0.0395).abs() < 1e-12, "{:?}", f[1]);
        assert_eq!(s.stats.matched, 2);
    }

    #[test]
    fn step_two_discards_entries_before_the_depth_frame_unless_asked() {
        let mut s = sync();
        s.push(0, 0.099, "rgb");
        s.push(1, 0.100, "enc");
        s.push(0, 0.200, "rgb");
        s.push(1, 0.200, "enc");
        s.push_primary(0.1, 7);
        // The thesis' trim removes the RGB image 1 ms before T_P: no match, dropped.
        assert!(s.poll(1.0).is_empty());
        assert_eq!(s.stats.unmatched, 1);
        let mut k = FrameSync::new(
            SyncConfig {
                trim_within_t_max: true,
                ..Default::default()
            },
            2,
        );
        k.push(0, 0.099, "rgb");
        k.push(1, 0.100, "enc");
        k.push_primary(0.1, 7);
        let f = k.poll(1.0);
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].secondary[0].t, 0.099);
    }

    #[test]
    fn a_missing_entry_waits_then_drops() {
        let mut s = sync();
        s.push(0, 0.101, "rgb");
        s.push_primary(0.1, 1);
        // The encoder has nothing yet: wait while younger than max_wait.
        assert!(s.poll(0.15).is_empty());
        assert_eq!(s.pending(None), 1);
        // It arrives late but within t_max of T_P: matched.
        s.push(1, 0.105, "enc");
        assert_eq!(s.poll(0.16).len(), 1);
        // Next frame: the encoder never answers; dropped after max_wait.
        s.push(0, 0.201, "rgb");
        s.push_primary(0.2, 2);
        assert!(s.poll(0.25).is_empty());
        assert_eq!(s.stats.unmatched, 0);
        assert!(s.poll(0.31).is_empty());
        assert_eq!(s.stats.unmatched, 1);
        assert_eq!(s.pending(None), 0);
    }

    #[test]
    fn a_stream_past_the_window_drops_at_once() {
        let mut s = sync();
        s.push(0, 0.101, "rgb");
        s.push(1, 0.150, "enc"); // past T_P + t_max: nothing for this frame will come
        s.push_primary(0.1, 1);
        assert!(s.poll(0.1).is_empty());
        assert_eq!(s.stats.unmatched, 1);
    }

    #[test]
    fn out_of_order_late_and_bad_entries() {
        let mut s = sync();
        s.push(0, 0.31, "rgb-b");
        s.push(0, 0.30, "rgb-a"); // out of order: sorted in
        s.push(1, 0.305, "enc");
        s.push_primary(0.3, 3);
        s.push_primary(f64::NAN, 9);
        let f = s.poll(0.3);
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].secondary[0].data, "rgb-a");
        // Older than the decided frame: late.
        s.push(0, 0.2, "old");
        s.push_primary(0.25, 4);
        s.push(5, 0.4, "no such stream");
        assert_eq!(s.stats.late, 2);
        assert_eq!(s.stats.bad_timestamp, 2);
    }

    #[test]
    fn full_buffers_drop_their_oldest() {
        let mut s: FrameSync<u32, u32> = FrameSync::new(
            SyncConfig {
                capacity: 3,
                ..Default::default()
            },
            1,
        );
        for k in 0..5 {
            s.push(0, k as f64, k);
        }
        assert_eq!(s.pending(Some(0)), 3);
        assert_eq!(s.stats.overflow, 2);
    }
}
