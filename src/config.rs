//! The one configuration tree, read from one TOML file: it gathers the
//! stages' sections (each stage defines its own and receives only it),
//! validates every one at load, and prints itself as documented TOML
//! (`asparagus-vision config --defaults`), each field's doc comment above it.

use std::path::Path;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::backend::GpuConfig;
use crate::cloud::CloudConfig;
use crate::cluster::ClusterConfig;
use crate::engine::{EngineConfig, EngineSettings};
use crate::error::{Error, Result};
use crate::perceive::PerceiveConfig;
use crate::rig::{CameraSection, EncoderSection, HomographySection, MountSection, RigSections};
use crate::soil::SoilConfig;
use crate::spear::{CpFilterConfig, SpearModelConfig, TopViewConfig};
use crate::track::arm::ArmConfig;
use crate::track::motion::{GalilConfig, Workspace};
use crate::track::register::RegisterConfig;

/// The whole configuration; every field has a default.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Depth image to organised cloud: which returns become points.
    pub cloud: CloudConfig,
    /// The soil plane and the soil band removed with it.
    pub soil: SoilConfig,
    /// Euclidean clusters.
    pub cluster: ClusterConfig,
    /// The band-wise closest-point filter (flying pixels).
    pub cp_filter: CpFilterConfig,
    /// Spear models.
    pub model: SpearModelConfig,
    /// Lengths of detections whose top may be hidden left out of the register's mean.
    pub top_view: TopViewConfig,
    /// The asparagus register: tracking and confirmation.
    pub register: RegisterConfig,
    /// The harvesting arm, its target strategy and the rails it drives.
    pub arm: ArmConfig,
    /// The engine's run loop.
    pub engine: EngineSettings,
    /// Ground-speed regulation: constant (the vehicle's own) or adaptive.
    pub ground_speed: crate::track::ground_speed::GroundSpeedConfig,
    /// The GPU backend's adapter.
    pub gpu: GpuConfig,
    /// The depth camera's calibration (default: the source's, when it has one).
    pub camera: Option<CameraSection>,
    /// Where the depth camera sits (default: the source's, when it has one).
    pub mount: Option<MountSection>,
    /// RGB → depth homography (default: the source's, when it has one).
    pub homography: Option<HomographySection>,
    /// The wheel encoder.
    pub encoder: EncoderSection,
    /// The motion controller: address, units, speeds, the gripper's output.
    pub galil: GalilConfig,
    /// The box every motion target is checked against before anything is
    /// sent, metres: `min = [x, y, z]`, `max = [x, y, z]`. Required with a
    /// real controller; the simulator and the model default to x 0..1.2,
    /// y -0.35..0.35, z 0..0.3.
    pub workspace: Option<Workspace>,
    /// A ROS 2 bag source's topics (`run --source mcap:FILE`).
    pub mcap: crate::io::mcap_source::Topics,
    /// A GenICam camera's set-up (`run --source genicam:ID`).
    pub genicam: crate::io::genicam::GenicamConfig,
}

