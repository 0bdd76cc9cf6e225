//! The arm coordinator (thesis section 5.3, lines ~7140-7230): a state
//! machine that takes a target from the asparagus register, moves the rails
//! to the down position X_r (eqs. 5.1-5.2), waits for the spear to come
//! within d_d, moves down, grips at d_g + V t_g (eq. 5.3), drops the spear
//! off and starts again — driving any [`MotionController`] (the Galil client
//! on a harvester, [`SimRails`] in `eval harvest`).
//!
//! Frames: the Base Link origin is the end-effector's home (thesis section
//! 4.3.4); x points along the row in the direction of travel, y across, z
//! down into the bed. The camera mount sits `camera_ahead` metres ahead of
//! the Base Link along x. World x of the Base Link = robot x − camera_ahead,
//! where robot x is the depth camera's world x from odometry.

use serde::{Deserialize, Serialize};

use super::motion::{MotionController, RailsConfig};
use super::register::Register;
use super::schedule::{self, Strategy};
use crate::error::Result;

/// The `[arm]` section (RHS-2; values the thesis does not give are assumptions).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ArmConfig {
    /// The rails: speeds, accelerations and the workspace. Read from the
    /// file's `[galil]` and `[workspace]` sections ([`crate::track::motion::GalilConfig`]).
    #[serde(skip)]
    #[schemars(skip)]
    pub rails: RailsConfig,
    /// Camera mount ahead of the arm's home along x, metres (assumed 1.2).
    pub camera_ahead: f64,
    /// d_d: margin by which the spear is still beyond the grip point when
    /// the end-effector is down, metres (assumed 0.03; see [`ArmConfig::d_down`]).
    pub d_d: f64,
    /// d_g: the grip closes with the spear this far ahead of the end-effector reference, metres (assumed 0.02).
    pub d_g: f64,
    /// t_g: pneumatic grasp time, seconds (assumed 0.15).
    pub t_g: f64,
    /// z of the down position, metres (assumed 0.25).
    pub z_down: f64,
    /// Drop-off time after the lift, seconds (assumed 0.4).
    pub t_drop: f64,
    /// Output bit of the gripper (from `[galil] grip_bit`).
    #[serde(skip)]
    #[schemars(skip)]
    pub grip_bit: u8,
    /// Cycle time T_cy of the exclusion zone (eq. 4.6), seconds (assumed 1.5).
    pub t_cy: f64,
    /// Safety factor d_f of the exclusion zone (eq. 4.6; assumed 1.2).
    pub d_f: f64,
    /// Which target comes next: "thesis" (the lowest qualifying ID, with the
    /// exclusion zone) or "lookahead" (default "thesis").
    pub strategy: Strategy,
    /// A move still running this long past its trapezoid's own duration is
    /// a fault, seconds (from `[galil] motion_timeout_s`).
    #[serde(skip)]
    #[schemars(skip)]
    pub motion_timeout_s: f64,
}

impl ArmConfig {
    /// Every field in range (section `[arm]`, and the `[galil]` and
    /// `[workspace]` values copied in).
    pub fn validate(&self) -> Result<()> {
        use crate::check;
        for (field, v) in [
            ("camera_ahead", self.camera_ahead),
            ("d_d", self.d_d),
            ("d_g", self.d_g),
            ("z_down", self.z_down),
        ] {
            check::finite("arm", field, v)?;
        }
        for (field, v) in [
            ("t_g", self.t_g),
            ("t_drop", self.t_drop),
            ("t_cy", self.t_cy),
            ("d_f", self.d_f),
        ] {
            check::non_negative("arm", field, v)?;
        }
        check::range("galil", "grip_bit", self.grip_bit, 0, 63)?;
        check::positive("galil", "motion_timeout_s", self.motion_timeout_s)?;
        self.rails.validate()
    }

    /// The down threshold at ground speed `v`: the spear must still be d_d
    /// beyond the grip point d_g + V t_g (eq. 5.3) when the end-effector is
    /// down, so the down move starts the distance it travels during the
    /// move earlier (AHR-2 made its thresholds functions of ground speed,
    /// thesis line ~7100).
    pub fn d_down(&self, v: f64) -> f64 {
        self.d_d
            + schedule::grab_offset(self.d_g, v, self.t_g)
            + v * schedule::move_time(self.z_down, self.rails.speed[2], self.rails.accel[2])
    }
}

