//! `sim`: render simulated frames with ground truth into a folder.

use std::path::PathBuf;

use anyhow::Context;
use asparagus_vision::sim::{self, Profile, Simulator, TofConfig};
use serde::Serialize;

use super::{progress, Ctx, Report};

#[derive(clap::Args)]
pub struct Args {
    /// Profile, with optional overrides: `field-nz`, `field-ca`,
    /// `lab-sandbox:theta=45,cl=6`, `dowel-grid:pos=12`.
    #[arg(long, default_value = "field-nz")]
    profile: String,
    /// Seed of the scene and of every frame's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Frames to render (0.03 m of travel apart at the profile's speed and rate).
    #[arg(long, default_value_t = 1)]
    frames: usize,
    /// Output folder (created).
    #[arg(long)]
    out: PathBuf,
    /// Also write OUT/preview.png (frame 0: false-colour depth beside RGB with boxes).
    #[arg(long)]
    preview: bool,
    /// Render without ToF effects (clean, quantised depth); same as `--tof off`.
    #[arg(long)]
    clean: bool,
    /// ToF effects: `default` (the profile's sensor: `field` in the field
    /// profiles, else `lab`), `lab`, `field` or `off`, then overrides, e.g.
    /// `default:sigma_1m=0.004`.
    #[arg(long, default_value = "default")]
    tof: String,
}

#[derive(Serialize)]
struct SimReport {
    frames: usize,
    out: PathBuf,
    profile: String,
    seed: u64,
    spears_in_view: usize,
}

impl Report for SimReport {
    fn text(&self) -> String {
        format!(
            "wrote {} frames of {} (seed {}) to {}\n",
            self.frames,
            self.profile,
            self.seed,
            self.out.display()
        )
    }
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let profile = Profile::parse(&a.profile)?;
    let tof = if a.clean {
        TofConfig::off()
    } else {
        TofConfig::parse(&a.tof, &profile.tof())?
    };
    let sim = Simulator::new(profile, tof, a.seed, a.frames)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let pb = progress::bar(ctx.progress, a.frames as u64, &format!("sim {}", a.profile));
    let mut spears = 0;
    // The rig and the frames' times and counts, so that `dir:OUT` replays
    // the row as `sim:PROFILE` runs it.
    let rig = asparagus_vision::io::source::sim_rig(&sim, a.seed).to_toml()?;
    let rig_path = a.out.join("rig.toml");
    std::fs::write(&rig_path, rig).with_context(|| format!("writing {}", rig_path.display()))?;
    let mut times = Vec::with_capacity(a.frames);
    for k in 0..a.frames {
        let f = sim.frame(k);
        sim::truth::write_frame(&a.out, &f)?;
        times.push((format!("frame_{k:05}"), f.truth.time, Some(f.truth.encoder_counts)));
        if a.preview && k == 0 {
            sim::truth::write_preview(&a.out.join("preview.png"), &f)?;
        }
        spears += f.truth.spears.len();
        pb.inc(1);
    }
    pb.finish_and_clear();
    asparagus_vision::io::dir_source::write_times(&a.out, &times)?;
    ctx.emit(&SimReport {
        frames: a.frames,
        out: a.out,
        profile: a.profile,
        seed: a.seed,
        spears_in_view: spears,
    })
}
