//! `mcap:FILE`: a ROS 2 bag in MCAP (rosbag2's default storage; the `.mcap`
//! file, or the folder `ros2 bag record` writes around it) as a frame
//! source. Each depth image (`sensor_msgs/msg/Image`, `16UC1` in mm or
//! `32FC1` in m) is a frame; it takes the newest RGB image (`rgb8`/`bgr8`
//! Image, or a JPEG/PNG `CompressedImage`), encoder count and odometry at or
//! before it, and the boxes a recorded run masked it with (same stamp). The
//! calibration is the configuration's, else the rig a recording carries
//! (`/asparagus/rig`), else the first `sensor_msgs/msg/CameraInfo`.
//!
//! The file is read twice, streaming: once at open to list its topics,
//! then frame by frame; no message is held longer than its frame needs it.
//! A file cut short (its recorder lost power) gives the frames before the
//! cut, then one unreadable frame saying where it ended.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::mcap_read::{messages, next_message, open_reader, Messages};
use super::ros::msgs::{self, CompressedImage, Image};
use super::source::{DataFrame, FrameSource};
use crate::calib::CameraCalibration;
use crate::error::{Error, Result};
use crate::frame::{DepthFrame, RgbFrame};
use crate::rig::RigHints;

/// `[mcap]`: which topics of a bag feed a frame; unset, each is found by
/// its type (and *depth* in the name); `run --depth-topic` etc. override.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Topics {
    /// The depth `sensor_msgs/msg/Image` topic (16UC1 mm or 32FC1 m).
    pub depth: Option<String>,
    /// The colour Image or CompressedImage topic.
    pub rgb: Option<String>,
    /// The depth camera's `sensor_msgs/msg/CameraInfo` topic.
    pub camera_info: Option<String>,
    /// A `nav_msgs/msg/Odometry` topic (counts from its x when the bag has no encoder topic).
    pub odometry: Option<String>,
}

/// A topic of the bag: its name, type and message count.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TopicInfo {
    pub topic: String,
    pub schema: String,
    pub messages: u64,
}

/// The topics a recording of this project writes.
pub mod topic {
    pub const DEPTH: &str = "/camera/depth/image_raw";
    pub const INFO: &str = "/camera/depth/camera_info";
    pub const RGB: &str = "/camera/color/image_raw";
    pub const ENCODER: &str = "/asparagus/encoder";
    pub const BOXES: &str = "/asparagus/boxes";
    pub const RIG: &str = "/asparagus/rig";
    pub const CLOUD: &str = "/asparagus/residual";
    pub const SPEARS: &str = "/asparagus/spears";
    pub const REGISTER: &str = "/asparagus/register";
    pub const TARGETS: &str = "/asparagus/targets";
    pub const ARM: &str = "/asparagus/arm";
    pub const TF: &str = "/tf";
}

/// A bag's frames.
pub struct McapSource {
    path: PathBuf,
    topics: Vec<TopicInfo>,
    depth: String,
    rgb: Option<String>,
    info: Option<String>,
    odometry: Option<String>,
    has_boxes: bool,
    has_encoder: bool,
    rig: RigHints,
    calib: CameraCalibration,
    reader: Messages,
    /// The message read past the last frame (the next frame's first).
    pending: Option<mcap::Message<'static>>,
    last_rgb: Option<RgbFrame>,
    last_counts: Option<i64>,
    /// The encoder scale, for counts from odometry (metres / λ).
    metres_per_count: f64,
    next: u64,
    /// The reader failed: the file ends there.
    broken: bool,
}

/// The `.mcap` file of a path (a rosbag2 folder holds one).
fn resolve(path: &Path) -> Result<PathBuf> {
    if !path.is_dir() {
        return Ok(path.to_path_buf());
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| Error::io(path, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(Error::format(path, "a folder with no .mcap file")),
        n => Err(Error::format(path, format!("{n} .mcap files (split bags): name one"))),
    }
}

/// Every topic of an MCAP file with its type and message count.
pub fn list_topics(path: &Path) -> Result<Vec<TopicInfo>> {
    let (topics, cut) = scan(&resolve(path)?)?;
    match cut {
        Some(e) => Err(e),
        None => Ok(topics),
    }
}

/// The topics of the messages that read, and the error that stopped the
/// reading early (a file cut short: a recorder that lost power), if one did.
fn scan(path: &Path) -> Result<(Vec<TopicInfo>, Option<Error>)> {
    let mut t: BTreeMap<String, TopicInfo> = BTreeMap::new();
    let mut cut = None;
    for m in messages(path)? {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                cut = Some(e);
                break;
            }
        };
        let e = t.entry(m.channel.topic.clone()).or_insert_with(|| TopicInfo {
            topic: m.channel.topic.clone(),
            schema: m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
            messages: 0,
        });
        e.messages += 1;
    }
    Ok((t.into_values().collect(), cut))
}

