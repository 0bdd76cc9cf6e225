//! `run --record FILE.mcap`: what the engine saw and decided, as a ROS 2 bag
//! in MCAP that Foxglove, rerun and `rosbags` open. In: the depth image
//! (`16UC1`), its CameraInfo, the RGB image, the encoder count and the
//! boxes each frame was masked with. Out: the residual points with their
//! cluster labels (PointCloud2, CPU backend), the spear models, the
//! register and the current target (MarkerArray), the arm's commands and
//! replies, and the frame tree world → robot → camera (TFMessage). The rig
//! goes first, as TOML on `/asparagus/rig`, so a replay of the file
//! (`run --source mcap:FILE`) runs on exactly the recorded rig.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use glam::DQuat;
use serde::Serialize;

use super::UsedBoxes;
use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::io::mcap_source::topic;
use crate::io::ros::msgs::{self, Header, Image, Marker};
use crate::io::source::DataFrame;
use crate::rig::Rig;
use crate::track::arm::ArmState;
use crate::track::motion::MotionController;

/// Frame names of the recording's tree.
const WORLD: &str = "world";
const ROBOT: &str = "robot";
const CAMERA: &str = "camera";
const CAMERA_RGB: &str = "camera_rgb";

/// What a recording holds, for the run's report.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RecordReport {
    pub path: PathBuf,
    pub messages: u64,
    pub bytes: u64,
    /// Topic → message count.
    pub topics: BTreeMap<String, u64>,
}

/// An MCAP file being written.
pub struct Recorder {
    path: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, u16>,
    counts: BTreeMap<String, u64>,
    rig: Rig,
    sequence: u32,
}

/// The topics and their types.
const CHANNELS: &[(&str, &str)] = &[
    (topic::RIG, "std_msgs/msg/String"),
    (topic::DEPTH, "sensor_msgs/msg/Image"),
    (topic::INFO, "sensor_msgs/msg/CameraInfo"),
    (topic::RGB, "sensor_msgs/msg/Image"),
    (topic::ENCODER, "asparagus_msgs/msg/EncoderCount"),
    (topic::BOXES, "asparagus_msgs/msg/BoxArray"),
    (topic::CLOUD, "sensor_msgs/msg/PointCloud2"),
    (topic::SPEARS, "visualization_msgs/msg/MarkerArray"),
    (topic::REGISTER, "visualization_msgs/msg/MarkerArray"),
    (topic::TARGETS, "visualization_msgs/msg/MarkerArray"),
    (topic::ARM, "asparagus_msgs/msg/ArmEvent"),
    (topic::TF, "tf2_msgs/msg/TFMessage"),
];

fn ns(t: f64) -> u64 {
    (t * 1e9).round().max(0.0) as u64
}

impl Recorder {
    /// Create `path` and write the rig (with the simulator's `seed`, when simulated).
    pub fn create(path: &Path, rig: &Rig, seed: Option<u64>) -> Result<Self> {
        let bad = |e: mcap::McapError| Error::format(path, format!("MCAP: {e}"));
        let f = File::create(path).map_err(|e| Error::io(path, e))?;
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .compression(Some(mcap::Compression::Zstd))
            .create(BufWriter::new(f))
            .map_err(bad)?;
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        let mut channels = BTreeMap::new();
        for &(name, ty) in CHANNELS {
            let sid = match schemas.get(ty) {
                Some(&s) => s,
                None => {
                    let text = msgs::schema_of(ty).ok_or_else(|| Error::Config(format!("no schema for {ty}")))?;
                    let s = w.add_schema(ty, "ros2msg", text.as_bytes()).map_err(bad)?;
                    schemas.insert(ty, s);
                    s
                }
            };
            let id = w.add_channel(sid, name, "cdr", &BTreeMap::new()).map_err(bad)?;
            channels.insert(name, id);
        }
        let mut r = Recorder {
            path: path.to_path_buf(),
            w,
            channels,
            counts: BTreeMap::new(),
            rig: rig.clone(),
            sequence: 0,
        };
        let text = rig.hints(seed).to_toml()?;
        r.write(topic::RIG, 0.0, &msgs::string_msg(&text))?;
        Ok(r)
    }

