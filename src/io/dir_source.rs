//! `dir:PATH`: a folder of depth images as a frame source. Frames are the
//! files `STEM_depth.png` / `STEM_depth.tif[f]` in name order; beside each,
//! optionally, `STEM_rgb.png` (or `.jpg`), and — in the folders `sim --out`
//! writes — `STEM.json` (the frame's truth), `STEM_rgb_labels.png` and
//! `STEM_depth_labels.png`. `frames.csv` (`stem,time_s,encoder_counts`)
//! gives each frame's time and count; else the truth's, else frame k at
//! k / fps and no count. `rig.toml` ([`RigHints`]) gives the calibration,
//! mount, homography and encoder scale the folder was taken with.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::depth_image::decode_depth_image;
use super::rgb_image::read_rgb;
use super::source::{DataFrame, FrameSource};
use crate::calib::CameraCalibration;
use crate::detect::sim::truth_boxes_of;
use crate::error::{Error, Result};
use crate::rig::RigHints;
use crate::sim::FrameTruth;

/// Frames a folder may list (a typo'd folder with millions of files is refused).
pub const MAX_FRAMES: usize = 10_000_000;
/// A truth JSON larger than this is not one frame's truth.
const MAX_TRUTH_BYTES: u64 = 64 << 20;

/// One frame's files and times.
struct Entry {
    stem: String,
    depth: PathBuf,
    time: Option<f64>,
    counts: Option<i64>,
}

/// A folder of frames.
pub struct DirSource {
    dir: PathBuf,
    entries: Vec<Entry>,
    next: usize,
    rig: RigHints,
    calib: CameraCalibration,
    fps: f64,
}

impl DirSource {
    /// Open `dir`: list its depth images, read `rig.toml` and `frames.csv`.
    /// `calib` is the depth camera when the folder's rig has none (checked
    /// against the images' size as each is read).
    pub fn open(dir: &Path, calib: Option<CameraCalibration>) -> Result<Self> {
        let read = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        let mut entries = Vec::new();
        for e in read {
            let e = e.map_err(|e| Error::io(dir, e))?;
            let name = e.file_name().to_string_lossy().to_string();
            let stem = ["_depth.png", "_depth.tif", "_depth.tiff"]
                .iter()
                .find_map(|s| name.strip_suffix(s));
            if let Some(stem) = stem {
                if entries.len() >= MAX_FRAMES {
                    return Err(Error::format(dir, format!("more than {MAX_FRAMES} depth images")));
                }
                entries.push(Entry {
                    stem: stem.to_string(),
                    depth: e.path(),
                    time: None,
                    counts: None,
                });
            }
        }
        if entries.is_empty() {
            return Err(Error::format(
                dir,
                "no depth images (files named STEM_depth.png or STEM_depth.tif)",
            ));
        }
        entries.sort_by(|a, b| a.stem.cmp(&b.stem));
        let rig_path = dir.join("rig.toml");
        let rig = if rig_path.is_file() {
            let text = std::fs::read_to_string(&rig_path).map_err(|e| Error::io(&rig_path, e))?;
            RigHints::parse(&text, &rig_path)?
        } else {
            RigHints::default()
        };
        let calib = rig.camera.clone().or(calib).ok_or_else(|| {
            Error::Config(format!(
                "dir:{}: no rig.toml with a camera, and no calibration named (--calib, or [camera] in the configuration)",
                dir.display()
            ))
        })?;
        let csv = dir.join("frames.csv");
        if csv.is_file() {
            let times = read_times(&csv)?;
            for e in &mut entries {
                if let Some(&(t, c)) = times.get(&e.stem) {
                    e.time = Some(t);
                    e.counts = c;
                }
            }
        }
        Ok(DirSource {
            dir: dir.to_path_buf(),
            entries,
            next: 0,
            rig,
            calib,
            fps: 30.0,
        })
    }

    /// The folder's rig, as `rig.toml` gives it.
    pub fn rig_hints(&self) -> &RigHints {
        &self.rig
    }