impl Default for ArmConfig {
    fn default() -> Self {
        ArmConfig {
            rails: RailsConfig::default(),
            camera_ahead: 1.2,
            d_d: 0.03,
            d_g: 0.02,
            t_g: 0.15,
            z_down: 0.25,
            t_drop: 0.4,
            grip_bit: 1,
            t_cy: 1.5,
            d_f: 1.2,
            strategy: Strategy::Thesis,
            motion_timeout_s: 3.0,
        }
    }
}

/// Where the coordinator is.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum ArmState {
    /// Select a target.
    Idle,
    /// Moving in x and y to the down position.
    Approach { id: u64 },
    /// At X_r, waiting for the spear to come within d_d.
    WaitDown { id: u64 },
    /// Moving down.
    Down { id: u64 },
    /// Down, waiting for the spear to come within d_g + V t_g.
    WaitGrab { id: u64 },
    /// Grip commanded; closes at `closes`.
    Grabbing { id: u64, closes: f64 },
    /// Lifting and dropping off until `until`.
    DropOff { until: f64 },
}

/// A grip that closed: where the jaws were, in the world frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GripEvent {
    pub id: u64,
    pub t: f64,
    /// Jaw centre, world x and y.
    pub jaws: [f64; 2],
    /// The register's base estimate at the time.
    pub estimate: [f64; 3],
}

/// The coordinator.
#[derive(Debug)]
pub struct Arm {
    pub cfg: ArmConfig,
    pub state: ArmState,
    pub grips: Vec<GripEvent>,
    /// Targets given up (passed before the grip, or X_r outside the rails).
    pub aborted: u64,
    pub targets: u64,
    /// The last target sent (it passed the workspace check). Lifts and
    /// plunges keep its x and y rather than re-sending the position read
    /// back, which a controller reports quantised to encoder counts and can
    /// put a hair outside the workspace when the target was on its boundary.
    last_target: Option<[f64; 3]>,
    /// The tick's time, and when the move in progress must have ended
    /// (its trapezoid's duration plus `motion_timeout_s`).
    now: f64,
    deadline: Option<f64>,
}

impl Arm {
    pub fn new(cfg: ArmConfig) -> Self {
        Arm {
            cfg,
            state: ArmState::Idle,
            grips: Vec::new(),
            aborted: 0,
            targets: 0,
            last_target: None,
            now: 0.0,
            deadline: None,
        }
    }

    /// Send a move from `from` to `to` and set its deadline.
    fn send(&mut self, rails: &mut dyn MotionController, from: [f64; 3], to: [f64; 3]) -> Result<()> {
        rails.move_to(to)?;
        let r = &self.cfg.rails;
        let takes = (0..3)
            .map(|i| schedule::move_time(to[i] - from[i], r.speed[i], r.accel[i]))
            .fold(0.0, f64::max);
        self.deadline = Some(self.now + takes + self.cfg.motion_timeout_s);
        self.last_target = Some(to);
        Ok(())
    }

    /// Is the move still running? An error once it runs past its deadline.
    fn moving(&mut self, rails: &mut dyn MotionController) -> Result<bool> {
        let moving = rails.in_motion()?;
        match self.deadline {
            Some(d) if moving && self.now > d => Err(crate::error::Error::device(
                "rails",
                format!(
                    "motion timeout: the axes are still moving {:.2} s past the move's expected end plus {} s",
                    self.now - d + self.cfg.motion_timeout_s,
                    self.cfg.motion_timeout_s
                ),
            )),
            _ => Ok(moving),
        }
    }

    /// The target the arm is on (approaching, waiting, down or gripping).
    pub fn target(&self) -> Option<u64> {
        match self.state {
            ArmState::Approach { id }
            | ArmState::WaitDown { id }
            | ArmState::Down { id }
            | ArmState::WaitGrab { id }
            | ArmState::Grabbing { id, .. } => Some(id),
            ArmState::Idle | ArmState::DropOff { .. } => None,
        }
    }

    /// When the move last sent should end (its trapezoid from when it was
    /// sent), if one was sent.
    pub fn move_ends(&self) -> Option<f64> {
        self.deadline.map(|d| d - self.cfg.motion_timeout_s)
    }

