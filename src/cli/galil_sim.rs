//! `galil-sim`: a Galil DMC simulator on 127.0.0.1:PORT, until stopped.

#[derive(clap::Args)]
pub struct Args {
    /// TCP port on 127.0.0.1 (0: any free port).
    #[arg(long, default_value_t = 2323)]
    port: u16,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let sim = asparagus_vision::io::galil::GalilSim::start(a.port)?;
    eprintln!("galil-sim listening on {} (Ctrl-C stops it)", sim.addr);
    loop {
        std::thread::sleep(std::time::Duration::from_secs(3600));
    }
}