impl Config {
    /// Read a TOML configuration file; absent fields take their defaults.
    /// Every section is validated: an error names the file, the section, the
    /// field and the allowed range.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::parse(&text).map_err(|e| Error::format(path, e.to_string()))
    }

    /// [`Config::load`] from text.
    pub fn parse(text: &str) -> Result<Self> {
        let cfg: Config = toml::from_str(text).map_err(|e| Error::Config(format!("TOML: {e}")))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Every section in range.
    pub fn validate(&self) -> Result<()> {
        self.cloud.validate()?;
        self.soil.validate()?;
        self.cluster.validate()?;
        self.cp_filter.validate()?;
        self.model.validate()?;
        self.top_view.validate()?;
        self.register.validate()?;
        self.engine().arm.validate()?;
        self.ground_speed.validate()?;
        self.genicam.validate()?;
        if let Some(m) = &self.mount {
            m.validate()?;
        }
        self.engine.validate()
    }

    /// The rails the `[galil]` and `[workspace]` sections describe.
    pub fn rails(&self) -> crate::track::motion::RailsConfig {
        self.galil
            .rails(self.workspace.clone().unwrap_or_else(Workspace::simulated))
    }

    /// The rig's sections, for [`crate::rig::Rig::resolve`].
    pub fn rig_sections(&self) -> RigSections<'_> {
        RigSections {
            camera: self.camera.as_ref(),
            mount: self.mount.as_ref(),
            homography: self.homography.as_ref(),
            encoder: &self.encoder,
        }
    }

    /// The per-frame geometry's sections, as the perceivers take them (CP filter on).
    pub fn perceive(&self) -> PerceiveConfig {
        PerceiveConfig {
            soil: self.soil.clone(),
            cluster: self.cluster.clone(),
            cp_filter: self.cp_filter.clone(),
            model: self.model.clone(),
            no_cp_filter: false,
        }
    }

    /// The engine's sections, as `run` and `eval harvest` build it (field
    /// frames); the arm takes its rails from `[galil]` and `[workspace]`.
    pub fn engine(&self) -> EngineConfig {
        let mut arm = self.arm.clone();
        arm.rails = self.rails();
        arm.grip_bit = self.galil.grip_bit;
        arm.motion_timeout_s = self.galil.motion_timeout_s;
        EngineConfig {
            cloud: self.cloud.clone(),
            perceive: self.perceive().for_field(),
            register: self.register.clone(),
            arm,
            top_view: self.top_view.clone(),
            engine: self.engine.clone(),
            ground_speed: self.ground_speed.clone(),
        }
    }

    /// This configuration as TOML with each field's documentation above it
    /// (unset optional fields as comments); it reads back to the same tree.
    pub fn to_documented_toml(&self) -> Result<String> {
        let text = toml::to_string(self).map_err(|e| Error::Config(format!("TOML: {e}")))?;
        let schema = serde_json::to_value(schemars::schema_for!(Config))
            .map_err(|e| Error::Config(format!("configuration schema: {e}")))?;
        Ok(document(&text, &schema))
    }
}

/// Interleave `text` (TOML as `toml` writes a struct: keys, then `[a.b]`
/// tables in field order) with the descriptions in `schema`.
fn document(text: &str, schema: &Value) -> String {
    let mut out = String::from(
        "# asparagus-vision configuration: every field, at its default unless set.\n\
         # Read back with `asparagus-vision --config FILE ...`.\n",
    );
    let mut path: Vec<String> = Vec::new();
    let mut written: Vec<String> = Vec::new();
    // Tables that are there; a key of none of these, never written, is unset.
    let headers: Vec<String> = text
        .lines()
        .filter_map(|l| l.trim().strip_prefix('[').and_then(|l| l.strip_suffix(']')))
        .map(str::to_string)
        .collect();
    let flush_unset = |out: &mut String, path: &[String], written: &[String]| {
        for (key, prop) in properties(schema, path) {
            let table = path.iter().cloned().chain([key.clone()]).collect::<Vec<_>>().join(".");
            if !written.contains(&key) && !headers.contains(&table) {
                comment(out, prop);
                out.push_str(&format!("# {key} = (unset)\n"));
            }
        }
    };
    for line in text.lines() {
        let trimmed = line.trim();
        if let Some(header) = trimmed.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            flush_unset(&mut out, &path, &written);
            written.clear();
            path = header.split('.').map(str::to_string).collect();
            let (parent, key) = path.split_at(path.len() - 1);
            out.push('\n');
            if let Some(prop) = properties(schema, parent)
                .into_iter()
                .find(|(k, _)| *k == key[0])
                .map(|(_, p)| p)
            {
                comment(&mut out, prop);
            }
            out.push_str(line);
            out.push('\n');
        } else if let Some((key, _)) = trimmed.split_once(" = ") {
            let key = key.trim().to_string();
            if let Some(prop) = properties(schema, &path)
                .into_iter()
                .find(|(k, _)| *k == key)
                .map(|(_, p)| p)
            {
                comment(&mut out, prop);
            }
            written.push(key);
            out.push_str(line);
            out.push('\n');
        } else if !trimmed.is_empty() {
            out.push_str(line);
            out.push('\n');
        }
    }
    flush_unset(&mut out, &path, &written);
    out
}

/// The object schema a property refers to (through `$ref`, or an optional's `anyOf`).
fn resolve<'a>(schema: &'a Value, prop: &'a Value) -> &'a Value {
    if let Some(r) = prop.get("$ref").and_then(Value::as_str) {
        let name = r.rsplit('/').next().unwrap_or("");
        return schema.get("$defs").and_then(|d| d.get(name)).unwrap_or(prop);
    }
    if let Some(alts) = prop.get("anyOf").and_then(Value::as_array) {
        if let Some(r) = alts.iter().find(|a| a.get("$ref").is_some()) {
            return resolve(schema, r);
        }
    }
    prop
}

