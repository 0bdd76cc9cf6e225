//! The `asparagus-vision` command line: argument parsing only. Each
//! subcommand is a file in `src/cli/` that calls the library and prints a
//! report, as text or (with `--json`) as one JSON object on stdout.

mod cli;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{ArgAction, Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "asparagus-vision",
    version,
    about = "Perception engine for selective asparagus harvesting"
)]
struct Cli {
    /// Configuration file (TOML; `config --defaults` prints every field with its default).
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    /// Print the result as one JSON object on stdout.
    #[arg(long, global = true)]
    json: bool,
    /// More log lines on stderr (-v info, -vv debug); RUST_LOG overrides.
    #[arg(short, long, action = ArgAction::Count, global = true)]
    verbose: u8,
    /// Errors only on stderr: no warnings, progress bars or live lines.
    #[arg(short, long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Depth image (16-bit PNG/TIFF, mm) → organised point cloud.
    Cloud(cli::cloud::Args),
    /// Dominant plane of a cloud (PCD) or depth image (with --calib).
    Plane(cli::plane::Args),
    /// Plane removal, then Euclidean clusters (PCL's EuclideanClusterExtraction semantics).
    Cluster(cli::cluster::Args),
    /// Render simulated frames with ground truth.
    Sim(cli::sim::Args),
    /// The whole engine on a source: a line per second, a summary at the end.
    Run(cli::run::Args),
    /// The thesis' experiments on simulated scenes.
    Eval {
        #[command(subcommand)]
        what: cli::eval::EvalCmd,
    },
    /// Per-stage timings on the CPU and GPU backends.
    Bench(cli::bench::Args),
    /// A Galil DMC simulator on 127.0.0.1:PORT (runs until stopped).
    GalilSim(cli::galil_sim::Args),
    /// A QSB-D encoder simulator on a pseudo-terminal (its path printed first).
    QsbSim(cli::qsb_sim::Args),
    /// Calibrations from measurements.
    Calibrate {
        #[command(subcommand)]
        what: cli::calibrate::CalibrateCmd,
    },
    /// List the GPU adapters wgpu can see.
    Adapters,
    /// List the cameras each camera source of this build finds.
    Cameras,
    /// The configuration tree as documented TOML.
    Config(cli::config::Args),
}

fn main() -> ExitCode {
    // Mesa's Vulkan probe prints "error: XDG_RUNTIME_DIR is invalid" when the
    // variable is unset: give it a private one before any thread starts.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        use std::os::unix::fs::{MetadataExt, PermissionsExt};
        let uid = std::fs::metadata("/proc/self").map_or(std::process::id(), |m| m.uid());
        let dir = std::env::temp_dir().join(format!("asparagus-xdg-{uid}"));
        if std::fs::create_dir_all(&dir).is_ok() {
            let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
    let cli = Cli::parse();
    let level = match (cli.quiet, cli.verbose) {
        (true, _) => "error",
        (false, 0) => "warn",
        (false, 1) => "info",
        _ => "debug",
    };
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| level.into()))
        .with_writer(std::io::stderr)
        .init();
    // The main thread is worker 0 of rayon's pool, so the parallel sections
    // of a frame it starts are local jobs (nothing injected, nothing
    // allocated per frame; see tests/alloc.rs).
    if let Err(e) = rayon::ThreadPoolBuilder::new().use_current_thread().build_global() {
        tracing::warn!("rayon's pool: {e}");
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e:?}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let ctx = cli::Ctx::new(cli.config.as_deref(), cli.json, cli.quiet)?;
    match cli.cmd {
        Cmd::Cloud(a) => cli::cloud::run(a, &ctx),
        Cmd::Plane(a) => cli::plane::run(a, &ctx),
        Cmd::Cluster(a) => cli::cluster::run(a, &ctx),
        Cmd::Sim(a) => cli::sim::run(a, &ctx),
        Cmd::Run(a) => cli::run::run(a, &ctx),
        Cmd::Eval { what } => cli::eval::run(what, &ctx),
        Cmd::Bench(a) => cli::bench::run(a, &ctx),
        Cmd::GalilSim(a) => cli::galil_sim::run(a),
        Cmd::QsbSim(a) => cli::qsb_sim::run(a),
        Cmd::Calibrate { what } => cli::calibrate::run(what, &ctx),
        Cmd::Adapters => cli::adapters::run(&ctx),
        Cmd::Cameras => cli::cameras::run(&ctx),
        Cmd::Config(a) => cli::config::run(a, &ctx),
    }
}
