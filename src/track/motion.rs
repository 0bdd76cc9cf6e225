//! What the arm needs of a motion controller ([`MotionController`], metres in
//! the rail frame), the rails' settings and the workspace that every target
//! is checked against before it leaves the process. The Galil client
//! (`io::galil`) and the rails' kinematic model (`track::arm::SimRails`)
//! implement it.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// What the arm coordinator needs of a motion controller (metres, rail frame).
pub trait MotionController {
    /// Start an absolute move of the three axes to `target`.
    fn move_to(&mut self, target: [f64; 3]) -> Result<()>;
    /// Where the axes are now.
    fn position(&mut self) -> Result<[f64; 3]>;
    /// Whether any axis is still moving.
    fn in_motion(&mut self) -> Result<bool>;
    /// Set or clear a digital output (the end-effector's grip and cut valves).
    fn set_output(&mut self, bit: u8, on: bool) -> Result<()>;
    /// Decelerate every axis to a stop.
    fn stop(&mut self) -> Result<()>;
    /// Stop every axis at once, without the deceleration ramp (a Galil's
    /// `AB`); by default the same as [`MotionController::stop`].
    fn abort(&mut self) -> Result<()> {
        self.stop()
    }
    /// The commands sent and their replies since the last call, for a
    /// recording (only a [`crate::track::logged::Logged`] controller keeps them).
    fn take_log(&mut self) -> Vec<(String, String)> {
        Vec::new()
    }
}

/// What a safe stop did, for the run's report.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StopReport {
    /// The axes acknowledged the stop (`stop`, or `abort` after it failed).
    pub stopped: bool,
    /// The stop was not acknowledged and the axes were aborted.
    pub aborted: bool,
    /// Output bits cleared.
    pub outputs_cleared: Vec<u8>,
    /// What failed on the way, in order.
    pub errors: Vec<String>,
}

/// Bring the rails to a safe state, whatever happened before: stop every
/// axis (`abort` if the stop is not acknowledged), then clear `outputs`
/// (the gripper). Every step is tried; failures are reported, not raised.
pub fn safe_stop(m: &mut dyn MotionController, outputs: &[u8]) -> StopReport {
    let mut r = StopReport::default();
    match m.stop() {
        Ok(()) => r.stopped = true,
        Err(e) => {
            r.errors.push(format!("stop: {e}"));
            match m.abort() {
                Ok(()) => (r.stopped, r.aborted) = (true, true),
                Err(e) => r.errors.push(format!("abort: {e}")),
            }
        }
    }
    for &bit in outputs {
        match m.set_output(bit, false) {
            Ok(()) => r.outputs_cleared.push(bit),
            Err(e) => r.errors.push(format!("clearing output {bit}: {e}")),
        }
    }
    r
}

/// The reachable box of the rails, metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Workspace {
    /// The lowest x, y, z the rails may be sent to, metres.
    pub min: [f64; 3],
    /// The highest x, y, z, metres.
    pub max: [f64; 3],
}

impl Workspace {
    /// The simulated rails' box (x 0..1.2 m, y ±0.35 m, z 0..0.3 m): the
    /// default for the simulator and the model, never for a real controller.
    pub fn simulated() -> Self {
        Workspace {
            min: [0.0, -0.35, 0.0],
            max: [1.2, 0.35, 0.30],
        }
    }

    /// `Ok` when `p` lies inside (boundary included) and is finite.
    pub fn check(&self, p: [f64; 3]) -> Result<()> {
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            if !(p[i].is_finite() && p[i] >= self.min[i] && p[i] <= self.max[i]) {
                return Err(Error::Workspace(format!(
                    "target {axis} = {} m is outside [{}, {}] m; nothing was sent",
                    p[i], self.min[i], self.max[i]
                )));
            }
        }
        Ok(())
    }
}