    fn write(&mut self, topic: &'static str, t: f64, data: &[u8]) -> Result<()> {
        let id = self.channels[topic];
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: self.sequence,
            log_time: ns(t),
            publish_time: ns(t),
        };
        self.w
            .write_to_known_channel(&header, data)
            .map_err(|e| Error::format(&self.path, format!("MCAP: {e}")))?;
        *self.counts.entry(topic.to_string()).or_default() += 1;
        Ok(())
    }

    /// A frame's input, at its time `t`, with the encoder's `count`.
    pub fn input(&mut self, f: &DataFrame, t: f64, count: u32) -> Result<()> {
        let d = &f.depth;
        // The depth image in millimetres, as 16UC1 is defined (our unit may differ).
        let mm = self.rig.camera.depth_scale / 0.001;
        let bytes: Vec<u8> = if mm == 1.0 {
            d.data.iter().flat_map(|v| v.to_le_bytes()).collect()
        } else {
            d.data
                .iter()
                .flat_map(|&v| ((v as f64 * mm).round().min(65535.0) as u16).to_le_bytes())
                .collect()
        };
        let img = Image {
            header: Header::new(t, CAMERA),
            height: d.height,
            width: d.width,
            encoding: "16UC1".into(),
            big_endian: false,
            step: 2 * d.width,
            data: &bytes,
        };
        self.write(topic::DEPTH, t, &img.encode())?;
        let info = msgs::camera_info(&Header::new(t, CAMERA), &self.rig.camera);
        self.write(topic::INFO, t, &info)?;
        if let Some(rgb) = &f.rgb {
            let img = Image {
                header: Header::new(t, CAMERA_RGB),
                height: rgb.height,
                width: rgb.width,
                encoding: "rgb8".into(),
                big_endian: false,
                step: 3 * rgb.width,
                data: &rgb.data,
            };
            self.write(topic::RGB, t, &img.encode())?;
        }
        let c = msgs::encoder_count(
            &Header::new(t, ROBOT),
            count,
            self.rig.modulus,
            self.rig.metres_per_count,
        );
        self.write(topic::ENCODER, t, &c)
    }

    /// What the engine made of the frame at `t` (`ok`: perceived, not
    /// dropped), and the arm's commands up to `t_arm`.
    pub fn output<M: MotionController>(
        &mut self,
        engine: &mut Engine<M>,
        t: f64,
        t_arm: f64,
        used: &UsedBoxes,
        ok: bool,
    ) -> Result<()> {
        if let Some((boxes, shift)) = used {
            self.write(
                topic::BOXES,
                t,
                &msgs::box_array(&Header::new(t, CAMERA_RGB), boxes, *shift),
            )?;
        }
        let x = engine.robot_x;
        let m = engine.mount();
        let q = DQuat::from_mat3(&crate::sim::render::mount_rotation(m.tilt_deg));
        let q = [q.x, q.y, q.z, q.w];
        let tf = msgs::tf_message(
            t,
            &[
                (WORLD, ROBOT, [x, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]),
                (ROBOT, CAMERA, [0.0, 0.0, m.height], q),
                (
                    CAMERA,
                    CAMERA_RGB,
                    [crate::sim::RGB_OFFSET, 0.0, 0.0],
                    [0.0, 0.0, 0.0, 1.0],
                ),
            ],
        );
        self.write(topic::TF, t, &tf)?;
        if ok {
            if let Some(cloud) = engine.residual_cloud() {
                self.write(topic::CLOUD, t, &msgs::labelled_cloud(&Header::new(t, CAMERA), &cloud))?;
            }
            let spears = &engine.last_output().spears;
            let lines: Vec<[[f64; 3]; 2]> = spears.iter().map(|s| [s.base, s.top]).collect();
            let markers: Vec<Marker> = lines
                .iter()
                .enumerate()
                .map(|(k, l)| Marker {
                    ns: "spears",
                    id: k as i32,
                    kind: 4,
                    position: [0.0; 3],
                    orientation: [0.0, 0.0, 0.0, 1.0],
                    scale: [0.012, 0.0, 0.0],
                    rgba: [0.2, 0.9, 0.2, 1.0],
                    points: l,
                    text: "",
                })
                .collect();
            self.write(topic::SPEARS, t, &msgs::marker_array(&Header::new(t, CAMERA), &markers))?;
        }
        let entries = &engine.register.entries;
        let texts: Vec<String> = entries.iter().map(|e| e.id.to_string()).collect();
        let mut markers = Vec::with_capacity(2 * entries.len());
        for (e, text) in entries.iter().zip(&texts) {
            let rgba = if e.harvested {
                [0.5, 0.5, 0.5, 0.6]
            } else if e.confirmed {
                [0.1, 0.8, 0.1, 0.9]
            } else {
                [0.9, 0.8, 0.1, 0.7]
            };
            let at = [e.base[0], e.base[1], e.base[2] + 0.05];
            markers.push(Marker {
                ns: "entries",
                id: e.id as i32,
                kind: 3,
                position: at,
                orientation: [0.0, 0.0, 0.0, 1.0],
                scale: [0.02, 0.02, 0.1],
                rgba,
                points: &[],
                text: "",
            });
            markers.push(Marker {
                ns: "ids",
                id: e.id as i32,
                kind: 9,
                position: [e.base[0], e.base[1], e.base[2] + 0.13],
                orientation: [0.0, 0.0, 0.0, 1.0],
                scale: [0.0, 0.0, 0.04],
                rgba: [1.0; 4],
                points: &[],
                text,
            });
        }
        self.write(
            topic::REGISTER,
            t,
            &msgs::marker_array(&Header::new(t, WORLD), &markers),
        )?;
        let target = match engine.arm.state {
            ArmState::Approach { id }
            | ArmState::WaitDown { id }
            | ArmState::Down { id }
            | ArmState::WaitGrab { id }
            | ArmState::Grabbing { id, .. } => entries.iter().find(|e| e.id == id),
            _ => None,
        };
        let target: Vec<Marker> = target
            .map(|e| Marker {
                ns: "target",
                id: e.id as i32,
                kind: 2,
                position: e.base,
                orientation: [0.0, 0.0, 0.0, 1.0],
                scale: [0.04; 3],
                rgba: [1.0, 0.1, 0.1, 0.9],
                points: &[],
                text: "",
            })
            .into_iter()
            .collect();
        self.write(topic::TARGETS, t, &msgs::marker_array(&Header::new(t, WORLD), &target))?;
        for (cmd, reply) in engine.rails.take_log() {
            self.write(
                topic::ARM,
                t_arm,
                &msgs::arm_event(&Header::new(t_arm, ROBOT), &cmd, &reply),
            )?;
        }
        Ok(())
    }

    /// Write the summary and close the file.
    pub fn finish(mut self) -> Result<RecordReport> {
        self.w
            .finish()
            .map_err(|e| Error::format(&self.path, format!("MCAP: {e}")))?;
        let bytes = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0);
        Ok(RecordReport {
            path: self.path,
            messages: self.counts.values().sum(),
            bytes,
            topics: self.counts,
        })
    }
}
