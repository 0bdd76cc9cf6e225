//! The simulated vehicle under ground-speed control: it follows the speed
//! commanded ([`GroundSpeed`]) within its acceleration limit, between 0 and
//! its top speed, and is integrated frame by frame.

use crate::error::{Error, Result};
use crate::track::ground_speed::GroundSpeed;

/// Position, speed and the last command.
#[derive(Clone, Debug, PartialEq)]
pub struct SimVehicle {
    /// World x of the depth camera, metres.
    pub x: f64,
    /// m/s.
    pub speed: f64,
    pub commanded: f64,
    /// m/s², both ways.
    pub accel: f64,
    pub top_speed: f64,
}

impl SimVehicle {
    /// At `x`, moving at `speed` (also its first command).
    pub fn new(x: f64, speed: f64, accel: f64, top_speed: f64) -> Self {
        SimVehicle {
            x,
            speed,
            commanded: speed,
            accel,
            top_speed,
        }
    }

    /// Move on by `dt` seconds: the speed ramps towards the command at
    /// `accel` (exactly, within the step), the position by the mean speed.
    pub fn advance(&mut self, dt: f64) {
        let target = self.commanded.clamp(0.0, self.top_speed);
        let dv = (target - self.speed).clamp(-self.accel * dt, self.accel * dt);
        let v1 = self.speed + dv;
        // The ramp takes |dv| / accel of the step; the rest is at v1.
        let t_ramp = if self.accel > 0.0 { dv.abs() / self.accel } else { 0.0 };
        self.x += 0.5 * (self.speed + v1) * t_ramp + v1 * (dt - t_ramp);
        self.speed = v1;
    }
}

impl GroundSpeed for SimVehicle {
    fn command(&mut self, speed: f64) -> Result<()> {
        if !speed.is_finite() {
            return Err(Error::Config(format!("ground speed command {speed} m/s is not finite")));
        }
        self.commanded = speed;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_speed_ramps_within_the_limit() {
        let mut v = SimVehicle::new(0.0, 0.7, 0.5, 0.7);
        v.command(0.1).unwrap();
        v.advance(0.1);
        assert!((v.speed - 0.65).abs() < 1e-12);
        assert!((v.x - 0.0675).abs() < 1e-12, "{}", v.x);
        for _ in 0..20 {
            v.advance(0.1);
        }
        assert!((v.speed - 0.1).abs() < 1e-12);
        // Stopping from 0.7 at 0.5 m/s² covers 0.49 m; from the first step on, the
        // position is the integral of the speed (0.7→0.1 in 1.2 s, then 0.1).
        let ramp = (0.7 * 0.7 - 0.1 * 0.1) / (2.0 * 0.5);
        assert!((v.x - (ramp + 0.1 * (2.1 - 1.2))).abs() < 1e-9, "{}", v.x);
        v.command(5.0).unwrap();
        for _ in 0..40 {
            v.advance(0.1);
        }
        assert_eq!(v.speed, 0.7);
        assert!(v.command(f64::NAN).is_err());
    }

    #[test]
    fn a_driven_simulator_renders_where_the_vehicle_is() {
        use crate::sim::{Profile, Simulator, TofConfig};
        let p = Profile::parse("field-nz:length=6").unwrap();
        let mut sim = Simulator::new(p, TofConfig::default(), 1, 30).unwrap();
        let x0 = sim.robot_x(0);
        let constant = sim.robot_x(3);
        sim.drive(0, x0).unwrap();
        sim.drive(1, x0 + 0.01).unwrap();
        assert!(sim.drive(3, x0).is_err(), "frames are driven in order");
        assert!(sim.drive(2, f64::NAN).is_err());
        assert_eq!(sim.robot_x(1), x0 + 0.01);
        assert!((sim.speed_at(1) - 0.01 * sim.profile.fps).abs() < 1e-9);
        // Beyond the driven frames, the profile's constant speed.
        assert_eq!(sim.robot_x(3), constant);
        assert_eq!(sim.speed_at(3), sim.profile.speed);
        assert_eq!(sim.frame(1).truth.robot_x, x0 + 0.01);
        assert_eq!(sim.depth_camera(1).position.x, x0 + 0.01);
    }
}
