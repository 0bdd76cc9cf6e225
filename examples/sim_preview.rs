//! Render one simulated frame and time its parts (a quick look at the simulator).
//!
//! ```text
//! cargo run --release --example sim_preview -- field-nz /tmp/preview.png
//! ```

use std::time::Instant;

use asparagus_vision::sim::{truth, Profile, Simulator, TofConfig};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let profile = args.next().unwrap_or_else(|| "field-nz".into());
    let out = args.next().unwrap_or_else(|| "target/sim_preview.png".into());
    let t = Instant::now();
    let sim = Simulator::new(Profile::parse(&profile)?, TofConfig::default(), 1, 100)?;
    println!(
        "scene: {} objects, {} primitives, {} spears, built in {:.1} ms",
        sim.scene.objects.len(),
        sim.scene.primitives.len(),
        sim.scene.spears.len(),
        t.elapsed().as_secs_f64() * 1e3
    );
    let mut f = sim.frame(0);
    for k in 1..11 {
        let t = Instant::now();
        f = sim.frame(k);
        println!("frame {k}: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    }
    truth::write_preview(std::path::Path::new(&out), &f)?;
    println!("{} spears in view; wrote {out}", f.truth.spears.len());
    Ok(())
}
