//! Ground truth of a simulated frame (JSON), its PASCAL VOC boxes (XML), the
//! per-frame files `sim` writes, and the preview PNG a person can look at.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::render::PosedCamera;
use super::scene::ObjectClass;
use super::tof::FLYING_BIT;
use super::{SimFrame, Simulator};
use crate::error::{Error, Result};

/// One spear in view.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct SpearTruth {
    pub label: u16,
    pub base_world: [f64; 3],
    pub base_camera: [f64; 3],
    pub tip_world: [f64; 3],
    pub tip_camera: [f64; 3],
    pub z_height: f64,
    pub length: f64,
    pub diameter: f64,
    pub tilt_deg: f64,
    pub eligible: bool,
    pub fallen: bool,
    pub pair: bool,
    pub hidden: bool,
    pub malformed: bool,
    /// Depth pixels of this spear (flying ones included).
    pub depth_pixels: usize,
    pub rgb_pixels: usize,
    /// RGB box [xmin, ymin, xmax, ymax], 0-based inclusive pixels; `None` when unseen.
    pub rgb_box: Option<[u32; 4]>,
    /// The box touches the image border.
    pub truncated: bool,
}

/// An object's class, by label.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ObjectTruth {
    pub label: u16,
    pub class: ObjectClass,
}

/// Everything known about frame k.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FrameTruth {
    pub profile: String,
    pub seed: u64,
    pub frame: usize,
    pub time: f64,
    /// Robot (depth camera) position along the row, metres.
    pub robot_x: f64,
    pub speed: f64,
    /// Wheel-encoder count since frame 0.
    pub encoder_counts: i64,
    pub depth_camera_position: [f64; 3],
    /// Columns: camera x, y, z axes in the World frame.
    pub depth_camera_axes: [[f64; 3]; 3],
    pub rgb_camera_position: [f64; 3],
    /// The nominal soil plane (World z = 0) in the depth camera frame, [a, b, c, d],
    /// unit normal towards the camera.
    pub soil_plane_camera: [f64; 4],
    /// RGB pixel → depth pixel homography of the soil plane, row-major.
    pub homography_rgb_to_depth: [[f64; 3]; 3],
    pub flying_pixels: usize,
    pub no_return_pixels: usize,
    pub objects: Vec<ObjectTruth>,
    pub spears: Vec<SpearTruth>,
}

fn arr(v: glam::DVec3) -> [f64; 3] {
    v.to_array()
}

