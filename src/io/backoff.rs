//! When to try a lost device again: waits that double from `min` to `max`
//! after each failed attempt, and start again from `min` after a success.

use std::time::{Duration, Instant};

#[derive(Clone, Debug)]
pub struct Backoff {
    min: Duration,
    max: Duration,
    wait: Duration,
    next: Option<Instant>,
    /// Failed attempts since the last success.
    pub attempts: u32,
}

impl Backoff {
    pub fn new(min: Duration, max: Duration) -> Self {
        let max = max.max(min);
        Backoff {
            min,
            max,
            wait: min,
            next: None,
            attempts: 0,
        }
    }

    /// How long until the next attempt is due (zero when it is due now).
    pub fn due_in(&self, now: Instant) -> Duration {
        self.next.map_or(Duration::ZERO, |t| t.saturating_duration_since(now))
    }

    /// An attempt failed at `now`: the next waits twice as long, up to `max`.
    /// Returns the wait before it.
    pub fn failed(&mut self, now: Instant) -> Duration {
        let wait = self.wait;
        self.next = Some(now + wait);
        self.wait = (self.wait * 2).min(self.max);
        self.attempts += 1;
        wait
    }

    /// An attempt succeeded: the next failure waits `min` again.
    pub fn succeeded(&mut self) {
        self.wait = self.min;
        self.next = None;
        self.attempts = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waits_double_up_to_the_cap_and_reset_on_success() {
        let ms = Duration::from_millis;
        let mut b = Backoff::new(ms(250), ms(1000));
        let t = Instant::now();
        assert_eq!(b.due_in(t), Duration::ZERO);
        assert_eq!(b.failed(t), ms(250));
        assert_eq!(b.due_in(t), ms(250));
        assert_eq!(b.due_in(t + ms(300)), Duration::ZERO);
        assert_eq!(b.failed(t), ms(500));
        assert_eq!(b.failed(t), ms(1000));
        assert_eq!(b.failed(t), ms(1000));
        assert_eq!(b.attempts, 4);
        b.succeeded();
        assert_eq!((b.attempts, b.due_in(t)), (0, Duration::ZERO));
        assert_eq!(b.failed(t), ms(250));
    }
}
