//! Where a run's time goes: per-frame durations kept as a log-spaced
//! histogram (1 % bins from 1 µs to 1000 s), so a run of any length reports
//! its median and p99 in fixed memory.

use serde::Serialize;

/// Bins per factor of ten (1 % wide: 10^(1/230) ≈ 1.01).
const PER_DECADE: f64 = 230.0;
/// From 1 µs (10^-3 ms) to 1000 s (10^6 ms).
const LOW_LOG10: f64 = -3.0;
const BINS: usize = (9.0 * PER_DECADE) as usize + 1;

/// Durations in milliseconds, binned.
#[derive(Clone, Debug)]
pub struct Histogram {
    counts: Vec<u64>,
    n: u64,
    max: f64,
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram {
            counts: vec![0; BINS],
            n: 0,
            max: 0.0,
        }
    }
}

/// A stage's time per frame, milliseconds (within 1 %).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Quantiles {
    pub median: f64,
    pub p99: f64,
    pub max: f64,
    pub frames: u64,
}

impl Histogram {
    /// One duration, milliseconds (below 1 µs counts as 1 µs; NaN is ignored).
    pub fn record(&mut self, ms: f64) {
        if ms.is_nan() {
            return;
        }
        let b = ((ms.max(1e-3).log10() - LOW_LOG10) * PER_DECADE).floor();
        self.counts[(b.max(0.0) as usize).min(BINS - 1)] += 1;
        self.n += 1;
        self.max = self.max.max(ms);
    }

    /// The median, p99 and maximum so far (zeros before the first).
    pub fn quantiles(&self) -> Quantiles {
        Quantiles {
            median: self.quantile(0.5),
            p99: self.quantile(0.99),
            max: self.max,
            frames: self.n,
        }
    }

    /// The q-quantile: the upper edge of the bin holding the ⌈q·n⌉-th duration.
    fn quantile(&self, q: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let rank = ((q * self.n as f64).ceil() as u64).clamp(1, self.n);
        let mut seen = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                let edge = 10f64.powf(LOW_LOG10 + (b + 1) as f64 / PER_DECADE);
                return edge.min(self.max);
            }
        }
        self.max
    }
}

/// The loop's time per frame, stage by stage.
#[derive(Clone, Debug, Default)]
pub struct LoopTimes {
    /// Getting the frame once it is due (rendering it, for the simulator),
    /// skips included; not the wait for a frame not yet due.
    pub source: Histogram,
    /// Reading the wheel encoder.
    pub encoder: Histogram,
    /// The detector, when it runs in the loop.
    pub detector: Histogram,
    /// The engine: perception, the register, and the arm's ticks.
    pub engine: Histogram,
}

/// [`LoopTimes`] as the run's report gives them.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TimeReport {
    pub source: Quantiles,
    pub encoder: Quantiles,
    /// `None` when the detector ran on its own thread (or there was none).
    pub detector: Option<Quantiles>,
    pub engine: Quantiles,
}

impl LoopTimes {
    pub fn report(&self) -> TimeReport {
        TimeReport {
            source: self.source.quantiles(),
            encoder: self.encoder.quantiles(),
            detector: (self.detector.n > 0).then(|| self.detector.quantiles()),
            engine: self.engine.quantiles(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_within_a_percent_and_memory_is_fixed() {
        let mut h = Histogram::default();
        for k in 1..=1000 {
            h.record(k as f64 * 0.01); // 0.01 .. 10 ms
        }
        let q = h.quantiles();
        assert!((q.median / 5.0 - 1.0).abs() < 0.011, "{q:?}");
        assert!((q.p99 / 9.9 - 1.0).abs() < 0.011, "{q:?}");
        assert_eq!((q.max, q.frames), (10.0, 1000));
        for _ in 0..100_000 {
            h.record(3.0);
        }
        assert_eq!(h.counts.len(), BINS, "no growth");
        assert!((h.quantiles().median / 3.0 - 1.0).abs() < 0.011);
        h.record(f64::NAN);
        h.record(1e12);
        h.record(0.0);
        assert_eq!(h.quantiles().frames, 101_002);
        assert_eq!(Histogram::default().quantiles(), Quantiles::default());
    }
}
