//! The ROS 2 messages a run reads and records, their CDR encodings and
//! their `ros2msg` schemas as MCAP stores them (the type's definition, then
//! each type it uses after a line of 80 `=` and `MSG: pkg/Type`). Field
//! orders are ROS 2 Humble's (`ros2/common_interfaces`); the three
//! `asparagus_msgs` types are this project's own.

use super::cdr::{Reader, Writer};
use crate::calib::{CameraCalibration, Distortion};
use crate::error::{Error, Result};

const TIME: &str = "int32 sec\nuint32 nanosec\n";
const HEADER: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
const POINT: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const QUAT: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
const POSE: &str = "Point position\nQuaternion orientation\n";
const COLOR: &str = "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n";
const DURATION: &str = "int32 sec\nuint32 nanosec\n";
const COMPRESSED: &str = "std_msgs/Header header\nstring format\nuint8[] data\n";

/// A schema: the type's own text, then its dependencies.
fn schema(own: &str, deps: &[(&str, &str)]) -> String {
    let mut s = own.to_string();
    for (name, text) in deps {
        s += &format!("{}\nMSG: {name}\n{text}", "=".repeat(80));
    }
    s
}

/// The MCAP schema (name, `ros2msg` text) of a type this module writes.
pub fn schema_of(name: &str) -> Option<String> {
    let header = [("std_msgs/Header", HEADER), ("builtin_interfaces/Time", TIME)];
    Some(match name {
        "sensor_msgs/msg/Image" => schema(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
            &header,
        ),
        "sensor_msgs/msg/CameraInfo" => schema(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi\n",
            &[
                header[0],
                header[1],
                (
                    "sensor_msgs/RegionOfInterest",
                    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
                ),
            ],
        ),
        "sensor_msgs/msg/PointCloud2" => schema(
            "std_msgs/Header header\nuint32 height\nuint32 width\nPointField[] fields\nbool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n",
            &[
                header[0],
                header[1],
                (
                    "sensor_msgs/PointField",
                    "uint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\nuint8 INT32=5\nuint8 UINT32=6\nuint8 FLOAT32=7\nuint8 FLOAT64=8\nstring name\nuint32 offset\nuint8 datatype\nuint32 count\n",
                ),
            ],
        ),
        "visualization_msgs/msg/MarkerArray" => schema(
            "Marker[] markers\n",
            &[
                (
                    "visualization_msgs/Marker",
                    "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\nint32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\nint32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\nint32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n\
                     std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nbuiltin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring texture_resource\nsensor_msgs/CompressedImage texture\nUVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\nMeshFile mesh_file\nbool mesh_use_embedded_materials\n",
                ),
                header[0],
                header[1],
                ("geometry_msgs/Pose", POSE),
                ("geometry_msgs/Point", POINT),
                ("geometry_msgs/Quaternion", QUAT),
                ("geometry_msgs/Vector3", POINT),
                ("std_msgs/ColorRGBA", COLOR),
                ("builtin_interfaces/Duration", DURATION),
                ("sensor_msgs/CompressedImage", COMPRESSED),
                ("visualization_msgs/UVCoordinate", "float32 u\nfloat32 v\n"),
                ("visualization_msgs/MeshFile", "string filename\nuint8[] data\n"),
            ],
        ),
        "tf2_msgs/msg/TFMessage" => schema(
            "geometry_msgs/TransformStamped[] transforms\n",
            &[
                (
                    "geometry_msgs/TransformStamped",
                    "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
                ),
                header[0],
                header[1],
                (
                    "geometry_msgs/Transform",
                    "Vector3 translation\nQuaternion rotation\n",
                ),
                ("geometry_msgs/Vector3", POINT),
                ("geometry_msgs/Quaternion", QUAT),
            ],
        ),
        "std_msgs/msg/String" => "string data\n".to_string(),
        "asparagus_msgs/msg/EncoderCount" => schema(
            "# The wheel encoder's count at a frame (modulo `modulus`), and metres per count.\nstd_msgs/Header header\nuint32 count\nuint32 modulus\nfloat64 metres_per_count\n",
            &header,
        ),
        "asparagus_msgs/msg/BoxArray" => schema(
            "# The detector's boxes a frame was masked with: x0, y0, x1, y1 in RGB pixels\n# (flattened), and where the camera was when they were made, in its frame now (metres).\nstd_msgs/Header header\nfloat32[] boxes\nfloat32[3] shift\n",
            &header,
        ),
        "asparagus_msgs/msg/ArmEvent" => schema(
            "# A command the engine sent the motion controller, and its reply.\nstd_msgs/Header header\nstring command\nstring reply\n",
            &header,
        ),
        _ => return None,
    })
}

