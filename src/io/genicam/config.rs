//! `[genicam]`: how a GenICam camera (GigE Vision, USB3 Vision, through
//! aravis) is set up and read. Every field has a default, so a camera that
//! sends Coord3D_C16 with its Scan3d features needs none of them.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::range::RangePixel;
use crate::error::{Error, Result};

/// What starts each exposure.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Trigger {
    /// The camera's own frame rate.
    FreeRun,
    /// The source triggers each frame when it asks for it.
    Software,
    /// A hardware line (its GenICam name, `Line0`, `Line1`, …): a shared
    /// trigger for depth and RGB cameras (thesis section 6.2's hardware sync).
    Line(String),
}

impl Trigger {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "free-run" => Ok(Trigger::FreeRun),
            "software" => Ok(Trigger::Software),
            _ => match s.strip_prefix("line:") {
                Some(l) if !l.is_empty() => Ok(Trigger::Line(l.to_string())),
                _ => Err(Error::Config(format!(
                    "[genicam] trigger {s:?}: expected free-run, software or line:NAME (line:Line1)"
                ))),
            },
        }
    }
}

/// `[genicam]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct GenicamConfig {
    /// The range component's pixel format: `Coord3D_C16` or `Mono16`
    /// (default: Coord3D_C16 when the camera offers it, else Mono16).
    pub pixel_format: Option<String>,
    /// Metres per range unit when the camera has no Scan3dCoordinateScale
    /// (a plain Mono16 camera needs it; the camera's own value wins otherwise).
    pub scale_m: Option<f64>,
    /// Metres added to every range value, when the camera has no Scan3dCoordinateOffset.
    pub offset_m: f64,
    /// Image size to set (default: the camera's current region).
    pub width: Option<u32>,
    pub height: Option<u32>,
    /// Frames per second to set (default: the camera's setting).
    pub frame_rate: Option<f64>,
    /// Exposure (integration) time to set, microseconds.
    pub exposure_us: Option<f64>,
    /// `free-run` (default), `software` or `line:NAME`.
    pub trigger: String,
    /// Stream buffers queued for the camera (default 8): frames that wait
    /// beyond them are the camera's underruns.
    pub buffers: usize,
    /// GigE Vision packet size, bytes (default: negotiated with the camera).
    pub packet_size: Option<u32>,
    /// When frames are waiting, hand over the newest and pass over the others
    /// (counted `stale`) rather than the oldest (default true: a robot acts
    /// on the scene as it is now).
    pub latest: bool,
    /// A second camera giving RGB8 (its device id), matched to each depth
    /// frame by the thesis' frame synchronisation (section 4.3.1).
    pub rgb: Option<String>,
    /// Largest time between a depth frame and its RGB image, ms (default 20).
    pub sync_t_max_ms: f64,
    /// How long a depth frame waits for its RGB image, ms (default 100).
    pub sync_max_wait_ms: f64,
    /// Frame times from `device` (the cameras' clocks: two cameras need PTP
    /// to be compared) or `host` (when each buffer arrived) (default device).
    pub clock: String,
    /// Seconds without a frame before the camera counts as lost (default 2;
    /// with a hardware trigger, longer than the longest wait between triggers).
    pub lost_after_s: f64,
    /// Reconnection: the first wait after a failed attempt and the longest, seconds.
    pub reconnect_min_s: f64,
    pub reconnect_max_s: f64,
}

impl Default for GenicamConfig {
    fn default() -> Self {
        GenicamConfig {
            pixel_format: None,
            scale_m: None,
            offset_m: 0.0,
            width: None,
            height: None,
            frame_rate: None,
            exposure_us: None,
            trigger: "free-run".into(),
            buffers: 8,
            packet_size: None,
            latest: true,
            rgb: None,
            sync_t_max_ms: 20.0,
            sync_max_wait_ms: 100.0,
            clock: "device".into(),
            lost_after_s: 2.0,
            reconnect_min_s: 0.25,
            reconnect_max_s: 5.0,
        }
    }
}

impl GenicamConfig {
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, why: &str| Err(Error::Config(format!("[genicam] {f}: {why}")));
        if let Some(p) = &self.pixel_format {
            RangePixel::parse(p)?;
        }
        Trigger::parse(&self.trigger)?;
        if self.scale_m.is_some_and(|s| !(s.is_finite() && s > 0.0)) {
            return bad("scale_m", "must be a positive number of metres per unit");
        }
        if !self.offset_m.is_finite() {
            return bad("offset_m", "must be finite");
        }
        if self.width == Some(0)
            || self.height == Some(0)
            || self.width.unwrap_or(1) > 16384
            || self.height.unwrap_or(1) > 16384
        {
            return bad("width/height", "must be 1..=16384 pixels");
        }
        if self.width.is_some() != self.height.is_some() {
            return bad("width/height", "set both or neither");
        }
        if self.frame_rate.is_some_and(|f| !(f.is_finite() && f > 0.0)) {
            return bad("frame_rate", "must be positive");
        }
        if self.exposure_us.is_some_and(|f| !(f.is_finite() && f > 0.0)) {
            return bad("exposure_us", "must be positive");
        }
        if !(1..=256).contains(&self.buffers) {
            return bad("buffers", "must be 1..=256");
        }
        if !matches!(self.clock.as_str(), "device" | "host") {
            return bad("clock", "expected device or host");
        }
        for (f, v) in [
            ("sync_t_max_ms", self.sync_t_max_ms),
            ("sync_max_wait_ms", self.sync_max_wait_ms),
            ("lost_after_s", self.lost_after_s),
            ("reconnect_min_s", self.reconnect_min_s),
            ("reconnect_max_s", self.reconnect_max_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 3600.0) {
                return bad(f, "must be positive (at most an hour)");
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triggers_parse_and_bad_ones_are_named() {
        assert_eq!(Trigger::parse("free-run").unwrap(), Trigger::FreeRun);
        assert_eq!(Trigger::parse("software").unwrap(), Trigger::Software);
        assert_eq!(Trigger::parse("line:Line1").unwrap(), Trigger::Line("Line1".into()));
        for s in ["line:", "hardware", ""] {
            assert!(Trigger::parse(s).unwrap_err().to_string().contains("line:NAME"), "{s}");
        }
    }

    #[test]
    fn the_defaults_validate_and_each_bound_is_checked() {
        GenicamConfig::default().validate().unwrap();
        let with = |f: &dyn Fn(&mut GenicamConfig)| {
            let mut c = GenicamConfig::default();
            f(&mut c);
            c.validate().unwrap_err().to_string()
        };
        assert!(with(&|c| c.scale_m = Some(0.0)).contains("scale_m"));
        assert!(with(&|c| c.buffers = 0).contains("buffers"));
        assert!(with(&|c| c.buffers = 257).contains("buffers"));
        assert!(with(&|c| c.width = Some(0)).contains("width"));
        assert!(with(&|c| c.height = Some(424)).contains("both or neither"));
        assert!(with(&|c| c.clock = "ptp".into()).contains("clock"));
        assert!(with(&|c| c.pixel_format = Some("Mono8".into())).contains("Mono8"));
        assert!(with(&|c| c.lost_after_s = 0.0).contains("lost_after_s"));
        let ok = GenicamConfig {
            buffers: 256,
            ..Default::default()
        };
        ok.validate().unwrap();
    }
}
