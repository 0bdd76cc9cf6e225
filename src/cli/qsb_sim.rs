//! `qsb-sim`: the QSB-D encoder simulator on a pseudo-terminal, until
//! stopped; the terminal's path is the first line on stdout, for
//! `run --encoder PATH` (or `[encoder] port`) to read as a real QSB-D.

use std::io::Write;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct Args {
    /// Ground speed the wheel turns at, m/s.
    #[arg(long, default_value_t = 0.3)]
    speed: f64,
    /// Counts per metre of travel (default: the field-nz profile's wheel).
    #[arg(long)]
    counts_per_metre: Option<f64>,
    /// Messages per second in streaming mode (the thesis: about 80).
    #[arg(long, default_value_t = 80.0)]
    rate: f64,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let cpm = match a.counts_per_metre {
        Some(c) => c,
        None => asparagus_vision::sim::Profile::parse("field-nz")?.counts_per_metre,
    };
    anyhow::ensure!(
        a.speed.is_finite() && a.speed >= 0.0 && cpm.is_finite() && cpm > 0.0 && a.rate > 0.0,
        "--speed, --counts-per-metre and --rate must be finite, the last two positive"
    );
    let (sim, port) = asparagus_vision::io::qsb::QsbSim::start(a.rate)?;
    let path = port
        .name()
        .ok_or_else(|| anyhow::anyhow!("the pseudo-terminal has no path"))?;
    // The first line is the path; this end stays open (a pseudo-terminal
    // whose every slave handle is closed fails its master's reads).
    println!("{path}");
    std::io::stdout().flush()?;
    eprintln!("qsb-sim on {path}: {} m/s at {cpm} counts/m (Ctrl-C stops it)", a.speed);
    let start = Instant::now();
    let mut sent = 0i64;
    loop {
        std::thread::sleep(Duration::from_millis(10));
        let due = (start.elapsed().as_secs_f64() * a.speed * cpm).floor() as i64;
        sim.advance(due - sent);
        sent = due;
        let _keep = &port;
    }
}
