//! Ground-speed regulation (thesis section 6.2, lines ~8819-8840: at a
//! constant ground speed the arm lost the spears it could not reach in
//! time; a vehicle that slows down for its targets would harvest more).
//!
//! Each tick the engine asks [`command`] for a ground speed: of the speeds
//! from `max_speed` down to `min_speed`, the fastest at which the scheduler's
//! own cycle plan ([`schedule::plan_cycle`]) completes as many of the known
//! targets ahead as any slower speed does. The vehicle follows through a
//! [`GroundSpeed`] (the simulator's row in `eval harvest`; a Galil analog
//! output on a harvester), with its own acceleration limit, which the plan
//! allows for: a spear comes nearer by the distance the vehicle covers
//! while it slows down.
//!
//! The floor `min_speed` is above zero because the grip needs the spear to
//! come towards the end-effector (the down and grab thresholds of eqs.
//! 5.1-5.3 are distances the spear still has to travel).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::arm::{ArmConfig, ArmState};
use super::schedule;
use crate::error::Result;

/// How the ground speed is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum SpeedControl {
    /// The vehicle keeps its own speed (the thesis' trials); nothing is commanded.
    Constant,
    /// The engine commands a speed each tick from the targets ahead.
    Adaptive,
}

impl std::str::FromStr for SpeedControl {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "constant" => Ok(SpeedControl::Constant),
            "adaptive" => Ok(SpeedControl::Adaptive),
            _ => Err(format!("speed control {s:?}: expected constant or adaptive")),
        }
    }
}

/// The `[ground_speed]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct GroundSpeedConfig {
    /// "constant" (default: the vehicle keeps its own speed) or "adaptive".
    pub control: SpeedControl,
    /// The fastest speed commanded, m/s (default 0.7, the thesis' fastest trial).
    pub max_speed: f64,
    /// The slowest, m/s: the spear must keep coming towards the jaws
    /// (assumed 0.05).
    pub min_speed: f64,
    /// The vehicle's acceleration limit, m/s², both ways (assumed 0.5).
    pub accel: f64,
    /// Targets ahead planned for, nearest first (default 6).
    pub horizon: usize,
    /// Step between the speeds tried, m/s (default 0.025).
    pub step: f64,
}

impl Default for GroundSpeedConfig {
    fn default() -> Self {
        GroundSpeedConfig {
            control: SpeedControl::Constant,
            max_speed: 0.7,
            min_speed: 0.05,
            accel: 0.5,
            horizon: 6,
            step: 0.025,
        }
    }
}

impl GroundSpeedConfig {
    /// Every field in range.
    pub fn validate(&self) -> Result<()> {
        use crate::check;
        check::range("ground_speed", "max_speed", self.max_speed, 0.01, 3.0)?;
        check::range("ground_speed", "min_speed", self.min_speed, 0.01, self.max_speed)?;
        check::positive("ground_speed", "accel", self.accel)?;
        check::range("ground_speed", "horizon", self.horizon, 1, 8)?;
        check::range("ground_speed", "step", self.step, 0.001, 1.0)
    }
}

/// A vehicle that takes a ground speed command, m/s.
pub trait GroundSpeed {
    fn command(&mut self, speed: f64) -> Result<()>;
}

/// What the planner knows at a tick.
#[derive(Clone, Debug)]
pub struct Situation<'a> {
    /// Qualifying targets, (x, y) in the Base Link frame now.
    pub targets: &'a [(f64, f64)],
    /// The target the arm is on now, if any (in `targets` too).
    pub current: Option<(f64, f64)>,
    /// Seconds before the arm can start a cycle on something else (a grip
    /// closing, the lift and drop-off), 0 when it is idle or approaching.
    pub busy_for: f64,
    /// Where the end-effector is, or is going (x, y, Base Link).
    pub from: (f64, f64),
    /// The vehicle's speed now, m/s.
    pub speed_now: f64,
}

/// Seconds before the arm in `state` at time `t` is free to start a new
/// cycle, as far as that is known without its target (0: free, or waiting
/// on a target whose cycle [`command`] plans from scratch). An approach
/// still has until `move_ends` to reach its down position: the plan starts
/// there, so that a faster vehicle does not bring the spear past it first.
pub fn busy_for(state: &ArmState, t: f64, arm: &ArmConfig, move_ends: Option<f64>) -> f64 {
    let lift = schedule::move_time(arm.z_down, arm.rails.speed[2], arm.rails.accel[2]);
    match state {
        ArmState::Approach { .. } => move_ends.map_or(0.0, |e| (e - t).max(0.0)),
        ArmState::Grabbing { closes, .. } => (closes - t).max(0.0) + lift.max(arm.t_drop),
        ArmState::DropOff { until } if until.is_finite() => (until - t).max(0.0).max(lift),
        ArmState::DropOff { .. } => lift,
        _ => 0.0,
    }
}

/// How many of `s.targets` (nearest first, at most `cfg.horizon`) the arm
/// completes at a constant `v`, after slowing from `s.speed_now`.
pub fn completed(cfg: &GroundSpeedConfig, arm: &ArmConfig, s: &Situation, v: f64) -> usize {
    // While the vehicle slows from speed_now to v, it covers this much more
    // than it would at v: the spears are nearer by it.
    let overshoot = if s.speed_now > v {
        (s.speed_now - v).powi(2) / (2.0 * cfg.accel)
    } else {
        0.0
    };
    let mut order: Vec<(f64, f64)> = s.targets.to_vec();
    order.sort_by(|a, b| a.0.total_cmp(&b.0));
    if let Some(c) = s.current {
        // The target in hand comes first, whatever else is nearer.
        if let Some(i) = order.iter().position(|t| *t == c) {
            order.remove(i);
        }
        order.insert(0, c);
    }
    order.truncate(cfg.horizon);
    let (mut tau, mut at, mut done) = (s.busy_for, s.from, 0);
    for (x, y) in order {
        if let Some((end, xr, yr)) = schedule::plan_cycle(arm, v, tau, at, (x - overshoot, y)) {
            done += 1;
            tau = end;
            at = (xr, yr);
        }
    }
    done
}