impl McapSource {
    /// Open a bag. `calib` (the configuration's camera) wins over what the bag has.
    pub fn open(path: &Path, want: &Topics, calib: Option<CameraCalibration>) -> Result<Self> {
        let path = resolve(path)?;
        let (topics, cut) = scan(&path)?;
        if topics.is_empty() {
            return Err(cut.unwrap_or_else(|| Error::format(&path, "no messages")));
        }
        if let Some(e) = cut {
            tracing::warn!("{e}: the frames before it are read");
        }
        let listing = || {
            topics
                .iter()
                .map(|t| format!("{} ({}, {})", t.topic, t.schema, t.messages))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let of_type =
            |ty: &[&str]| -> Vec<&TopicInfo> { topics.iter().filter(|t| ty.contains(&t.schema.as_str())).collect() };
        let named = |flag: &str, name: &Option<String>, ty: &[&str]| -> Result<Option<String>> {
            match name {
                None => Ok(None),
                Some(n) => match topics.iter().find(|t| &t.topic == n) {
                    Some(t) if ty.contains(&t.schema.as_str()) => Ok(Some(n.clone())),
                    Some(t) => Err(Error::format(
                        &path,
                        format!(
                            "{flag} {n} is {}, not {}; the bag has: {}",
                            t.schema,
                            ty.join(" or "),
                            listing()
                        ),
                    )),
                    None => Err(Error::format(
                        &path,
                        format!("no topic {n} ({flag}); the bag has: {}", listing()),
                    )),
                },
            }
        };
        const IMAGE: &[&str] = &["sensor_msgs/msg/Image"];
        const COLOUR: &[&str] = &["sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"];
        const INFO: &[&str] = &["sensor_msgs/msg/CameraInfo"];
        const ODOM: &[&str] = &["nav_msgs/msg/Odometry"];
        let depth = match named("--depth-topic", &want.depth, IMAGE)? {
            Some(d) => d,
            None => {
                let images = of_type(IMAGE);
                let by_name: Vec<_> = images.iter().filter(|t| t.topic.contains("depth")).collect();
                match (by_name.as_slice(), images.as_slice()) {
                    ([one], _) => one.topic.clone(),
                    ([], [one]) => one.topic.clone(),
                    _ => {
                        return Err(Error::format(
                            &path,
                            format!(
                                "which topic is depth? name it with --depth-topic; the bag has: {}",
                                listing()
                            ),
                        ))
                    }
                }
            }
        };
        let rgb = match named("--rgb-topic", &want.rgb, COLOUR)? {
            Some(r) => Some(r),
            None => {
                let c: Vec<_> = of_type(COLOUR).into_iter().filter(|t| t.topic != depth).collect();
                c.iter()
                    .find(|t| t.topic.contains("color") || t.topic.contains("rgb"))
                    .or(c.first())
                    .map(|t| t.topic.clone())
            }
        };
        let info = match named("--info-topic", &want.camera_info, INFO)? {
            Some(i) => Some(i),
            None => {
                let c = of_type(INFO);
                let ns = depth.rsplit_once('/').map(|(n, _)| n).unwrap_or("");
                c.iter()
                    .find(|t| t.topic.starts_with(ns) && !ns.is_empty())
                    .or(c.first())
                    .map(|t| t.topic.clone())
            }
        };
        let odometry = match named("--odometry-topic", &want.odometry, ODOM)? {
            Some(o) => Some(o),
            None => of_type(ODOM).first().map(|t| t.topic.clone()),
        };
        let has = |name: &str| topics.iter().any(|t| t.topic == name);
        let mut src = McapSource {
            reader: open_reader(&path)?,
            path: path.clone(),
            has_boxes: has(topic::BOXES),
            has_encoder: has(topic::ENCODER),
            topics: topics.clone(),
            depth,
            rgb,
            info,
            odometry,
            rig: RigHints::default(),
            calib: crate::sim::kinect_v2(),
            pending: None,
            last_rgb: None,
            last_counts: None,
            metres_per_count: 1e-4,
            next: 0,
            broken: false,
        };
        src.rig = src.find_rig()?;
        src.calib = match calib.or(src.rig.camera.clone()) {
            Some(c) => c,
            None => src.first_camera_info()?,
        };
        src.rig.camera = Some(src.calib.clone());
        if let Some(l) = src.rig.metres_per_count {
            src.metres_per_count = l;
        }
        Ok(src)
    }

    /// The bag's topics.
    pub fn topics(&self) -> &[TopicInfo] {
        &self.topics
    }

    /// Does the bag carry the boxes a recorded run masked with?
    pub fn has_boxes(&self) -> bool {
        self.has_boxes
    }

    /// The rig a recording of this project stores on `/asparagus/rig`.
    fn find_rig(&self) -> Result<RigHints> {
        if !self.topics.iter().any(|t| t.topic == topic::RIG) {
            return Ok(RigHints::default());
        }
        for m in messages(&self.path)? {
            let Ok(m) = m else { break };
            if m.channel.topic == topic::RIG {
                let text = msgs::decode_string(&m.data).map_err(|e| Error::format(&self.path, e.to_string()))?;
                return RigHints::parse(&text, &self.path);
            }
        }
        Ok(RigHints::default())
    }

    /// The calibration of the first CameraInfo on the depth camera's topic.
    fn first_camera_info(&self) -> Result<CameraCalibration> {
        let Some(info) = &self.info else {
            return Err(Error::Config(format!(
                "mcap:{}: no sensor_msgs/msg/CameraInfo and no calibration: set [camera] in the configuration",
                self.path.display()
            )));
        };
        for m in messages(&self.path)? {
            let Ok(m) = m else { break };
            if &m.channel.topic == info {
                return msgs::decode_camera_info(&m.data, 0.001)
                    .map_err(|e| Error::format(&self.path, format!("{info}: {e}")));
            }
        }
        Err(Error::format(&self.path, format!("{info} has no message")))
    }

    fn read_next(&mut self) -> Result<Option<mcap::Message<'static>>> {
        if let Some(m) = self.pending.take() {
            return Ok(Some(m));
        }
        if self.broken {
            return Ok(None);
        }
        match next_message(&mut self.reader, &self.path) {
            Ok(m) => Ok(m),
            Err(e) => {
                self.broken = true;
                Err(e)
            }
        }
    }