/// A stamp from seconds: whole nanoseconds, split as ROS does.
pub fn stamp(t: f64) -> (i32, u32) {
    let ns = (t * 1e9).round() as i64;
    (ns.div_euclid(1_000_000_000) as i32, ns.rem_euclid(1_000_000_000) as u32)
}

/// Seconds of a stamp (exactly the f64 nearest its nanoseconds).
pub fn seconds(sec: i32, nanosec: u32) -> f64 {
    (sec as i64 * 1_000_000_000 + nanosec as i64) as f64 / 1e9
}

/// A `std_msgs/Header`.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    pub t: f64,
    pub frame_id: String,
}

impl Header {
    pub fn new(t: f64, frame_id: &str) -> Self {
        Header {
            t,
            frame_id: frame_id.into(),
        }
    }
    pub fn write(&self, w: &mut Writer) {
        let (s, n) = stamp(self.t);
        w.i32(s);
        w.u32(n);
        w.string(&self.frame_id);
    }
    pub fn read(r: &mut Reader) -> Result<Self> {
        let s = r.i32("header.stamp.sec")?;
        let n = r.u32("header.stamp.nanosec")?;
        Ok(Header {
            t: seconds(s, n),
            frame_id: r.string("header.frame_id")?,
        })
    }
}

/// A `sensor_msgs/Image`.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub big_endian: bool,
    pub step: u32,
    pub data: &'a [u8],
}

impl<'a> Image<'a> {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::new();
        self.header.write(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(self.big_endian as u8);
        w.u32(self.step);
        w.bytes(self.data);
        w.finish()
    }

    pub fn decode(b: &'a [u8]) -> Result<Self> {
        let mut r = Reader::new(b, "sensor_msgs/msg/Image")?;
        let header = Header::read(&mut r)?;
        let img = Image {
            header,
            height: r.u32("height")?,
            width: r.u32("width")?,
            encoding: r.string("encoding")?,
            big_endian: r.u8("is_bigendian")? != 0,
            step: r.u32("step")?,
            data: r.bytes("data")?,
        };
        let need = img.step as u64 * img.height as u64;
        if (img.data.len() as u64) < need {
            return Err(Error::Frame(format!(
                "sensor_msgs/msg/Image {}x{} {}: step {} x height needs {need} bytes, data has {}",
                img.width,
                img.height,
                img.encoding,
                img.step,
                img.data.len()
            )));
        }
        Ok(img)
    }

    /// The image holds `width * height` pixels of `bytes_per_pixel` bytes:
    /// rows of at least `width * bytes_per_pixel` and the data for them all
    /// (checked before a caller sizes anything by `width * height`).
    pub fn check_pixels(&self, bytes_per_pixel: usize) -> Result<()> {
        let row = self.width as u64 * bytes_per_pixel as u64;
        if (self.step as u64) < row || (self.data.len() as u64) < self.step as u64 * self.height as u64 {
            return Err(Error::Frame(format!(
                "sensor_msgs/msg/Image {} {}x{}: step {} and {} data bytes do not hold {bytes_per_pixel}-byte pixels",
                self.encoding,
                self.width,
                self.height,
                self.step,
                self.data.len()
            )));
        }
        Ok(())
    }