/// Assemble the truth of frame k from the label images.
pub fn frame_truth(
    sim: &Simulator,
    k: usize,
    dcam: &PosedCamera,
    rcam: &PosedCamera,
    depth_labels: &[u16],
    rgb_labels: &[u16],
    flying: &[bool],
) -> FrameTruth {
    use rayon::prelude::*;
    let nobj = sim.scene.objects.len() + 2;
    let dcount = depth_labels
        .par_chunks(8192)
        .fold(
            || vec![0usize; nobj],
            |mut acc, chunk| {
                for &l in chunk {
                    let l = (l & !FLYING_BIT) as usize;
                    if l < nobj {
                        acc[l] += 1;
                    }
                }
                acc
            },
        )
        .reduce(|| vec![0usize; nobj], add_counts);
    let rw = rcam.calib.width as usize;
    let rows: Vec<(usize, &[u16])> = rgb_labels.chunks(rw).enumerate().collect();
    let (rcount, rbox) = rows
        .par_chunks(16)
        .fold(
            || (vec![0usize; nobj], vec![[u32::MAX, u32::MAX, 0u32, 0u32]; nobj]),
            |(mut cnt, mut bx), block| {
                for &(y, row) in block {
                    for (x, &l) in row.iter().enumerate() {
                        let l = l as usize;
                        if l < nobj {
                            cnt[l] += 1;
                            let b = &mut bx[l];
                            b[0] = b[0].min(x as u32);
                            b[1] = b[1].min(y as u32);
                            b[2] = b[2].max(x as u32);
                            b[3] = b[3].max(y as u32);
                        }
                    }
                }
                (cnt, bx)
            },
        )
        .reduce(
            || (vec![0usize; nobj], vec![[u32::MAX, u32::MAX, 0u32, 0u32]; nobj]),
            |(c1, b1), (c2, b2)| {
                let b = b1
                    .iter()
                    .zip(&b2)
                    .map(|(a, b)| [a[0].min(b[0]), a[1].min(b[1]), a[2].max(b[2]), a[3].max(b[3])])
                    .collect();
                (add_counts(c1, c2), b)
            },
        );
    let (rwm, rhm) = (rcam.calib.width - 1, rcam.calib.height - 1);
    let spears = sim
        .scene
        .spears
        .iter()
        .filter(|s| dcount[s.label as usize] > 0 || rcount[s.label as usize] > 0)
        .map(|s| {
            let l = s.label as usize;
            let fallen = sim
                .scene
                .objects
                .get(l - 2)
                .is_some_and(|o| o.class == ObjectClass::FallenSpear);
            let b = (rcount[l] > 0).then_some(rbox[l]);
            SpearTruth {
                label: s.label,
                base_world: arr(s.base),
                base_camera: arr(dcam.to_camera(s.base)),
                tip_world: arr(s.tip),
                tip_camera: arr(dcam.to_camera(s.tip)),
                z_height: s.z_height,
                length: s.length,
                diameter: s.diameter,
                tilt_deg: s.tilt_deg,
                eligible: s.eligible,
                fallen,
                pair: s.flags.pair,
                hidden: s.flags.hidden,
                malformed: s.flags.malformed,
                depth_pixels: dcount[l],
                rgb_pixels: rcount[l],
                rgb_box: b,
                truncated: b.is_some_and(|b| b[0] == 0 || b[1] == 0 || b[2] == rwm || b[3] == rhm),
            }
        })
        .collect();
    let c = dcam.world_from_cam;
    FrameTruth {
        profile: sim.profile.name.clone(),
        seed: sim.seed,
        frame: k,
        time: k as f64 / sim.profile.fps,
        robot_x: sim.robot_x(k),
        speed: sim.speed_at(k),
        encoder_counts: ((sim.robot_x(k) - sim.profile.start_x) * sim.profile.counts_per_metre).round() as i64,
        depth_camera_position: arr(dcam.position),
        depth_camera_axes: [arr(c.x_axis), arr(c.y_axis), arr(c.z_axis)],
        rgb_camera_position: arr(rcam.position),
        soil_plane_camera: dcam.plane_in_camera(0.0),
        homography_rgb_to_depth: sim.homography,
        flying_pixels: flying.iter().filter(|&&f| f).count(),
        no_return_pixels: depth_labels.iter().filter(|&&l| l == 0).count(),
        objects: sim
            .scene
            .objects
            .iter()
            .filter(|o| dcount[o.label as usize] > 0 || rcount[o.label as usize] > 0)
            .map(|o| ObjectTruth {
                label: o.label,
                class: o.class,
            })
            .collect(),
        spears,
    }
}

fn add_counts(mut a: Vec<usize>, b: Vec<usize>) -> Vec<usize> {
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
    a
}

/// Spears that get a VOC box: seen in RGB by at least this many pixels.
pub const MIN_BOX_PIXELS: usize = 12;

/// PASCAL VOC XML of the frame's spear boxes (class `aspa`, 1-based pixel coordinates).
pub fn voc_xml(filename: &str, width: u32, height: u32, truth: &FrameTruth) -> String {
    let mut s = format!(
        "<annotation>\n  <folder>sim</folder>\n  <filename>{filename}</filename>\n  <size>\n    <width>{width}</width>\n    <height>{height}</height>\n    <depth>3</depth>\n  </size>\n  <segmented>0</segmented>\n"
    );
    for sp in &truth.spears {
        if let (Some(b), true) = (sp.rgb_box, sp.rgb_pixels >= MIN_BOX_PIXELS) {
            s += &format!(
                "  <object>\n    <name>aspa</name>\n    <pose>Unspecified</pose>\n    <truncated>{}</truncated>\n    <difficult>0</difficult>\n    <bndbox>\n      <xmin>{}</xmin>\n      <ymin>{}</ymin>\n      <xmax>{}</xmax>\n      <ymax>{}</ymax>\n    </bndbox>\n  </object>\n",
                sp.truncated as u8,
                b[0] + 1,
                b[1] + 1,
                b[2] + 1,
                b[3] + 1
            );
        }
    }
    s + "</annotation>\n"
}

fn write_png(path: &Path, w: u32, h: u32, color: png::ColorType, depth: png::BitDepth, data: &[u8]) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(color);
    enc.set_depth(depth);
    let mut wr = enc
        .write_header()
        .map_err(|e| Error::format(path, format!("PNG: {e}")))?;
    wr.write_image_data(data)
        .map_err(|e| Error::format(path, format!("PNG: {e}")))
}