    /// A depth image as a frame: `16UC1` (mm, scaled to the calibration's
    /// unit) or `32FC1` (m; NaN, inf and 0 are no return).
    fn depth_frame(&self, m: &mcap::Message) -> Result<DepthFrame> {
        let img = Image::decode(&m.data)?;
        let c = &self.calib;
        if (img.width, img.height) != (c.width, c.height) {
            return Err(Error::Frame(format!(
                "{}: depth image {}x{}, but the calibration is {}x{}",
                self.depth, img.width, img.height, c.width, c.height
            )));
        }
        img.check_pixels(if img.encoding == "32FC1" { 4 } else { 2 })?;
        let n = img.width as usize * img.height as usize;
        let mut data = Vec::with_capacity(n);
        let unit = c.depth_scale;
        match img.encoding.as_str() {
            "16UC1" | "mono16" => {
                let mm_to_units = 0.001 / unit;
                for v in 0..img.height {
                    for px in img.row(v, 2)?.chunks_exact(2) {
                        let raw = if img.big_endian {
                            u16::from_be_bytes([px[0], px[1]])
                        } else {
                            u16::from_le_bytes([px[0], px[1]])
                        };
                        data.push(if mm_to_units == 1.0 {
                            raw
                        } else {
                            (raw as f64 * mm_to_units).round().min(65535.0) as u16
                        });
                    }
                }
            }
            "32FC1" => {
                for v in 0..img.height {
                    for px in img.row(v, 4)?.chunks_exact(4) {
                        let b = [px[0], px[1], px[2], px[3]];
                        let m = if img.big_endian {
                            f32::from_be_bytes(b)
                        } else {
                            f32::from_le_bytes(b)
                        };
                        let u = m as f64 / unit;
                        data.push(if u.is_finite() && u > 0.0 {
                            u.round().min(65535.0) as u16
                        } else {
                            0
                        });
                    }
                }
            }
            e => {
                return Err(Error::Frame(format!(
                    "{}: depth encoding {e:?} (16UC1 in mm or 32FC1 in m)",
                    self.depth
                )))
            }
        }
        let mut d = DepthFrame::new(img.width, img.height, data)?;
        d.timestamp = img.header.t;
        Ok(d)
    }