/// The rails: the controller's units, the axes' speeds and accelerations,
/// the reply timeout and the workspace every target is checked against.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RailsConfig {
    /// Encoder counts per metre of the A, B, C axes.
    pub counts_per_m: [f64; 3],
    /// Axis speeds, m/s. RHS-2: the x axis "a little over 1 m/s" (thesis line
    /// ~7083); y and z have "much higher acceleration and maximum speed"
    /// (same place), assumed 1.5 m/s.
    pub speed: [f64; 3],
    /// Accelerations and decelerations, m/s² (assumed: x 4, y and z 10).
    pub accel: [f64; 3],
    /// Per-command reply timeout, milliseconds (default 500).
    pub timeout_ms: u64,
    /// The box every motion target is checked against before it is sent
    /// (default x 0..1.2 m, y -0.35..0.35 m, z 0..0.3 m).
    pub workspace: Workspace,
}

impl Default for RailsConfig {
    fn default() -> Self {
        RailsConfig {
            counts_per_m: [40_000.0, 40_000.0, 40_000.0],
            speed: [1.1, 1.5, 1.5],
            accel: [4.0, 10.0, 10.0],
            timeout_ms: 500,
            workspace: Workspace::simulated(),
        }
    }
}

/// The `[galil]` section: which controller, its units and speeds, the
/// gripper's output and the motion timeout (the rails' workspace is its own
/// `[workspace]` section).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct GalilConfig {
    /// `sim` (the Galil simulator on loopback), `model` (the rails' kinematic
    /// model on the frames' clock) or the HOST:PORT of a DMC; `run --galil`
    /// overrides it (default sim). A real controller needs `[workspace]`.
    pub address: Option<String>,
    /// Encoder counts per metre of the A (x), B (y) and C (z) axes.
    pub counts_per_m: [f64; 3],
    /// Axis speeds, m/s. RHS-2: the x axis "a little over 1 m/s" (thesis line
    /// ~7083); y and z have "much higher acceleration and maximum speed"
    /// (same place), assumed 1.5 m/s.
    pub speed: [f64; 3],
    /// Accelerations and decelerations, m/s² (assumed: x 4, y and z 10).
    pub accel: [f64; 3],
    /// Per-command reply timeout, milliseconds (default 500).
    pub timeout_ms: u64,
    /// Digital output bit of the gripper's valve (`SB`/`CB`; default 1).
    pub grip_bit: u8,
    /// A move still running this long past its trapezoid's own duration is
    /// a fault (an axis that never settles): the arm stops with an error and
    /// the run's safe stop follows, seconds (default 3).
    pub motion_timeout_s: f64,
}

impl Default for GalilConfig {
    fn default() -> Self {
        let r = RailsConfig::default();
        GalilConfig {
            address: None,
            counts_per_m: r.counts_per_m,
            speed: r.speed,
            accel: r.accel,
            timeout_ms: r.timeout_ms,
            grip_bit: 1,
            motion_timeout_s: 3.0,
        }
    }
}

impl GalilConfig {
    /// The rails these settings and `workspace` describe.
    pub fn rails(&self, workspace: Workspace) -> RailsConfig {
        RailsConfig {
            counts_per_m: self.counts_per_m,
            speed: self.speed,
            accel: self.accel,
            timeout_ms: self.timeout_ms,
            workspace,
        }
    }
}

impl RailsConfig {
    /// Speeds, accelerations and counts per metre finite and positive; the
    /// workspace a box (min <= max); a timeout.
    pub fn validate(&self) -> Result<()> {
        use crate::check;
        const S: &str = "galil";
        for i in 0..3 {
            check::positive(S, &format!("speed[{i}]"), self.speed[i])?;
            check::positive(S, &format!("accel[{i}]"), self.accel[i])?;
            check::positive(S, &format!("counts_per_m[{i}]"), self.counts_per_m[i])?;
            let w = &self.workspace;
            check::finite("workspace", &format!("min[{i}]"), w.min[i])?;
            check::finite("workspace", &format!("max[{i}]"), w.max[i])?;
            check::ordered(
                "workspace",
                &format!("min[{i}]"),
                w.min[i],
                &format!("max[{i}]"),
                w.max[i],
            )?;
        }
        check::range(S, "timeout_ms", self.timeout_ms, 1, 600_000)
    }
}