/// The properties (name, schema) of the table at `path`, in schema order.
fn properties<'a>(schema: &'a Value, path: &[String]) -> Vec<(String, &'a Value)> {
    let mut node = schema;
    for key in path {
        match node.get("properties").and_then(|p| p.get(key)) {
            Some(p) => node = resolve(schema, p),
            None => return Vec::new(),
        }
    }
    match node.get("properties").and_then(Value::as_object) {
        Some(m) => m.iter().map(|(k, v)| (k.clone(), v)).collect(),
        None => Vec::new(),
    }
}

/// A property's description as `#` lines of at most about 78 columns.
fn comment(out: &mut String, prop: &Value) {
    let Some(text) = prop.get("description").and_then(Value::as_str) else {
        return;
    };
    let mut line = String::from("#");
    for word in text.split_whitespace() {
        if line.len() + word.len() > 78 && line.len() > 1 {
            out.push_str(&line);
            out.push('\n');
            line = String::from("#");
        }
        line.push(' ');
        line.push_str(word);
    }
    out.push_str(&line);
    out.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_through_documented_toml() {
        let c = Config::default();
        let text = c.to_documented_toml().unwrap();
        assert_eq!(Config::parse(&text).unwrap(), c, "{text}");
        // Every section has its header and its doc; fields carry theirs.
        for s in [
            "[cloud]",
            "[soil.ransac]",
            "[galil]",
            "[encoder]",
            "[engine]",
            "[register]",
            "[gpu]",
        ] {
            assert!(text.contains(s), "{s} missing:\n{text}");
        }
        assert!(
            text.contains("# Inlier distance ψ5, metres (default 0.01).\nthreshold = 0.01"),
            "{text}"
        );
        assert!(
            text.contains("# crop = (unset)")
                && text.contains("# adapter = (unset)")
                && text.contains("# workspace = (unset)")
                && text.contains("# mount = (unset)"),
            "{text}"
        );
        // A changed value reads back changed.
        let mut d = c.clone();
        d.cloud.z_max = 2.5;
        d.arm.strategy = crate::track::schedule::Strategy::Lookahead;
        assert_eq!(Config::parse(&d.to_documented_toml().unwrap()).unwrap(), d);
    }

    #[test]
    fn bad_values_are_refused_naming_section_and_field() {
        for (toml, want) in [
            ("[soil.ransac]\nthreshold = nan\n", "[soil.ransac] threshold"),
            ("[soil.ransac]\nhypotheses = 0\n", "[soil.ransac] hypotheses = 0"),
            (
                "[soil.ransac]\nrefine_rounds = 4294967295\n",
                "[soil.ransac] refine_rounds = 4294967295",
            ),
            ("[soil.mhm]\nrefine_rounds = 101\n", "[soil.mhm] refine_rounds"),
            ("[cluster]\ntolerance = -0.02\n", "[cluster] tolerance = -0.02"),
            (
                "[cluster]\nmin_size = 30\nmax_size = 20\n",
                "[cluster] min_size = 30 exceeds max_size = 20",
            ),
            ("[cp_filter]\nbands = 0\n", "[cp_filter] bands = 0"),
            ("[cp_filter]\nthreshold = -1.0\n", "[cp_filter] threshold = -1"),
            ("[cp_filter]\nshift_steps = 5\n", "[cp_filter] shift_steps = 5"),
            ("[model]\nmax_lean_deg = nan\n", "[model] max_lean_deg"),
            ("[cloud]\nz_max = inf\n", "[cloud] z_max"),
            ("[engine]\narm_rate_hz = 0.0\n", "[engine] arm_rate_hz = 0"),
            ("[register]\nd_t = -1.0\n", "[register] d_t"),
            ("[galil]\nspeed = [1.0, 0.0, 1.0]\n", "[galil] speed[1] = 0"),
            ("[galil]\ngrip_bit = 64\n", "[galil] grip_bit = 64"),
            (
                "[workspace]\nmin = [0.0, 1.0, 0.0]\nmax = [1.0, 0.5, 1.0]\n",
                "[workspace] min[1]",
            ),
            ("[mount]\nheight = 0.0\ntilt_deg = 30.0\n", "[mount] height = 0"),
        ] {
            let e = Config::parse(toml).unwrap_err().to_string();
            assert!(e.contains(want), "{toml:?}: {e}");
        }
        let e = Config::parse("[cluster]\ntolerence = 0.02\n").unwrap_err().to_string();
        assert!(e.contains("tolerence"), "{e}");
    }
}