    fn rgb_frame(&self, m: &mcap::Message) -> Result<RgbFrame> {
        let schema = m.channel.schema.as_ref().map(|s| s.name.as_str()).unwrap_or("");
        if schema == "sensor_msgs/msg/CompressedImage" {
            let c = CompressedImage::decode(&m.data)?;
            let mut f = super::rgb_image::decode_rgb(&self.path, c.data)
                .map_err(|e| Error::Frame(format!("{} ({}): {e}", m.channel.topic, c.format)))?;
            f.timestamp = c.header.t;
            return Ok(f);
        }
        let img = Image::decode(&m.data)?;
        let swap = match img.encoding.as_str() {
            "rgb8" => false,
            "bgr8" => true,
            e => {
                return Err(Error::Frame(format!(
                    "{}: colour encoding {e:?} (rgb8 or bgr8)",
                    m.channel.topic
                )))
            }
        };
        if img.width as u64 * img.height as u64 > super::depth_image::max_pixels() {
            return Err(Error::Frame(format!(
                "{}: {}x{} is too large",
                m.channel.topic, img.width, img.height
            )));
        }
        let mut data = Vec::with_capacity(3 * img.width as usize * img.height as usize);
        for v in 0..img.height {
            for px in img.row(v, 3)?.chunks_exact(3) {
                data.extend_from_slice(&if swap {
                    [px[2], px[1], px[0]]
                } else {
                    [px[0], px[1], px[2]]
                });
            }
        }
        Ok(RgbFrame {
            width: img.width,
            height: img.height,
            data,
            timestamp: img.header.t,
        })
    }

    /// Take in a message that is not a frame's depth image.
    fn absorb(&mut self, m: &mcap::Message, frame: Option<&mut DataFrame>) -> Result<()> {
        let t = m.channel.topic.as_str();
        if Some(t) == self.rgb.as_deref() {
            let rgb = self.rgb_frame(m)?;
            match frame {
                Some(f) => f.rgb = Some(rgb),
                None => self.last_rgb = Some(rgb),
            }
        } else if t == topic::ENCODER {
            let (_, c) = msgs::decode_encoder_count(&m.data)?;
            self.last_counts = Some(c as i64);
            if let Some(f) = frame {
                f.encoder_counts = Some(c as i64);
            }
        } else if t == topic::BOXES {
            if let Some(f) = frame {
                let (_, b, shift) = msgs::decode_box_array(&m.data)?;
                f.boxes = Some(b);
                f.box_shift = shift;
            }
        } else if Some(t) == self.odometry.as_deref() && !self.has_encoder {
            // Counts from the odometry's x: the distance over λ.
            let (_, p) = msgs::decode_odometry(&m.data)?;
            let c = (p[0] / self.metres_per_count).round();
            if c.is_finite() && c.abs() < 9e15 {
                self.last_counts = Some(c as i64);
                if let Some(f) = frame {
                    f.encoder_counts = Some(c as i64);
                }
            }
        }
        Ok(())
    }
}

impl FrameSource for McapSource {
    fn next_frame(&mut self) -> Result<Option<DataFrame>> {
        // Up to the next depth image, keeping the newest of the others.
        let d = loop {
            let Some(m) = self.read_next()? else {
                return Ok(None);
            };
            if m.channel.topic == self.depth {
                break m;
            }
            // A bad side message (a corrupt RGB image) costs that message only.
            if let Err(e) = self.absorb(&m, None) {
                tracing::warn!("{}: {}: {e}", self.path.display(), m.channel.topic);
            }
        };
        let seq = self.next;
        self.next += 1;
        let depth = self.depth_frame(&d);
        let mut f = DataFrame {
            seq,
            depth: DepthFrame {
                width: 0,
                height: 0,
                data: Vec::new(),
                timestamp: 0.0,
            },
            rgb: self.last_rgb.take(),
            encoder_counts: self.last_counts,
            truth: None,
            labels: None,
            truth_boxes: None,
            boxes: None,
            box_shift: [0.0; 3],
        };
        // The messages logged at the depth image's own time belong to its frame.
        let mut side = Ok(());
        while let Some(m) = self.read_next()? {
            if m.log_time != d.log_time || m.channel.topic == self.depth {
                self.pending = Some(m);
                break;
            }
            if let Err(e) = self.absorb(&m, Some(&mut f)) {
                side = Err(e);
            }
        }
        f.depth = depth.map_err(|e| Error::Frame(format!("{} frame {seq}: {e}", self.path.display())))?;
        side.map_err(|e| Error::Frame(format!("{} frame {seq}: {e}", self.path.display())))?;
        Ok(Some(f))
    }

    fn depth_calibration(&self) -> &CameraCalibration {
        &self.calib
    }

    fn name(&self) -> String {
        format!("mcap:{}", self.path.display())
    }

    fn rig(&self) -> RigHints {
        self.rig.clone()
    }
}
