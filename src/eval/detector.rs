//! `eval detector`: the thesis' detector evaluation (section 4.3.2.2, lines
//! ~5211-5375): for every confidence threshold C_t, the voting matcher's
//! TP, FP and FN over all images, precision and recall (eqs. 4.1, 4.2), and
//! the maximum F1 (eq. 4.4) with its C_t — on simulated `field-nz` frames
//! with the simulated detector, or on a folder of images with PASCAL VOC
//! labels and an ONNX model.

use std::path::Path;

use serde::Serialize;

use crate::detect::onnx::{OnnxConfig, OnnxDetector};
use crate::detect::sim::{truth_boxes, SimDetector};
use crate::detect::{pr_curve, BoxSource, DetBox, PrPoint};
use crate::error::{Error, Result};
use crate::frame::RgbFrame;
use crate::sim::{Profile, Simulator};

/// The figures.
#[derive(Clone, Debug, Serialize)]
pub struct DetectorEval {
    pub detector: String,
    pub images: usize,
    pub labels: usize,
    pub min_iou: f64,
    pub curve: Vec<PrPoint>,
    /// The point of maximum F1.
    pub best: PrPoint,
}

/// The thresholds: 0 to 0.99 by 0.01, then 0.995 and 0.999.
pub fn thresholds() -> Vec<f32> {
    let mut v: Vec<f32> = (0..100).map(|k| k as f32 / 100.0).collect();
    v.extend([0.995, 0.999]);
    v
}

fn finish(detector: String, images: Vec<(Vec<DetBox>, Vec<DetBox>)>, min_iou: f64) -> Result<DetectorEval> {
    let curve = pr_curve(&images, &thresholds(), min_iou);
    let best = curve
        .iter()
        .max_by(|a, b| a.f1.total_cmp(&b.f1).then(b.ct.total_cmp(&a.ct)))
        .cloned()
        .ok_or_else(|| Error::Config("no thresholds".into()))?;
    Ok(DetectorEval {
        detector,
        labels: images.iter().map(|i| i.1.len()).sum(),
        images: images.len(),
        min_iou,
        curve,
        best,
    })
}

/// Simulated frames, 0.3 m apart along a `field-nz` row, through the
/// simulated detector with `profile` (every box kept: C_t is swept here).
pub fn run_sim(
    profile: &str,
    frames: usize,
    seed: u64,
    min_iou: f64,
    mut progress: impl FnMut(usize, usize),
) -> Result<DetectorEval> {
    if frames == 0 {
        return Err(Error::Config("eval detector needs at least one frame".into()));
    }
    let mut det = SimDetector::new(profile)?;
    let length = frames as f64 * 0.3 + 4.0;
    let profile = Profile::parse(&format!("field-nz:length={length}"))?;
    let sim = Simulator::new(profile.clone(), profile.tof(), seed, frames * 30 + 1)?;
    let mut images = Vec::with_capacity(frames);
    for f in 0..frames {
        progress(f, frames);
        let frame = sim.frame(f * 30);
        let t = truth_boxes(&frame, seed);
        let labels = t.spears.iter().map(|&b| DetBox::from_voc(b, 1.0, 1)).collect();
        images.push((det.detect(&frame.rgb, Some(&t))?, labels));
    }
    finish(det.name(), images, min_iou)
}

/// PASCAL VOC boxes (1-based inclusive pixels) of one XML file, as 0-based inclusive.
pub fn read_voc(path: &Path) -> Result<Vec<[u32; 4]>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut out = Vec::new();
    let tag = |s: &str, t: &str| -> Option<String> {
        let a = s.find(&format!("<{t}>"))? + t.len() + 2;
        let b = s[a..].find(&format!("</{t}>"))? + a;
        Some(s[a..b].trim().to_string())
    };
    for (k, obj) in text.split("<object>").skip(1).enumerate() {
        let bb = tag(obj, "bndbox").ok_or_else(|| Error::format(path, format!("object {k}: no <bndbox>")))?;
        let mut v = [0u32; 4];
        for (i, t) in ["xmin", "ymin", "xmax", "ymax"].iter().enumerate() {
            let s = tag(&bb, t).ok_or_else(|| Error::format(path, format!("object {k}: no <{t}>")))?;
            let x: f64 = s
                .parse()
                .map_err(|_| Error::format(path, format!("object {k}: <{t}> is {s:?}, not a number")))?;
            if !(1.0..1e6).contains(&x) {
                return Err(Error::format(
                    path,
                    format!("object {k}: <{t}> = {x} is outside the image"),
                ));
            }
            v[i] = x as u32 - 1;
        }
        if v[2] < v[0] || v[3] < v[1] {
            return Err(Error::format(path, format!("object {k}: box {v:?} has max < min")));
        }
        out.push(v);
    }
    Ok(out)
}