/// The speed to command: the fastest of `max_speed`, `max_speed - step`, …,
/// `min_speed` that completes as many targets as the slowest does.
pub fn command(cfg: &GroundSpeedConfig, arm: &ArmConfig, s: &Situation) -> f64 {
    let floor = completed(cfg, arm, s, cfg.min_speed);
    let steps = ((cfg.max_speed - cfg.min_speed) / cfg.step).floor() as usize;
    (0..=steps)
        .map(|i| cfg.max_speed - i as f64 * cfg.step)
        .find(|&v| v > cfg.min_speed && completed(cfg, arm, s, v) >= floor)
        .unwrap_or(cfg.min_speed)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn situation(targets: &[(f64, f64)], speed_now: f64) -> Situation<'_> {
        Situation {
            targets,
            current: None,
            busy_for: 0.0,
            from: (0.0, 0.0),
            speed_now,
        }
    }

    #[test]
    fn no_targets_full_speed() {
        let (cfg, arm) = (GroundSpeedConfig::default(), ArmConfig::default());
        assert_eq!(command(&cfg, &arm, &situation(&[], 0.7)), cfg.max_speed);
    }

    #[test]
    fn a_close_cluster_of_targets_slows_the_vehicle() {
        let (cfg, arm) = (GroundSpeedConfig::default(), ArmConfig::default());
        // Four spears 5 cm apart at the rails' front, across the row.
        let t = [(1.0, -0.2), (1.05, 0.2), (1.1, -0.2), (1.15, 0.2)];
        let s = situation(&t, 0.7);
        let v = command(&cfg, &arm, &s);
        assert!(v < 0.3, "{v}");
        // Every one of them is planned at the speed chosen, and the next step up loses one.
        let n = completed(&cfg, &arm, &s, v);
        assert_eq!(n, completed(&cfg, &arm, &s, cfg.min_speed));
        assert_eq!(n, 4);
        assert!(completed(&cfg, &arm, &s, v + cfg.step) < n);
    }

    #[test]
    fn one_target_ahead_keeps_speed_where_it_can() {
        let (cfg, arm) = (GroundSpeedConfig::default(), ArmConfig::default());
        let t = [(1.1, 0.0)];
        let v = command(&cfg, &arm, &situation(&t, 0.7));
        assert_eq!(completed(&cfg, &arm, &situation(&t, 0.7), v), 1);
        assert!(v >= 0.5, "{v}");
    }

    #[test]
    fn the_slowdown_distance_counts() {
        let (cfg, arm) = (GroundSpeedConfig::default(), ArmConfig::default());
        // A spear just inside the rails' back: at 0.7 m/s now, slowing takes
        // it past; from rest it is still reachable at the floor speed.
        let t = [(0.18, 0.25)];
        let fast = completed(&cfg, &arm, &situation(&t, 0.7), cfg.min_speed);
        let slow = completed(&cfg, &arm, &situation(&t, cfg.min_speed), cfg.min_speed);
        assert_eq!((fast, slow), (0, 1));
    }

    #[test]
    fn a_busy_arm_plans_after_its_drop_off() {
        let (cfg, arm) = (GroundSpeedConfig::default(), ArmConfig::default());
        let t = [(0.35, 0.2)];
        let mut s = situation(&t, 0.3);
        assert_eq!(completed(&cfg, &arm, &s, 0.3), 1);
        s.busy_for = busy_for(&ArmState::DropOff { until: 2.0 }, 0.0, &arm, None);
        assert!(s.busy_for >= 2.0);
        assert_eq!(completed(&cfg, &arm, &s, 0.3), 0);
        assert!(command(&cfg, &arm, &s) < 0.3);
    }

    #[test]
    fn an_approach_under_way_holds_the_vehicle_back() {
        let (cfg, arm) = (GroundSpeedConfig::default(), ArmConfig::default());
        // The arm is on its way to a down position 0.3 m behind the spear
        // and arrives in 0.8 s; planned as if it were there, the vehicle
        // could go faster than the approach allows.
        let approach = ArmState::Approach { id: 1 };
        assert_eq!(busy_for(&approach, 1.0, &arm, Some(1.8)), 0.8);
        assert_eq!(busy_for(&approach, 2.0, &arm, Some(1.8)), 0.0);
        let t = [(0.6, 0.0)];
        let mut s = situation(&t, 0.3);
        s.current = Some(t[0]);
        s.from = (0.3, 0.0);
        let there = command(&cfg, &arm, &s);
        s.busy_for = busy_for(&approach, 1.0, &arm, Some(1.8));
        let on_the_way = command(&cfg, &arm, &s);
        assert!(on_the_way < there, "{on_the_way} against {there}");
        assert_eq!(completed(&cfg, &arm, &s, on_the_way), 1);
    }

    #[test]
    fn the_section_is_checked() {
        let mut c = GroundSpeedConfig::default();
        assert!(c.validate().is_ok());
        c.min_speed = 0.8;
        assert!(c.validate().unwrap_err().to_string().contains("min_speed"));
        c = GroundSpeedConfig {
            accel: 0.0,
            ..Default::default()
        };
        assert!(c.validate().is_err());
        assert_eq!("adaptive".parse::<SpeedControl>(), Ok(SpeedControl::Adaptive));
        assert!("fast".parse::<SpeedControl>().is_err());
    }
}