fn u16_be(v: &[u16]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_be_bytes()).collect()
}

/// Write frame k's files into `dir`: `frame_NNNNN_depth.png` (16-bit mm),
/// `_rgb.png`, `_depth_labels.png` and `_rgb_labels.png` (16-bit labels),
/// `.xml` (VOC) and `.json` (truth).
pub fn write_frame(dir: &Path, f: &SimFrame) -> Result<()> {
    let stem = format!("frame_{:05}", f.truth.frame);
    let p = |s: &str| dir.join(format!("{stem}{s}"));
    let (dw, dh) = (f.depth.width, f.depth.height);
    let (rw, rh) = (f.rgb.width, f.rgb.height);
    write_png(
        &p("_depth.png"),
        dw,
        dh,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &u16_be(&f.depth.data),
    )?;
    write_png(
        &p("_depth_labels.png"),
        dw,
        dh,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &u16_be(&f.depth_labels),
    )?;
    write_png(
        &p("_rgb.png"),
        rw,
        rh,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &f.rgb.data,
    )?;
    write_png(
        &p("_rgb_labels.png"),
        rw,
        rh,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &u16_be(&f.rgb_labels),
    )?;
    let xml = voc_xml(&format!("{stem}_rgb.png"), rw, rh, &f.truth);
    std::fs::write(p(".xml"), xml).map_err(|e| Error::io(&p(".xml"), e))?;
    let json = serde_json::to_string_pretty(&f.truth).map_err(|e| Error::format(&p(".json"), e.to_string()))?;
    std::fs::write(p(".json"), json).map_err(|e| Error::io(&p(".json"), e))
}

/// A false-colour ramp (blue near → red far), for depth previews.
fn ramp(t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let r = (1.5 - (4.0 * t - 3.0).abs()).clamp(0.0, 1.0);
    let g = (1.5 - (4.0 * t - 2.0).abs()).clamp(0.0, 1.0);
    let b = (1.5 - (4.0 * t - 1.0).abs()).clamp(0.0, 1.0);
    [(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8]
}

/// The preview: false-colour depth (black = no return, white = flying pixel)
/// beside the RGB image with ground-truth boxes (green eligible, yellow not).
pub fn write_preview(path: &Path, f: &SimFrame) -> Result<()> {
    let (dw, dh) = (f.depth.width as usize, f.depth.height as usize);
    let (rw, rh) = (f.rgb.width as usize, f.rgb.height as usize);
    let (w, h) = (dw + rw, dh.max(rh));
    let mut img = vec![0u8; w * h * 3];
    let valid: Vec<u16> = f.depth.data.iter().copied().filter(|&d| d > 0).collect();
    let (lo, hi) = (
        valid.iter().copied().min().unwrap_or(0) as f64,
        valid.iter().copied().max().unwrap_or(1) as f64,
    );
    for v in 0..dh {
        for u in 0..dw {
            let i = v * dw + u;
            let d = f.depth.data[i];
            let c = if d == 0 {
                [0, 0, 0]
            } else if f.depth_labels[i] & FLYING_BIT != 0 {
                [255, 255, 255]
            } else {
                ramp((d as f64 - lo) / (hi - lo).max(1.0))
            };
            img[(v * w + u) * 3..(v * w + u) * 3 + 3].copy_from_slice(&c);
        }
    }
    for v in 0..rh {
        for u in 0..rw {
            let o = (v * w + dw + u) * 3;
            img[o..o + 3].copy_from_slice(&f.rgb.data[(v * rw + u) * 3..(v * rw + u) * 3 + 3]);
        }
    }
    for sp in &f.truth.spears {
        let (Some(b), true) = (sp.rgb_box, sp.rgb_pixels >= MIN_BOX_PIXELS) else {
            continue;
        };
        let col = if sp.eligible { [0, 255, 0] } else { [255, 220, 0] };
        let mut put = |x: u32, y: u32| {
            let o = (y as usize * w + dw + x as usize) * 3;
            img[o..o + 3].copy_from_slice(&col);
        };
        for x in b[0]..=b[2] {
            put(x, b[1]);
            put(x, b[3]);
        }
        for y in b[1]..=b[3] {
            put(b[0], y);
            put(b[2], y);
        }
    }
    write_png(
        path,
        w as u32,
        h as u32,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &img,
    )
}
