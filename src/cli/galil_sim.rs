//! `galil-sim`: a Galil DMC simulator on 127.0.0.1:PORT, until stopped.

#[derive(clap::Args)]
pub struct Args {
    /// TCP port on 127.0.0.1 (0: any free port).
    #[arg(long, default_value_t = 2323)]
    port: u16,
    /// Faults to play, comma-separated: never-settle (axes report moving for
    /// ever), cut-reply (after the first move a reply stops mid-line and the
    /// connection goes silent), drop (the connection is dropped mid-move).
    #[arg(long, value_delimiter = ',')]
    fault: Vec<String>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut faults = asparagus_vision::io::galil::Faults::default();
    for f in &a.fault {
        match f.as_str() {
            "never-settle" => faults.never_settle = true,
            "cut-reply" => faults.cut_reply_mid_move = true,
            "drop" => faults.drop_mid_move = true,
            other => anyhow::bail!("--fault {other:?}: expected never-settle, cut-reply or drop"),
        }
    }
    let sim = asparagus_vision::io::galil::GalilSim::with_faults(a.port, faults)?;
    eprintln!(
        "galil-sim listening on {} (Ctrl-C stops it; faults {:?})",
        sim.addr, a.fault
    );
    loop {
        std::thread::sleep(std::time::Duration::from_secs(3600));
    }
}
