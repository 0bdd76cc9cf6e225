//! The rig: what turns a source's pixels and counts into the world — the
//! depth camera's calibration, its mount, the RGB → depth homography (the
//! detector's boxes) and the wheel encoder's scale. Each comes from the
//! configuration's section when the file sets it, else from the source (a
//! simulated row, a recording that carries its rig), else it is an error
//! naming the section to write.

use std::path::{Path, PathBuf};

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::calib::CameraCalibration;
use crate::error::{Error, Result};
use crate::homography::H;

/// Where the depth camera sits on the robot (the AHR-1 mount).
#[derive(Clone, Debug, PartialEq)]
pub struct Mount {
    pub height: f64,
    pub tilt_deg: f64,
    /// World x of the camera when the encoder reads its first count.
    pub start_x: f64,
}

impl Mount {
    /// The mount a simulated row's camera has.
    pub fn of(p: &crate::sim::Profile) -> Self {
        Mount {
            height: p.camera_height,
            tilt_deg: p.tilt_deg,
            start_x: p.start_x,
        }
    }
}

/// `[camera]`: the depth camera, from a calibration file (its `[depth]`
/// table, as in `calibration/*.toml`) or inline (`[camera.intrinsics]`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSection {
    /// A calibration TOML file (relative paths from the working directory).
    pub file: Option<PathBuf>,
    /// The intrinsics inline: width, height, fx, fy, cx, cy (pixels),
    /// depth_scale (metres per depth unit) and `[camera.intrinsics.distortion]`.
    pub intrinsics: Option<CameraCalibration>,
}

/// `[mount]`: where the depth camera sits on the robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MountSection {
    /// The camera's height above the soil, metres.
    pub height: f64,
    /// Its tilt from straight down towards the direction of travel, degrees.
    pub tilt_deg: f64,
    /// World x of the camera at the encoder's first count, metres (default 0).
    #[serde(default)]
    pub start_x: f64,
}

/// `[homography]`: RGB pixel → depth pixel (thesis eq. 4.7), from the file
/// `calibrate homography --out` writes or inline.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct HomographySection {
    /// The TOML file `calibrate homography --out` wrote.
    pub file: Option<PathBuf>,
    /// The matrix inline, row-major.
    pub rgb_to_depth: Option<[[f64; 3]; 3]>,
}

/// `[encoder]`: the wheel encoder (a US Digital QSB-D).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct EncoderSection {
    /// `sim` (the QSB-D simulator on a pseudo-terminal, fed the source's own
    /// counts) or a serial port's path (`/dev/ttyUSB0`); `run --encoder`
    /// overrides it (default sim).
    pub port: String,
    /// Baud rate of a real port (default 230400).
    pub baud: u32,
    /// λ, metres of travel per count (eq. 4.10; `calibrate encoder` fits it).
    /// Default: the source's (the simulator's 1/10,000).
    pub metres_per_count: Option<f64>,
    /// The counter's modulo-N limit (default 2^24).
    pub modulus: Option<u32>,
}

impl Default for EncoderSection {
    fn default() -> Self {
        EncoderSection {
            port: "sim".into(),
            baud: 230_400,
            metres_per_count: None,
            modulus: None,
        }
    }
}

/// What a source knows of its rig (a simulated row all of it; a recording
/// what it carries; a camera its intrinsics).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigHints {
    pub camera: Option<CameraCalibration>,
    pub mount: Option<MountSection>,
    pub homography: Option<[[f64; 3]; 3]>,
    pub metres_per_count: Option<f64>,
    pub modulus: Option<u32>,
    /// The simulator's seed (its simulated detector's draws), when simulated.
    pub seed: Option<u64>,
}

impl RigHints {
    /// Read the rig file a folder or recording carries (`rig.toml`).
    pub fn parse(text: &str, whence: &Path) -> Result<Self> {
        toml::from_str(text).map_err(|e| Error::format(whence, format!("rig TOML: {e}")))
    }

    /// As TOML (what `sim --out` and `run --record` store).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::Config(format!("rig TOML: {e}")))
    }
}