    /// Where the end-effector was last sent (rail frame), if anywhere yet.
    pub fn heading(&self) -> Option<[f64; 3]> {
        self.last_target
    }

    /// World x of the Base Link.
    pub fn base_link_x(&self, robot_x: f64) -> f64 {
        robot_x - self.cfg.camera_ahead
    }

    /// Move z only: x and y stay at the last target sent (or where the
    /// rails are, before any target).
    fn move_z(&mut self, rails: &mut dyn MotionController, z: f64) -> Result<()> {
        let from = match self.last_target {
            Some(t) => t,
            None => rails.position()?,
        };
        self.send(rails, from, [from[0], from[1], z])
    }

    fn give_up(&mut self, id: u64, reg: &mut Register, rails: &mut dyn MotionController) -> Result<()> {
        if let Some(e) = reg.get_mut(id) {
            e.attainable = false;
        }
        self.aborted += 1;
        self.move_z(rails, 0.0)?;
        self.state = ArmState::DropOff {
            until: f64::NEG_INFINITY,
        };
        Ok(())
    }

    /// One tick at time `t` (seconds), with the robot (camera) at world x
    /// `robot_x` moving at `speed` m/s.
    pub fn step(
        &mut self,
        t: f64,
        robot_x: f64,
        speed: f64,
        reg: &mut Register,
        rails: &mut dyn MotionController,
    ) -> Result<()> {
        self.now = t;
        let bl = self.base_link_x(robot_x);
        let ws = self.cfg.rails.workspace.clone();
        // Spear `id` in the Base Link frame.
        let spear = |reg: &Register, id: u64| reg.get(id).map(|e| (e.base[0] - bl, e.base[1]));
        match self.state.clone() {
            ArmState::Idle => {
                let p = rails.position()?;
                let zone =
                    schedule::exclusion_zone(speed, self.cfg.t_cy, self.cfg.d_f, ws.max[1] - ws.min[1], ws.max[2]);
                let pick = match self.cfg.strategy {
                    Strategy::Thesis => schedule::select_thesis(reg),
                    Strategy::Lookahead => schedule::select_lookahead(reg, bl, speed, p, &self.cfg),
                };
                let Some(id) = pick else { return Ok(()) };
                let (xs, ys) = spear(reg, id).expect("selected from the register"); // ok: just picked from reg
                let x_r = schedule::down_position(
                    xs,
                    self.cfg.d_down(speed),
                    p[0],
                    self.cfg.rails.speed[0],
                    self.cfg.rails.accel[0],
                    speed,
                    schedule::move_time(ys - p[1], self.cfg.rails.speed[1], self.cfg.rails.accel[1]),
                    5,
                );
                // A spear still beyond the rails' front: wait for it there.
                let target = [x_r.min(ws.max[0]), ys, 0.0];
                if ws.check(target).is_err() {
                    // Out of reach: not attainable (thesis section 4.3.5, reason 1 or 2).
                    if let Some(e) = reg.get_mut(id) {
                        e.attainable = false;
                    }
                    return Ok(());
                }
                if self.cfg.strategy == Strategy::Thesis {
                    schedule::exclude_zone(reg, id, bl, zone);
                }
                self.targets += 1;
                self.send(rails, p, target)?;
                self.state = ArmState::Approach { id };
            }
            ArmState::Approach { id } => {
                if spear(reg, id).is_none() {
                    self.state = ArmState::DropOff { until: t };
                } else if !self.moving(rails)? {
                    self.state = ArmState::WaitDown { id };
                }
            }
            ArmState::WaitDown { id } => {
                let Some((xs, _)) = spear(reg, id) else {
                    self.state = ArmState::DropOff { until: t };
                    return Ok(());
                };
                let p = rails.position()?;
                if xs - p[0] < 0.0 {
                    return self.give_up(id, reg, rails);
                }
                if xs - p[0] <= self.cfg.d_down(speed) {
                    self.move_z(rails, self.cfg.z_down)?;
                    self.state = ArmState::Down { id };
                }
            }
            ArmState::Down { id } => {
                if !self.moving(rails)? {
                    self.state = ArmState::WaitGrab { id };
                }
            }
            ArmState::WaitGrab { id } => {
                let Some((xs, _)) = spear(reg, id) else {
                    return self.give_up(id, reg, rails);
                };
                let p = rails.position()?;
                if xs - p[0] < 0.0 {
                    return self.give_up(id, reg, rails);
                }
                if xs - p[0] <= schedule::grab_offset(self.cfg.d_g, speed, self.cfg.t_g) {
                    rails.set_output(self.cfg.grip_bit, true)?;
                    self.state = ArmState::Grabbing {
                        id,
                        closes: t + self.cfg.t_g,
                    };
                }
            }
            ArmState::Grabbing { id, closes } => {
                if t >= closes {
                    let p = rails.position()?;
                    let estimate = reg.get(id).map_or([f64::NAN; 3], |e| e.base);
                    self.grips.push(GripEvent {
                        id,
                        t,
                        jaws: [bl + p[0] + self.cfg.d_g, p[1]],
                        estimate,
                    });
                    if let Some(e) = reg.get_mut(id) {
                        e.harvested = true;
                        e.attainable = false;
                    }
                    self.move_z(rails, 0.0)?;
                    self.state = ArmState::DropOff {
                        until: t + self.cfg.t_drop,
                    };
                }
            }
            ArmState::DropOff { until } => {
                if t >= until && !self.moving(rails)? {
                    rails.set_output(self.cfg.grip_bit, false)?;
                    self.state = ArmState::Idle;
                }
            }
        }
        Ok(())
    }
}

