//! The subcommands, one file each: every one parses its own flags, calls
//! the library and hands a report (text and JSON forms) to [`Ctx::emit`].

pub mod adapters;
pub mod bench;
pub mod calibrate;
pub mod cameras;
pub mod cloud;
pub mod cluster;
pub mod config;
pub mod eval;
pub mod galil_sim;
pub mod plane;
pub mod progress;
pub mod qsb_sim;
pub mod run;
pub mod sim;

use std::path::{Path, PathBuf};

use anyhow::Context;
use asparagus_vision::{config::Config, io::depth_image, io::pcd, Backend, CameraCalibration, CloudStage};
use serde::Serialize;

/// What every subcommand gets: the configuration tree and the output form.
pub struct Ctx {
    pub cfg: Config,
    pub json: bool,
    /// Progress bars and live lines on stderr (off with `--quiet`).
    pub progress: bool,
}

/// A subcommand's result, printed as text or as one JSON object.
pub trait Report: Serialize {
    /// The human form (a table or a few lines), ending in a newline.
    fn text(&self) -> String;
}

impl Ctx {
    /// The configuration from `path`, or the defaults.
    pub fn new(path: Option<&Path>, json: bool, quiet: bool) -> anyhow::Result<Ctx> {
        let cfg = match path {
            Some(p) => Config::load(p)?,
            None => Config::default(),
        };
        Ok(Ctx {
            cfg,
            json,
            progress: !quiet,
        })
    }

    /// Print `report` on stdout in the form asked for.
    pub fn emit<R: Report>(&self, report: &R) -> anyhow::Result<()> {
        if self.json {
            println!("{}", serde_json::to_string(report)?);
        } else {
            print!("{}", report.text());
        }
        Ok(())
    }
}

/// A cloud to read: a PCD file, or a depth image with its calibration.
#[derive(clap::Args)]
pub struct CloudInput {
    /// A PCD file, a 16-bit depth image (millimetres) with --calib, or the
    /// first frame of `mcap:FILE` or `dir:FOLDER`.
    #[arg(long)]
    pub input: PathBuf,
    /// Calibration of a depth-image input (TOML).
    #[arg(long)]
    pub calib: Option<PathBuf>,
}

impl CloudInput {
    /// The cloud, converted on `backend` when it is a depth image.
    pub fn load(&self, backend: &Backend, cfg: &Config) -> anyhow::Result<asparagus_vision::OrganisedCloud> {
        load_cloud(&self.input, self.calib.as_deref(), backend, cfg)
    }
}

/// A cloud from a PCD file, or from a depth image with its calibration.
pub fn load_cloud(
    input: &Path,
    calib: Option<&Path>,
    backend: &Backend,
    cfg: &Config,
) -> anyhow::Result<asparagus_vision::OrganisedCloud> {
    if input.extension().is_some_and(|e| e.eq_ignore_ascii_case("pcd")) || looks_like_pcd(input) {
        return Ok(pcd::read_pcd(input)?.into_cloud());
    }
    let (frame, calib) = read_depth(input, calib, cfg)?;
    Ok(CloudStage::new(backend, &calib, &cfg.cloud)?.run(&frame)?)
}

/// A depth frame and its camera: a depth image with its calibration file,
/// or the first frame of a source URI (`mcap:FILE`, `dir:FOLDER`), whose
/// calibration is `calib` when named, else `[camera]`, else the source's.
pub fn read_depth(
    input: &Path,
    calib: Option<&Path>,
    cfg: &Config,
) -> anyhow::Result<(asparagus_vision::DepthFrame, CameraCalibration)> {
    let uri = input.to_string_lossy();
    if uri.starts_with("mcap:") || uri.starts_with("dir:") {
        let mut cfg = cfg.clone();
        if let Some(c) = calib {
            cfg.camera = Some(asparagus_vision::rig::CameraSection {
                file: Some(c.to_path_buf()),
                intrinsics: None,
            });
        }
        let opened = asparagus_vision::run::open_source(
            &uri,
            &cfg,
            1,
            1,
            asparagus_vision::io::source::SimFeed::Labels,
            &cfg.mcap,
        )?;
        let mut source = opened.source;
        let camera = source.depth_calibration().clone();
        let frame = source.next_frame()?.with_context(|| format!("{uri}: no frame"))?;
        return Ok((frame.depth, camera));
    }
    let calib = calib.with_context(|| {
        format!(
            "{}: not a PCD file (by its name or its first line), so a depth image, which needs --calib",
            input.display()
        )
    })?;
    let calib = CameraCalibration::load(calib)?;
    let frame = depth_image::read_depth_for(input, &calib)?;
    Ok((frame, calib))
}

/// Does the file begin as a PCD header does (a comment, VERSION or FIELDS)?
fn looks_like_pcd(input: &Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 16];
    let n = std::fs::File::open(input)
        .and_then(|f| f.take(16).read(&mut head))
        .unwrap_or(0);
    let head = &head[..n];
    [&b"# .PCD"[..], b"VERSION", b"FIELDS"]
        .iter()
        .any(|m| head.starts_with(m))
}

/// Rows of `n` numbers from a CSV file; a first line that is not numbers is a header.
pub fn read_csv(path: &PathBuf, n: usize) -> anyhow::Result<Vec<Vec<f64>>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let mut rows = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        // A first line of words is a header; numbers that are not finite are an error.
        let f: Option<Vec<f64>> = line.split(',').map(|x| x.trim().parse::<f64>().ok()).collect();
        if let Some(bad) = f.as_ref().and_then(|f| f.iter().find(|v| !v.is_finite())) {
            anyhow::bail!(
                "{}:{}: {bad} is not a finite number, in {line:?}",
                path.display(),
                k + 1
            );
        }
        match f {
            Some(f) if f.len() == n => rows.push(f),
            None if k == 0 => continue, // a header
            _ => anyhow::bail!(
                "{}:{}: expected {n} comma-separated numbers, got {line:?}",
                path.display(),
                k + 1
            ),
        }
    }
    Ok(rows)
}