/// The rig the engine runs with.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    pub camera: CameraCalibration,
    pub mount: Mount,
    /// RGB → depth; `None` when nothing gave one (then no boxes can mask).
    pub homography: Option<H>,
    pub metres_per_count: f64,
    pub modulus: u32,
}

/// The configuration's rig sections.
pub struct RigSections<'a> {
    pub camera: Option<&'a CameraSection>,
    pub mount: Option<&'a MountSection>,
    pub homography: Option<&'a HomographySection>,
    pub encoder: &'a EncoderSection,
}

impl Rig {
    /// The rig from the configuration's sections, else the source's hints.
    pub fn resolve(cfg: RigSections<'_>, source: &RigHints, source_name: &str) -> Result<Self> {
        let camera = match cfg.camera {
            Some(c) => c.load()?,
            None => source.camera.clone().ok_or_else(|| {
                Error::Config(format!(
                    "{source_name} gives no camera calibration: set [camera] file or [camera.intrinsics] in the configuration"
                ))
            })?,
        };
        let m = match cfg.mount {
            Some(m) => m.clone(),
            None => source.mount.clone().ok_or_else(|| {
                Error::Config(format!(
                    "{source_name} gives no camera mount: set [mount] height, tilt_deg and start_x in the configuration"
                ))
            })?,
        };
        m.validate()?;
        let homography = match cfg.homography {
            Some(h) => Some(h.load()?),
            None => source.homography,
        };
        let metres_per_count = cfg
            .encoder
            .metres_per_count
            .or(source.metres_per_count)
            .ok_or_else(|| {
                Error::Config(format!(
                    "{source_name} gives no encoder scale: set [encoder] metres_per_count (`calibrate encoder` fits it)"
                ))
            })?;
        let modulus = cfg.encoder.modulus.or(source.modulus).unwrap_or(1 << 24);
        if !(metres_per_count.is_finite() && metres_per_count > 0.0 && metres_per_count < 1.0) {
            return Err(Error::Config(format!(
                "[encoder] metres_per_count = {} must be in (0, 1) metres",
                crate::check::shown(metres_per_count)
            )));
        }
        if modulus < 2 {
            return Err(Error::Config(format!(
                "[encoder] modulus = {modulus} must be at least 2"
            )));
        }
        Ok(Rig {
            camera,
            mount: Mount {
                height: m.height,
                tilt_deg: m.tilt_deg,
                start_x: m.start_x,
            },
            homography,
            metres_per_count,
            modulus,
        })
    }

    /// The hints that reproduce this rig (a recording stores them).
    pub fn hints(&self, seed: Option<u64>) -> RigHints {
        RigHints {
            camera: Some(self.camera.clone()),
            mount: Some(MountSection {
                height: self.mount.height,
                tilt_deg: self.mount.tilt_deg,
                start_x: self.mount.start_x,
            }),
            homography: self.homography,
            metres_per_count: Some(self.metres_per_count),
            modulus: Some(self.modulus),
            seed,
        }
    }
}

impl CameraSection {
    /// The calibration this section names; exactly one of `file` and `intrinsics`.
    pub fn load(&self) -> Result<CameraCalibration> {
        match (&self.file, &self.intrinsics) {
            (Some(f), None) => CameraCalibration::load(f),
            (None, Some(c)) => {
                c.validate()
                    .map_err(|e| Error::Config(format!("[camera.intrinsics]: {e}")))?;
                Ok(c.clone())
            }
            _ => Err(Error::Config(
                "[camera]: set exactly one of file and [camera.intrinsics]".into(),
            )),
        }
    }
}

impl MountSection {
    /// A height in (0, 10] m, a tilt in [0, 90) degrees, a finite start.
    pub fn validate(&self) -> Result<()> {
        if !(self.height > 0.0 && self.height <= 10.0) {
            return Err(Error::Config(format!(
                "[mount] height = {} must be in (0, 10] metres",
                crate::check::shown(self.height)
            )));
        }
        if !(self.tilt_deg >= 0.0 && self.tilt_deg < 90.0) {
            return Err(Error::Config(format!(
                "[mount] tilt_deg = {} must be in [0, 90) degrees",
                crate::check::shown(self.tilt_deg)
            )));
        }
        crate::check::finite("mount", "start_x", self.start_x)
    }
}

