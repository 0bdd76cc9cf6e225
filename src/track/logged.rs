//! A motion controller that remembers the commands it passed on and what
//! each got back (a recording's `/asparagus/arm`); the polls (position, in
//! motion) pass through unlogged.

use super::motion::MotionController;
use crate::error::Result;

/// `inner`, with a log of its commands when `logging` is on.
pub struct Logged<M> {
    pub inner: M,
    pub logging: bool,
    /// (command, reply) since the last [`Logged::take`].
    log: Vec<(String, String)>,
}

impl<M: MotionController> Logged<M> {
    pub fn new(inner: M, logging: bool) -> Self {
        Logged {
            inner,
            logging,
            log: Vec::new(),
        }
    }

    fn note(&mut self, cmd: impl FnOnce() -> String, r: &Result<()>) {
        if self.logging {
            let reply = match r {
                Ok(()) => "ok".to_string(),
                Err(e) => format!("error: {e}"),
            };
            self.log.push((cmd(), reply));
        }
    }
}

impl<M: MotionController> MotionController for Logged<M> {
    fn move_to(&mut self, target: [f64; 3]) -> Result<()> {
        let r = self.inner.move_to(target);
        self.note(
            || format!("move_to {:.4} {:.4} {:.4}", target[0], target[1], target[2]),
            &r,
        );
        r
    }
    fn position(&mut self) -> Result<[f64; 3]> {
        self.inner.position()
    }
    fn in_motion(&mut self) -> Result<bool> {
        self.inner.in_motion()
    }
    fn set_output(&mut self, bit: u8, on: bool) -> Result<()> {
        let r = self.inner.set_output(bit, on);
        self.note(|| format!("set_output {bit} {}", if on { "on" } else { "off" }), &r);
        r
    }
    fn stop(&mut self) -> Result<()> {
        let r = self.inner.stop();
        self.note(|| "stop".into(), &r);
        r
    }
    fn abort(&mut self) -> Result<()> {
        let r = self.inner.abort();
        self.note(|| "abort".into(), &r);
        r
    }
    fn take_log(&mut self) -> Vec<(String, String)> {
        std::mem::take(&mut self.log)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::arm::SimRails;
    use crate::track::motion::RailsConfig;

    #[test]
    fn commands_are_logged_with_their_replies_and_polls_are_not() {
        let mut m = Logged::new(SimRails::new(RailsConfig::default()), true);
        m.move_to([0.5, 0.0, 0.1]).unwrap();
        assert!(m.move_to([9.0, 0.0, 0.0]).is_err());
        m.position().unwrap();
        m.set_output(1, true).unwrap();
        let log = m.take_log();
        assert_eq!(log.len(), 3, "{log:?}");
        assert_eq!(log[0], ("move_to 0.5000 0.0000 0.1000".into(), "ok".into()));
        assert!(
            log[1].1.starts_with("error: ") && log[1].1.contains("outside"),
            "{log:?}"
        );
        assert_eq!(log[2].0, "set_output 1 on");
        assert!(m.take_log().is_empty());
        let mut quiet = Logged::new(SimRails::new(RailsConfig::default()), false);
        quiet.stop().unwrap();
        assert!(quiet.take_log().is_empty());
    }
}