    /// Row `v`'s bytes (`width * bytes_per_pixel` of them), checked.
    pub fn row(&self, v: u32, bytes_per_pixel: usize) -> Result<&'a [u8]> {
        let start = v as usize * self.step as usize;
        let len = self.width as usize * bytes_per_pixel;
        if self.step as usize >= len {
            if let Some(r) = self.data.get(start..start + len) {
                return Ok(r);
            }
        }
        Err(Error::Frame(format!(
            "sensor_msgs/msg/Image {} {}x{}: step {} is short of {len} bytes a row",
            self.encoding, self.width, self.height, self.step
        )))
    }
}

/// A `sensor_msgs/CompressedImage`.
pub struct CompressedImage<'a> {
    pub header: Header,
    pub format: String,
    pub data: &'a [u8],
}

impl<'a> CompressedImage<'a> {
    pub fn decode(b: &'a [u8]) -> Result<Self> {
        let mut r = Reader::new(b, "sensor_msgs/msg/CompressedImage")?;
        Ok(CompressedImage {
            header: Header::read(&mut r)?,
            format: r.string("format")?,
            data: r.bytes("data")?,
        })
    }
}

/// A `sensor_msgs/CameraInfo` from a calibration (plumb bob, or rational
/// polynomial when k4..k6 are set), with P = K [I | 0].
pub fn camera_info(header: &Header, c: &CameraCalibration) -> Vec<u8> {
    let mut w = Writer::new();
    header.write(&mut w);
    w.u32(c.height);
    w.u32(c.width);
    let d = &c.distortion;
    let rational = d.k4 != 0.0 || d.k5 != 0.0 || d.k6 != 0.0;
    if rational {
        w.string("rational_polynomial");
        w.len(8);
        w.f64s(&[d.k1, d.k2, d.p1, d.p2, d.k3, d.k4, d.k5, d.k6]);
    } else {
        w.string("plumb_bob");
        w.len(5);
        w.f64s(&[d.k1, d.k2, d.p1, d.p2, d.k3]);
    }
    w.f64s(&[c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0]);
    w.f64s(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    w.f64s(&[c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0]);
    w.u32(0);
    w.u32(0);
    for _ in 0..4 {
        w.u32(0);
    }
    w.bool(false);
    w.finish()
}

/// The calibration a `sensor_msgs/CameraInfo` gives (`depth_scale` is the
/// caller's: CameraInfo has none). Binning and a region of interest are refused.
pub fn decode_camera_info(b: &[u8], depth_scale: f64) -> Result<CameraCalibration> {
    const T: &str = "sensor_msgs/msg/CameraInfo";
    let mut r = Reader::new(b, T)?;
    let header = Header::read(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let model = r.string("distortion_model")?;
    let n = r.len("d", 8)?;
    let mut d = Vec::with_capacity(n);
    for _ in 0..n {
        d.push(r.f64("d")?);
    }
    let k: [f64; 9] = r.f64s("k")?;
    let _r: [f64; 9] = r.f64s("r")?;
    let _p: [f64; 12] = r.f64s("p")?;
    let (bx, by) = (r.u32("binning_x")?, r.u32("binning_y")?);
    let roi = [r.u32("roi")?, r.u32("roi")?, r.u32("roi")?, r.u32("roi")?];
    let bad = |why: String| Error::Frame(format!("{T} (frame {:?}): {why}", header.frame_id));
    if bx > 1 || by > 1 || roi[2] != 0 || roi[3] != 0 {
        return Err(bad(format!(
            "binning {bx}x{by} or a region of interest {roi:?}: only full-resolution images are supported"
        )));
    }
    let coef = |i: usize| d.get(i).copied().unwrap_or(0.0);
    let distortion = match model.as_str() {
        "plumb_bob" | "rational_polynomial" | "" => Distortion {
            k1: coef(0),
            k2: coef(1),
            p1: coef(2),
            p2: coef(3),
            k3: coef(4),
            k4: coef(5),
            k5: coef(6),
            k6: coef(7),
        },
        "equidistant" | "fisheye" => {
            return Err(bad(format!(
                "distortion model {model:?} is not supported (plumb_bob, rational_polynomial)"
            )))
        }
        other => return Err(bad(format!("unknown distortion model {other:?}"))),
    };
    if model == "plumb_bob" && d.len() > 5 {
        return Err(bad(format!("plumb_bob with {} coefficients (5 expected)", d.len())));
    }
    let c = CameraCalibration {
        name: format!("CameraInfo {}", header.frame_id),
        width,
        height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        depth_scale,
        distortion,
    };
    c.validate().map_err(bad)?;
    Ok(c)
}

/// `nav_msgs/Odometry`'s pose position (x, y, z).
pub fn decode_odometry(b: &[u8]) -> Result<(Header, [f64; 3])> {
    let mut r = Reader::new(b, "nav_msgs/msg/Odometry")?;
    let h = Header::read(&mut r)?;
    let _child = r.string("child_frame_id")?;
    let p = r.f64s::<3>("pose.pose.position")?;
    Ok((h, p))
}

/// `std_msgs/String`.
pub fn string_msg(s: &str) -> Vec<u8> {
    let mut w = Writer::new();
    w.string(s);
    w.finish()
}

pub fn decode_string(b: &[u8]) -> Result<String> {
    Reader::new(b, "std_msgs/msg/String")?.string("data")
}

/// `asparagus_msgs/EncoderCount`.
pub fn encoder_count(h: &Header, count: u32, modulus: u32, metres_per_count: f64) -> Vec<u8> {
    let mut w = Writer::new();
    h.write(&mut w);
    w.u32(count);
    w.u32(modulus);
    w.f64(metres_per_count);
    w.finish()
}

pub fn decode_encoder_count(b: &[u8]) -> Result<(Header, u32)> {
    let mut r = Reader::new(b, "asparagus_msgs/msg/EncoderCount")?;
    let h = Header::read(&mut r)?;
    Ok((h, r.u32("count")?))
}

/// `asparagus_msgs/BoxArray`.
pub fn box_array(h: &Header, boxes: &[glam::Vec4], shift: [f32; 3]) -> Vec<u8> {
    let mut w = Writer::new();
    h.write(&mut w);
    w.len(4 * boxes.len());
    for b in boxes {
        w.f32s(&b.to_array());
    }
    w.f32s(&shift);
    w.finish()
}

pub fn decode_box_array(b: &[u8]) -> Result<(Header, Vec<glam::Vec4>, [f32; 3])> {
    let mut r = Reader::new(b, "asparagus_msgs/msg/BoxArray")?;
    let h = Header::read(&mut r)?;
    let n = r.len("boxes", 4)?;
    if n % 4 != 0 {
        return Err(Error::Frame(format!(
            "asparagus_msgs/msg/BoxArray: {n} floats, not whole boxes of 4"
        )));
    }
    let mut boxes = Vec::with_capacity(n / 4);
    for _ in 0..n / 4 {
        boxes.push(glam::Vec4::new(
            r.f32("boxes")?,
            r.f32("boxes")?,
            r.f32("boxes")?,
            r.f32("boxes")?,
        ));
    }
    let shift = [r.f32("shift")?, r.f32("shift")?, r.f32("shift")?];
    Ok((h, boxes, shift))
}

/// `asparagus_msgs/ArmEvent`.
pub fn arm_event(h: &Header, command: &str, reply: &str) -> Vec<u8> {
    let mut w = Writer::new();
    h.write(&mut w);
    w.string(command);
    w.string(reply);
    w.finish()
}

/// `sensor_msgs/PointCloud2` of points (x, y, z float32) with a `label`
/// (uint32) field each.
pub fn labelled_cloud(h: &Header, points: &[([f32; 3], u32)]) -> Vec<u8> {
    let mut w = Writer::new();
    h.write(&mut w);
    w.u32(1);
    w.u32(points.len() as u32);
    w.len(4);
    for (i, name) in ["x", "y", "z", "label"].iter().enumerate() {
        w.string(name);
        w.u32(4 * i as u32);
        w.u8(if i < 3 { 7 } else { 6 }); // FLOAT32, UINT32
        w.u32(1);
    }
    w.bool(false);
    w.u32(16);
    w.u32(16 * points.len() as u32);
    let mut data = Vec::with_capacity(16 * points.len());
    for (p, l) in points {
        for v in p {
            data.extend_from_slice(&v.to_le_bytes());
        }
        data.extend_from_slice(&l.to_le_bytes());
    }
    w.bytes(&data);
    w.bool(true);
    w.finish()
}

/// One `visualization_msgs/Marker` (ADD), the fields a viewer draws.
pub struct Marker<'a> {
    pub ns: &'a str,
    pub id: i32,
    /// 1 cube, 2 sphere, 3 cylinder, 4 line strip, 9 text.
    pub kind: i32,
    pub position: [f64; 3],
    pub orientation: [f64; 4],
    pub scale: [f64; 3],
    pub rgba: [f32; 4],
    pub points: &'a [[f64; 3]],
    pub text: &'a str,
}

/// A `visualization_msgs/MarkerArray`: first a DELETEALL (the last frame's
/// markers go), then `markers`, all in `h`'s frame.
pub fn marker_array(h: &Header, markers: &[Marker]) -> Vec<u8> {
    let mut w = Writer::new();
    w.len(markers.len() + 1);
    let clear = Marker {
        ns: "",
        id: 0,
        kind: 0,
        position: [0.0; 3],
        orientation: [0.0, 0.0, 0.0, 1.0],
        scale: [1.0; 3],
        rgba: [0.0; 4],
        points: &[],
        text: "",
    };
    write_marker(&mut w, h, &clear, 3);
    for m in markers {
        write_marker(&mut w, h, m, 0);
    }
    w.finish()
}

fn write_marker(w: &mut Writer, h: &Header, m: &Marker, action: i32) {
    h.write(w);
    w.string(m.ns);
    w.i32(m.id);
    w.i32(m.kind);
    w.i32(action);
    w.f64s(&m.position);
    w.f64s(&m.orientation);
    w.f64s(&m.scale);
    w.f32s(&m.rgba);
    w.i32(0); // lifetime: forever (until the next DELETEALL)
    w.u32(0);
    w.bool(false);
    w.len(m.points.len());
    for p in m.points {
        w.f64s(p);
    }
    w.len(0); // colors
    w.string(""); // texture_resource
    Header::new(0.0, "").write(w); // texture (empty CompressedImage)
    w.string("");
    w.bytes(&[]);
    w.len(0); // uv_coordinates
    w.string(m.text);
    w.string(""); // mesh_resource
    w.string(""); // mesh_file
    w.bytes(&[]);
    w.bool(false);
}

/// A `tf2_msgs/TFMessage`: (parent, child, translation, rotation xyzw).
pub fn tf_message(t: f64, transforms: &[(&str, &str, [f64; 3], [f64; 4])]) -> Vec<u8> {
    let mut w = Writer::new();
    w.len(transforms.len());
    for (parent, child, tr, q) in transforms {
        Header::new(t, parent).write(&mut w);
        w.string(child);
        w.f64s(tr);
        w.f64s(q);
    }
    w.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_are_whole_nanoseconds_both_ways() {
        for t in [0.0, 1.0 / 30.0, 12.345678901, 1e5 + 1.0 / 3.0] {
            let (s, n) = stamp(t);
            let back = seconds(s, n);
            assert!((back - t).abs() <= 0.5e-9 + t * 1e-15, "{t} -> {back}");
            assert_eq!(stamp(back), (s, n));
            assert_eq!(crate::run::stamp_seconds(t), back);
        }
        assert_eq!(stamp(-0.5), (-1, 500_000_000));
    }

    #[test]
    fn camera_info_round_trips_plumb_bob_and_rational() {
        let mut c = crate::sim::kinect_v2();
        c.name = "CameraInfo depth".into();
        let h = Header::new(1.5, "depth");
        assert_eq!(decode_camera_info(&camera_info(&h, &c), c.depth_scale).unwrap(), c);
        c.distortion.k4 = 0.3;
        c.distortion.k6 = -0.01;
        assert_eq!(decode_camera_info(&camera_info(&h, &c), c.depth_scale).unwrap(), c);
        let mut bad = camera_info(&h, &c);
        bad.truncate(bad.len() - 30);
        assert!(decode_camera_info(&bad, 0.001).is_err());
    }

    #[test]
    fn images_and_boxes_round_trip_and_short_data_is_refused() {
        let data: Vec<u8> = (0..24).collect();
        let img = Image {
            header: Header::new(2.0, "cam"),
            height: 2,
            width: 3,
            encoding: "16UC1".into(),
            big_endian: false,
            step: 6,
            data: &data[..12],
        };
        let b = img.encode();
        assert_eq!(Image::decode(&b).unwrap(), img);
        assert_eq!(Image::decode(&b).unwrap().row(1, 2).unwrap(), &data[6..12]);
        let short = Image { step: 8, ..img.clone() };
        assert!(Image::decode(&short.encode())
            .unwrap_err()
            .to_string()
            .contains("needs 16 bytes"));
        let boxes = [glam::Vec4::new(1.0, 2.0, 3.0, 4.0), glam::Vec4::splat(0.5)];
        let (h, back, shift) =
            decode_box_array(&box_array(&Header::new(3.0, "rgb"), &boxes, [0.1, 0.0, -0.2])).unwrap();
        assert_eq!((h.t, back, shift), (3.0, boxes.to_vec(), [0.1, 0.0, -0.2]));
    }

    #[test]
    fn every_written_type_has_a_schema_with_its_dependencies() {
        for t in [
            "sensor_msgs/msg/Image",
            "sensor_msgs/msg/CameraInfo",
            "sensor_msgs/msg/PointCloud2",
            "visualization_msgs/msg/MarkerArray",
            "tf2_msgs/msg/TFMessage",
            "std_msgs/msg/String",
            "asparagus_msgs/msg/EncoderCount",
            "asparagus_msgs/msg/BoxArray",
            "asparagus_msgs/msg/ArmEvent",
        ] {
            let s = schema_of(t).unwrap();
            // Every non-builtin type a line names is defined below it.
            for line in s
                .lines()
                .filter(|l| !l.starts_with('#') && !l.starts_with("MSG:") && !l.starts_with('='))
            {
                let ty = line.split_whitespace().next().unwrap_or("").trim_end_matches("[]");
                let ty = ty.split('[').next().unwrap_or(ty);
                let builtin = [
                    "", "bool", "uint8", "int32", "uint32", "float32", "float64", "string", "int64",
                ];
                if !builtin.contains(&ty) {
                    let name = if ty.contains('/') {
                        ty.to_string()
                    } else {
                        let pkg = t.split('/').next().unwrap();
                        // An unqualified name is of the using type's package.
                        let owner = s[..s.find(line).unwrap()]
                            .rfind("MSG: ")
                            .map(|k| s[k + 5..].split('/').next().unwrap().to_string());
                        format!("{}/{ty}", owner.unwrap_or(pkg.into()))
                    };
                    assert!(s.contains(&format!("MSG: {name}\n")), "{t}: {name} undefined in\n{s}");
                }
            }
        }
        assert!(schema_of("nope/msg/X").is_none());
    }
}