/// One axis of [`SimRails`]: a rest-to-rest trapezoidal move.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Move {
    from: f64,
    to: f64,
    t0: f64,
}

/// The RHS-2 rails as a kinematic model on a virtual clock (set `now`
/// before each call): trapezoidal moves at the configured speeds and
/// accelerations, the workspace checked before a move is accepted.
#[derive(Clone, Debug)]
pub struct SimRails {
    pub cfg: RailsConfig,
    pub now: f64,
    axes: [Move; 3],
    pub outputs: u64,
    /// The accepted targets, newest last (the newest `recent::KEEP` at least).
    pub log: Vec<[f64; 3]>,
}

impl SimRails {
    pub fn new(cfg: RailsConfig) -> Self {
        SimRails {
            cfg,
            now: 0.0,
            axes: [Move::default(); 3],
            outputs: 0,
            log: Vec::new(),
        }
    }

    fn at(&self, i: usize) -> (f64, bool) {
        let m = self.axes[i];
        let (s, moving) = schedule::trapezoid(m.to - m.from, self.cfg.speed[i], self.cfg.accel[i], self.now - m.t0);
        // At rest the axis is at its target exactly (from + (to - from) need not be).
        (if moving { m.from + s } else { m.to }, moving)
    }
}

impl MotionController for SimRails {
    fn move_to(&mut self, target: [f64; 3]) -> Result<()> {
        self.cfg.workspace.check(target)?;
        for i in 0..3 {
            let from = self.at(i).0;
            self.axes[i] = Move {
                from,
                to: target[i],
                t0: self.now,
            };
        }
        crate::recent::push_recent(&mut self.log, target);
        Ok(())
    }

    fn position(&mut self) -> Result<[f64; 3]> {
        Ok([0, 1, 2].map(|i| self.at(i).0))
    }

    fn in_motion(&mut self) -> Result<bool> {
        Ok((0..3).any(|i| self.at(i).1))
    }

    fn set_output(&mut self, bit: u8, on: bool) -> Result<()> {
        if on {
            self.outputs |= 1 << bit;
        } else {
            self.outputs &= !(1 << bit);
        }
        Ok(())
    }