fn read_rgb_png(path: &Path) -> Result<RgbFrame> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut dec = png::Decoder::new(std::io::BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut r = dec.read_info().map_err(|e| Error::format(path, format!("PNG: {e}")))?;
    let mut buf = vec![
        0;
        r.output_buffer_size()
            .ok_or_else(|| Error::format(path, "PNG too large"))?
    ];
    let info = r
        .next_frame(&mut buf)
        .map_err(|e| Error::format(path, format!("PNG: {e}")))?;
    let (w, h) = (info.width, info.height);
    let px = (w * h) as usize;
    let data: Vec<u8> = match info.color_type {
        png::ColorType::Rgb => buf[..3 * px].to_vec(),
        png::ColorType::Rgba => buf[..4 * px].chunks(4).flat_map(|c| [c[0], c[1], c[2]]).collect(),
        png::ColorType::Grayscale => buf[..px].iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => buf[..2 * px].chunks(2).flat_map(|c| [c[0], c[0], c[0]]).collect(),
        other => {
            return Err(Error::format(
                path,
                format!("PNG colour type {other:?} is not supported"),
            ))
        }
    };
    Ok(RgbFrame {
        width: w,
        height: h,
        data,
        timestamp: 0.0,
    })
}

/// Every `*.png` in `images` (only the `*_rgb.png` ones when there are such,
/// as in a simulator folder) with its `labels/<stem>.xml` (the simulator
/// writes `<stem>_rgb.png` with `<stem>.xml`; both namings are found),
/// through the ONNX model (C_t 0 here: it is swept).
pub fn run_images(images: &Path, labels: &Path, model: &Path, min_iou: f64) -> Result<DetectorEval> {
    let mut det = OnnxDetector::new(OnnxConfig {
        model: model.to_path_buf(),
        confidence: -1.0,
        classes: vec![1],
        ..Default::default()
    })?;
    let mut files: Vec<_> = std::fs::read_dir(images)
        .map_err(|e| Error::io(images, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
        .collect();
    files.sort();
    // A simulator folder holds depth and label PNGs too: its RGB images end in `_rgb`.
    let stem = |p: &std::path::PathBuf| p.file_stem().and_then(|s| s.to_str()).unwrap_or_default().to_string();
    if files.iter().any(|f| stem(f).ends_with("_rgb")) {
        files.retain(|f| stem(f).ends_with("_rgb"));
    }
    if files.is_empty() {
        return Err(Error::format(images, "no .png images"));
    }
    let mut out = Vec::new();
    for f in files {
        let stem = f.file_stem().and_then(|s| s.to_str()).unwrap_or_default().to_string();
        let xml = [
            labels.join(format!("{stem}.xml")),
            labels.join(format!("{}.xml", stem.trim_end_matches("_rgb"))),
        ]
        .into_iter()
        .find(|p| p.is_file())
        .ok_or_else(|| Error::format(&f, format!("no label file {stem}.xml in {}", labels.display())))?;
        let lab = read_voc(&xml)?
            .into_iter()
            .map(|b| DetBox::from_voc(b, 1.0, 1))
            .collect();
        let rgb = read_rgb_png(&f)?;
        out.push((det.detect(&rgb, None)?, lab));
    }
    finish(det.name(), out, min_iou)
}

/// The PR curve as a PNG (recall across, precision up).
pub fn plot(e: &DetectorEval, path: &Path) -> Result<()> {
    use super::plot::{write_panels, Marker, Panel, Series};
    write_panels(
        path,
        &[Panel {
            title: format!("PR CURVE, MAX F1 {:.3} AT CT {:.3}", e.best.f1, e.best.ct),
            x_label: "RECALL".into(),
            y_label: "PRECISION".into(),
            y_max: Some(1.0),
            series: vec![Series {
                label: "DETECTOR".into(),
                color: [40, 120, 40],
                dashed: false,
                marker: Marker::None,
                no_line: false,
                points: e.curve.iter().map(|p| (p.recall, p.precision)).collect(),
            }],
        }],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voc_parses_and_bad_voc_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.xml");
        std::fs::write(&p, "<annotation><object><name>aspa</name><bndbox><xmin>11</xmin><ymin>21</ymin><xmax>30</xmax><ymax>80</ymax></bndbox></object></annotation>").unwrap();
        assert_eq!(read_voc(&p).unwrap(), vec![[10, 20, 29, 79]]);
        std::fs::write(
            &p,
            "<annotation><object><bndbox><xmin>x</xmin></bndbox></object></annotation>",
        )
        .unwrap();
        let e = read_voc(&p).unwrap_err().to_string();
        assert!(e.contains("a.xml") && e.contains("not a number"), "{e}");
        std::fs::write(&p, "<annotation><object><bndbox><xmin>5</xmin><ymin>5</ymin><xmax>2</xmax><ymax>9</ymax></bndbox></object></annotation>").unwrap();
        assert!(read_voc(&p).unwrap_err().to_string().contains("max < min"));
    }
}