    fn read(&self, k: usize) -> Result<DataFrame> {
        let e = &self.entries[k];
        let side = |suffix: &str| self.dir.join(format!("{}{suffix}", e.stem));
        let bytes = std::fs::read(&e.depth).map_err(|err| Error::io(&e.depth, err))?;
        let mut depth = decode_depth_image(&e.depth, &bytes, Some(&self.calib))?;
        let truth_path = side(".json");
        let truth: Option<FrameTruth> = if truth_path.is_file() {
            let len = std::fs::metadata(&truth_path)
                .map_err(|err| Error::io(&truth_path, err))?
                .len();
            if len > MAX_TRUTH_BYTES {
                return Err(Error::format(
                    &truth_path,
                    format!("{len} bytes: not one frame's truth"),
                ));
            }
            let text = std::fs::read_to_string(&truth_path).map_err(|err| Error::io(&truth_path, err))?;
            Some(serde_json::from_str(&text).map_err(|err| Error::format(&truth_path, format!("truth JSON: {err}")))?)
        } else {
            None
        };
        depth.timestamp = e.time.or(truth.as_ref().map(|t| t.time)).unwrap_or(k as f64 / self.fps);
        let counts = e.counts.or(truth.as_ref().map(|t| t.encoder_counts));
        let rgb = [side("_rgb.png"), side("_rgb.jpg")]
            .into_iter()
            .find(|p| p.is_file())
            .map(|p| read_rgb(&p))
            .transpose()?
            .map(|mut r| {
                r.timestamp = depth.timestamp;
                r
            });
        let labels = |suffix: &str| -> Result<Option<Vec<u16>>> {
            let p = side(suffix);
            if !p.is_file() {
                return Ok(None);
            }
            let bytes = std::fs::read(&p).map_err(|err| Error::io(&p, err))?;
            Ok(Some(decode_depth_image(&p, &bytes, None)?.data))
        };
        let depth_labels = labels("_depth_labels.png")?;
        if depth_labels.as_ref().is_some_and(|l| l.len() != depth.data.len()) {
            return Err(Error::format(&side("_depth_labels.png"), "not the depth image's size"));
        }
        let truth_boxes = match (&truth, &rgb, labels("_rgb_labels.png")?) {
            (Some(t), Some(rgb), Some(l)) if l.len() == rgb.data.len() / 3 => {
                Some(truth_boxes_of(t, &l, rgb.width, self.rig.seed.unwrap_or(t.seed)))
            }
            (Some(_), Some(_), Some(_)) => {
                return Err(Error::format(&side("_rgb_labels.png"), "not the RGB image's size"))
            }
            _ => None,
        };
        Ok(DataFrame {
            seq: k as u64,
            depth,
            rgb,
            encoder_counts: counts,
            truth: truth.map(Box::new),
            labels: depth_labels,
            truth_boxes,
            boxes: None,
            box_shift: [0.0; 3],
        })
    }
}

/// `frames.csv`: a header, then `stem,time_s[,encoder_counts]` rows.
fn read_times(path: &Path) -> Result<HashMap<String, (f64, Option<i64>)>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut out = HashMap::new();
    for (n, line) in text.lines().enumerate().skip(1) {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let bad = |what: &str| Error::format(path, format!("line {}: {what} in {line:?}", n + 1));
        if f.len() < 2 || f.len() > 3 {
            return Err(bad("expected stem,time_s[,encoder_counts]"));
        }
        let t: f64 = f[1].parse().map_err(|_| bad("time_s is not a number"))?;
        if !t.is_finite() {
            return Err(bad("time_s is not finite"));
        }
        let c = match f.get(2) {
            Some(s) if !s.is_empty() => Some(s.parse::<i64>().map_err(|_| bad("encoder_counts is not an integer"))?),
            _ => None,
        };
        out.insert(f[0].to_string(), (t, c));
    }
    Ok(out)
}

/// Write `frames.csv` for frames (stem, time, counts).
pub fn write_times(dir: &Path, rows: &[(String, f64, Option<i64>)]) -> Result<()> {
    let mut s = String::from("stem,time_s,encoder_counts\n");
    for (stem, t, c) in rows {
        s += &format!("{stem},{t:?},{}\n", c.map(|c| c.to_string()).unwrap_or_default());
    }
    let p = dir.join("frames.csv");
    std::fs::write(&p, s).map_err(|e| Error::io(&p, e))
}

impl FrameSource for DirSource {
    fn next_frame(&mut self) -> Result<Option<DataFrame>> {
        let k = self.next;
        if k >= self.entries.len() {
            return Ok(None);
        }
        self.next += 1;
        self.read(k).map(Some)
    }

    fn depth_calibration(&self) -> &CameraCalibration {
        &self.calib
    }

    fn name(&self) -> String {
        format!("dir:{}", self.dir.display())
    }

    fn rig(&self) -> RigHints {
        RigHints {
            camera: Some(self.calib.clone()),
            ..self.rig.clone()
        }
    }

    fn skip(&mut self, n: usize) -> Result<()> {
        self.next = self.next.saturating_add(n);
        Ok(())
    }
}
