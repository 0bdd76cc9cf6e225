//! `cameras`: what each camera source this build has finds (GenICam devices
//! through aravis, Kinect v2 through libfreenect2).

use serde::Serialize;

use super::{Ctx, Report};

#[derive(Serialize)]
struct CamerasReport {
    /// `None` when this build has no GenICam support.
    genicam: Option<serde_json::Value>,
    kinect2: Option<serde_json::Value>,
    /// What each missing source needs.
    notes: Vec<String>,
}

impl Report for CamerasReport {
    fn text(&self) -> String {
        let mut s = String::new();
        if let Some(serde_json::Value::Array(devs)) = &self.genicam {
            s += &format!("GenICam: {} camera(s)\n", devs.len());
            for d in devs {
                let f = |k: &str| d[k].as_str().unwrap_or("").to_string();
                let formats: Vec<&str> = d["pixel_formats"]
                    .as_array()
                    .map(|a| a.iter().filter_map(|v| v.as_str()).collect())
                    .unwrap_or_default();
                s += &format!(
                    "  genicam:{}  {} {} serial {} ({} at {}): {}{}\n",
                    f("id"),
                    f("vendor"),
                    f("model"),
                    f("serial"),
                    f("protocol"),
                    f("address"),
                    formats.join(" "),
                    d["error"].as_str().map(|e| format!(" [{e}]")).unwrap_or_default()
                );
            }
        }
        if let Some(serde_json::Value::Array(serials)) = &self.kinect2 {
            s += &format!("Kinect v2: {} device(s)\n", serials.len());
            for k in serials {
                s += &format!("  kinect2:{}\n", k.as_str().unwrap_or(""));
            }
        }
        for n in &self.notes {
            s += &format!("{n}\n");
        }
        s
    }
}

pub fn run(ctx: &Ctx) -> anyhow::Result<()> {
    #[cfg_attr(all(feature = "genicam", feature = "kinect2"), allow(unused_mut))]
    let mut notes = Vec::new();
    #[cfg(feature = "genicam")]
    let genicam = Some(serde_json::to_value(asparagus_vision::io::genicam::list())?);
    #[cfg(not(feature = "genicam"))]
    let genicam = {
        notes.push("GenICam: not in this build (cargo build --features genicam; needs libaravis-dev)".to_string());
        None
    };
    #[cfg(feature = "kinect2")]
    let kinect2 = Some(serde_json::to_value(asparagus_vision::io::kinect2::serials()?)?);
    #[cfg(not(feature = "kinect2"))]
    let kinect2 = {
        notes.push("Kinect v2: not in this build (scripts/install-libfreenect2, then --features kinect2)".to_string());
        None
    };
    ctx.emit(&CamerasReport {
        genicam,
        kinect2,
        notes,
    })
}
