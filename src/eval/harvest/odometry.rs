//! The engine's world frame against the truth's under odometry error: per
//! frame, where the camera truly was and where the encoder put it. The
//! register's base points and the arm's grips are in the engine's frame;
//! scoring moves them into the truth's by the odometry error of the frame
//! they come from.

/// Per frame: its time, the camera's true x and the encoder's x.
#[derive(Clone, Debug, Default)]
pub struct OdometryLog {
    t: Vec<f64>,
    x: Vec<f64>,
    x_hat: Vec<f64>,
}

impl OdometryLog {
    /// Frames must come in time order, the encoder's x not decreasing.
    pub fn push(&mut self, t: f64, x: f64, x_hat: f64) {
        self.t.push(t);
        self.x.push(x);
        self.x_hat.push(x_hat);
    }

    fn error(&self, i: usize) -> f64 {
        self.x_hat[i] - self.x[i]
    }

    /// The encoder's x minus the true x at the last frame at or before `t`
    /// (the first frame's before it; 0 with no frames).
    pub fn error_at_time(&self, t: f64) -> f64 {
        let i = self.t.partition_point(|&ti| ti <= t);
        if self.t.is_empty() {
            0.0
        } else {
            self.error(i.saturating_sub(1))
        }
    }

    /// The mean odometry error over the frames whose encoder x `seen` takes
    /// (the frames a base point was in view), if any.
    pub fn mean_error_where(&self, seen: impl Fn(f64) -> bool) -> Option<f64> {
        let (mut sum, mut n) = (0.0, 0usize);
        for i in 0..self.t.len() {
            if seen(self.x_hat[i]) {
                sum += self.error(i);
                n += 1;
            }
        }
        (n > 0).then(|| sum / n as f64)
    }

    /// The odometry error of the first frame whose encoder x reached `x_hat`
    /// (the last frame's if none did): the frame in which a point `ahead`
    /// metres in front of the camera at engine x `x_hat + ahead` was in the
    /// middle of the view.
    pub fn error_at_engine_x(&self, x_hat: f64) -> f64 {
        let i = self.x_hat.partition_point(|&x| x < x_hat);
        if self.t.is_empty() {
            0.0
        } else {
            self.error(i.min(self.t.len() - 1))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_by_time_and_by_engine_position() {
        let mut log = OdometryLog::default();
        assert_eq!(log.error_at_time(1.0), 0.0);
        assert_eq!(log.error_at_engine_x(1.0), 0.0);
        // The encoder over-reads by 1 % of the travel.
        for k in 0..=10 {
            let x = 0.1 * k as f64;
            log.push(k as f64, x, 1.01 * x);
        }
        let e = |k: usize| 0.001 * k as f64;
        assert!((log.error_at_time(3.0) - e(3)).abs() < 1e-12);
        assert!((log.error_at_time(3.99) - e(3)).abs() < 1e-12);
        assert!((log.error_at_time(-1.0) - e(0)).abs() < 1e-12);
        assert!((log.error_at_time(99.0) - e(10)).abs() < 1e-12);
        // Frame 5's encoder x reaches itself, not a hair more.
        let x5 = 1.01 * (0.1 * 5.0);
        assert!((log.error_at_engine_x(x5) - e(5)).abs() < 1e-12);
        assert!((log.error_at_engine_x(x5 + 1e-9) - e(6)).abs() < 1e-12);
        assert!((log.error_at_engine_x(50.0) - e(10)).abs() < 1e-12);
        // Frames 2, 3 and 4 (encoder x 0.202 to 0.404).
        let m = log.mean_error_where(|x| (0.2..0.41).contains(&x)).unwrap();
        assert!((m - e(3)).abs() < 1e-12, "{m}");
        assert_eq!(log.mean_error_where(|_| false), None);
    }
}
