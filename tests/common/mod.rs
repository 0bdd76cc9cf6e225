//! The binary run from the command line, for the CLI tests.

#![allow(dead_code)]

use std::process::Command;

use serde_json::Value;

/// Run the binary in the crate root: (success, stdout, stderr).
pub fn run(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_asparagus-vision"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Run and parse stdout as JSON, failing with stderr when the run fails.
pub fn json(args: &[&str]) -> Value {
    let (ok, out, err) = run(args);
    assert!(ok, "{args:?} failed: {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("{args:?}: not JSON ({e}): {out}"))
}

/// An engine on `backend` for a simulated `field-nz` row of `frames` frames
/// (seed `seed`) on the rails model, and the frames' source (depth and
/// labels, no RGB), with the spears' labels for a truth mask.
pub fn sim_engine(
    backend: asparagus_vision::Backend,
    seed: u64,
    frames: usize,
) -> (
    asparagus_vision::engine::Engine<asparagus_vision::track::arm::SimRails>,
    asparagus_vision::io::source::SimSource,
    std::collections::HashSet<u16>,
) {
    use asparagus_vision::engine::{Engine, Mount};
    use asparagus_vision::io::source::{SimFeed, SimSource};
    use asparagus_vision::sim::{Profile, Simulator, TofConfig};
    let simu = Simulator::new(Profile::parse("field-nz").unwrap(), TofConfig::default(), seed, frames).unwrap();
    let p = simu.profile.clone();
    let spears = simu.spear_labels();
    let cfg = asparagus_vision::Config::default().engine();
    let rails = asparagus_vision::track::arm::SimRails::new(cfg.arm.rails.clone());
    let calib = asparagus_vision::sim::kinect_v2();
    let engine = Engine::new(
        cfg,
        backend,
        calib,
        Mount::of(&p),
        1.0 / p.counts_per_metre,
        1 << 24,
        rails,
    )
    .unwrap();
    (
        engine,
        SimSource::from_simulator(simu, frames, SimFeed::Labels, seed),
        spears,
    )
}