    fn stop(&mut self) -> Result<()> {
        for i in 0..3 {
            let p = self.at(i).0;
            self.axes[i] = Move {
                from: p,
                to: p,
                t0: self.now,
            };
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::register::RegisterConfig;
    use super::*;

    /// A register holding one confirmed harvestable spear (0.3 m long) at `base`.
    fn one_confirmed(base: [f64; 3]) -> Register {
        let mut reg = Register::new(RegisterConfig {
            t_r: 0,
            ..Default::default()
        });
        reg.detect(base, 0.3);
        reg.entries[0].confirmed = true;
        reg
    }

    /// One confirmed harvestable spear 2 m ahead of the arm, the robot at
    /// 0.3 m/s: the arm goes to X_r, waits, moves down, grips with the jaws
    /// on the spear, lifts, and is idle again.
    #[test]
    fn one_spear_one_harvest() {
        let mut reg = one_confirmed([2.0, 0.1, 0.0]);
        let cfg = ArmConfig::default();
        let robot0 = cfg.camera_ahead; // Base Link at world x 0
        let mut arm = Arm::new(cfg.clone());
        let mut rails = SimRails::new(cfg.rails.clone());
        let v = 0.3;
        let mut seen = vec!["Idle".to_string()];
        for k in 0..3000 {
            let t = k as f64 * 0.005;
            rails.now = t;
            arm.step(t, robot0 + v * t, v, &mut reg, &mut rails).unwrap();
            let name = format!("{:?}", arm.state).split([' ', '{']).next().unwrap().to_string();
            if seen.last() != Some(&name) {
                seen.push(name);
            }
        }
        assert_eq!(
            seen,
            ["Idle", "Approach", "WaitDown", "Down", "WaitGrab", "Grabbing", "DropOff", "Idle"]
        );
        assert_eq!(arm.grips.len(), 1);
        let g = &arm.grips[0];
        // The jaws close on the spear: within 5 mm along the row, on its y.
        assert!((g.jaws[0] - 2.0).abs() < 0.005, "{g:?}");
        assert!((g.jaws[1] - 0.1).abs() < 1e-9, "{g:?}");
        assert!(reg.entries[0].harvested, "the register records the harvest");
        assert_eq!(rails.outputs, 0, "gripper released after the drop-off");
        // Every commanded target was inside the workspace.
        assert!(rails.log.iter().all(|p| cfg.rails.workspace.check(*p).is_ok()));
    }

    /// Rails that report positions as a controller does, quantised to
    /// encoder counts (rounded up here, so that a target on the workspace's
    /// boundary reads back a hair outside it), and optionally with axes that
    /// never settle.
    struct Quantised(SimRails, f64);
    struct Stuck(SimRails);

    /// The rails model behind a test double, and what the double changes.
    trait Double {
        fn rails(&mut self) -> &mut SimRails;
        fn read_back(&self, p: [f64; 3]) -> [f64; 3] {
            p
        }
        fn stuck(&self) -> bool {
            false
        }
    }
    impl Double for Quantised {
        fn rails(&mut self) -> &mut SimRails {
            &mut self.0
        }
        fn read_back(&self, p: [f64; 3]) -> [f64; 3] {
            p.map(|v| (v * self.1).ceil() / self.1 + 1e-12)
        }
    }
    impl Double for Stuck {
        fn rails(&mut self) -> &mut SimRails {
            &mut self.0
        }
        fn stuck(&self) -> bool {
            true
        }
    }

    impl<D: Double> MotionController for D {
        fn move_to(&mut self, target: [f64; 3]) -> Result<()> {
            self.rails().move_to(target)
        }
        fn position(&mut self) -> Result<[f64; 3]> {
            let p = self.rails().position()?;
            Ok(self.read_back(p))
        }
        fn in_motion(&mut self) -> Result<bool> {
            let m = self.rails().in_motion()?;
            Ok(m || self.stuck())
        }
        fn set_output(&mut self, bit: u8, on: bool) -> Result<()> {
            self.rails().set_output(bit, on)
        }
        fn stop(&mut self) -> Result<()> {
            self.rails().stop()
        }
    }

    /// A spear far ahead: X_r lies beyond the rails' front, so the arm waits
    /// at x = max, on the workspace's boundary. The read-back position is a
    /// hair outside; the plunge and the lift must still be sent (inside) and
    /// the harvest complete (`eval harvest` once stopped on this).
    #[test]
    fn a_target_on_the_boundary_survives_quantised_read_back() {
        let mut reg = one_confirmed([3.0, -0.35, 0.0]); // far ahead, on the y boundary too
        let cfg = ArmConfig::default();
        let robot0 = cfg.camera_ahead;
        let mut arm = Arm::new(cfg.clone());
        let mut rails = Quantised(SimRails::new(cfg.rails.clone()), 1.0e5);
        let v = 0.3;
        for k in 0..3000 {
            let t = k as f64 * 0.005;
            rails.0.now = t;
            arm.step(t, robot0 + v * t, v, &mut reg, &mut rails).unwrap();
        }
        let ws = &cfg.rails.workspace;
        assert_eq!(rails.0.log[0], [ws.max[0], -0.35, 0.0], "waits at the front");
        assert!(rails.0.log.len() >= 3, "plunge and lift sent: {:?}", rails.0.log);
        assert!(rails.0.log.iter().all(|p| ws.check(*p).is_ok()));
        assert_eq!(arm.grips.len(), 1);
        assert!((arm.grips[0].jaws[0] - 3.0).abs() < 0.005, "{:?}", arm.grips[0]);
    }

    /// An axis that never reports done is a fault once the move has run
    /// `motion_timeout_s` past its trapezoid, not a poll forever.
    #[test]
    fn an_axis_that_never_settles_times_out() {
        let mut reg = one_confirmed([2.0, 0.1, 0.0]);
        let cfg = ArmConfig::default();
        let mut arm = Arm::new(cfg.clone());
        let mut rails = Stuck(SimRails::new(cfg.rails.clone()));
        let (robot0, v) = (cfg.camera_ahead, 0.3);
        let mut failed = None;
        for k in 0..2000 {
            let t = k as f64 * 0.01;
            rails.0.now = t;
            if let Err(e) = arm.step(t, robot0 + v * t, v, &mut reg, &mut rails) {
                failed = Some((t, e.to_string()));
                break;
            }
        }
        let (t, e) = failed.expect("a motion timeout");
        assert!(e.contains("motion timeout"), "{e}");
        // The first move (about 1 m of x) takes about 1.2 s; then 3 s more.
        assert!((3.0..6.0).contains(&t), "timed out at {t} s");
    }

    #[test]
    fn a_spear_out_of_reach_is_not_attainable_and_nothing_moves() {
        let mut reg = one_confirmed([1.0, 0.6, 0.0]); // 0.6 m across: outside y ±0.35
        let cfg = ArmConfig::default();
        let mut arm = Arm::new(cfg.clone());
        let mut rails = SimRails::new(cfg.rails.clone());
        arm.step(0.0, cfg.camera_ahead, 0.3, &mut reg, &mut rails).unwrap();
        assert!(!reg.entries[0].attainable);
        assert!(rails.log.is_empty());
        assert_eq!(arm.state, ArmState::Idle);
    }

    #[test]
    fn a_target_out_of_reach_excludes_nothing() {
        // Spear 1 (the lowest ID) lies across the row out of reach; spear 2,
        // 0.4 m ahead of the arm's home, lies in the exclusion zone the arm
        // would have drawn for it (0.54 m at 0.3 m/s). The arm gives up 1
        // and takes 2.
        let mut reg = one_confirmed([0.4, 0.6, 0.0]);
        reg.detect([0.4, 0.0, 0.0], 0.3);
        reg.entries[1].confirmed = true;
        let cfg = ArmConfig::default();
        let mut arm = Arm::new(cfg.clone());
        let mut rails = SimRails::new(cfg.rails.clone());
        arm.step(0.0, cfg.camera_ahead, 0.3, &mut reg, &mut rails).unwrap();
        assert!(!reg.entries[0].attainable);
        assert!(
            reg.entries[1].attainable,
            "the zone of a target not taken excludes nothing"
        );
        arm.step(0.01, cfg.camera_ahead + 0.003, 0.3, &mut reg, &mut rails)
            .unwrap();
        assert_eq!(arm.target(), Some(reg.entries[1].id));
    }

    #[test]
    fn rails_model_trapezoid() {
        let mut r = SimRails::new(RailsConfig::default());
        r.move_to([1.0, 0.0, 0.0]).unwrap();
        // 1 m at 1.1 m/s, 4 m/s²: 1/1.1 + 1.1/4 = 1.184 s.
        r.now = 1.18;
        assert!(r.in_motion().unwrap());
        r.now = 1.19;
        assert!(!r.in_motion().unwrap());
        assert_eq!(r.position().unwrap()[0], 1.0);
        r.now = 1.19 + 0.25;
        // Half-way through the same move back the axis is mid-rail by symmetry.
        r.move_to([0.0, 0.0, 0.0]).unwrap();
        r.now += 1.184 / 2.0;
        assert!((r.position().unwrap()[0] - 0.5).abs() < 1e-3);
        assert!(r.move_to([0.0, 0.0, 0.5]).is_err());
    }
}