/// The file `calibrate homography --out` writes.
#[derive(Deserialize)]
struct HomographyFile {
    homography: HomographyTable,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct HomographyTable {
    rgb_to_depth: [[f64; 3]; 3],
}

impl HomographySection {
    /// The matrix this section names; exactly one of `file` and `rgb_to_depth`;
    /// finite and invertible.
    pub fn load(&self) -> Result<H> {
        let h = match (&self.file, &self.rgb_to_depth) {
            (Some(f), None) => {
                let text = std::fs::read_to_string(f).map_err(|e| Error::io(f, e))?;
                let file: HomographyFile =
                    toml::from_str(&text).map_err(|e| Error::format(f, format!("homography TOML: {e}")))?;
                file.homography.rgb_to_depth
            }
            (None, Some(h)) => *h,
            _ => {
                return Err(Error::Config(
                    "[homography]: set exactly one of file and rgb_to_depth".into(),
                ))
            }
        };
        if !h.iter().flatten().all(|v| v.is_finite()) {
            return Err(Error::Config("[homography] rgb_to_depth: not finite".into()));
        }
        crate::homography::invert(&h).map_err(|e| Error::Config(format!("[homography] rgb_to_depth: {e}")))?;
        Ok(h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encoder() -> EncoderSection {
        EncoderSection::default()
    }

    #[test]
    fn the_configuration_wins_over_the_source_and_gaps_are_named() {
        let sim = RigHints {
            camera: Some(crate::sim::kinect_v2()),
            mount: Some(MountSection {
                height: 1.3,
                tilt_deg: 30.0,
                start_x: 0.0,
            }),
            homography: Some([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
            metres_per_count: Some(1e-4),
            modulus: None,
            seed: Some(3),
        };
        let none = RigSections {
            camera: None,
            mount: None,
            homography: None,
            encoder: &encoder(),
        };
        let r = Rig::resolve(none, &sim, "sim").unwrap();
        assert_eq!((r.mount.height, r.metres_per_count, r.modulus), (1.3, 1e-4, 1 << 24));
        let m = MountSection {
            height: 1.0,
            tilt_deg: 10.0,
            start_x: 2.0,
        };
        let enc = EncoderSection {
            metres_per_count: Some(2e-4),
            modulus: Some(1000),
            ..encoder()
        };
        let cam = CameraSection {
            file: Some("calibration/openni_525.toml".into()),
            intrinsics: None,
        };
        let r = Rig::resolve(
            RigSections {
                camera: Some(&cam),
                mount: Some(&m),
                homography: None,
                encoder: &enc,
            },
            &sim,
            "sim",
        )
        .unwrap();
        assert_eq!((r.mount.start_x, r.metres_per_count, r.modulus), (2.0, 2e-4, 1000));
        assert_eq!(r.camera.width, 640);
        for (hints, want) in [
            (
                RigHints {
                    camera: None,
                    ..sim.clone()
                },
                "[camera]",
            ),
            (
                RigHints {
                    mount: None,
                    ..sim.clone()
                },
                "[mount]",
            ),
            (
                RigHints {
                    metres_per_count: None,
                    ..sim.clone()
                },
                "[encoder] metres_per_count",
            ),
        ] {
            let none = RigSections {
                camera: None,
                mount: None,
                homography: None,
                encoder: &encoder(),
            };
            let e = Rig::resolve(none, &hints, "dir:x").unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("dir:x"), "{e}");
        }
        let bad = MountSection {
            tilt_deg: 90.0,
            ..m.clone()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("tilt_deg = 90"));
        let both = CameraSection {
            file: Some("x".into()),
            intrinsics: Some(crate::sim::kinect_v2()),
        };
        assert!(both.load().unwrap_err().to_string().contains("exactly one"));
        let singular = HomographySection {
            file: None,
            rgb_to_depth: Some([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]),
        };
        assert!(singular.load().is_err());
        // The hints round-trip through the rig file exactly.
        let text = sim.to_toml().unwrap();
        assert_eq!(RigHints::parse(&text, Path::new("rig.toml")).unwrap(), sim);
    }
}
