//! A Faster R-CNN-style detector through ONNX Runtime (the `ort` crate with
//! `load-dynamic`: the library is found through `ORT_DYLIB_PATH`, which the
//! README's test command sets to the PyPI wheel's `libonnxruntime.so`).
//! The model takes `image` float32 [3, H, W] (RGB in 0..1) and answers
//! `boxes` [N, 4] (x0, y0, x1, y1 in input pixels), `labels` [N] (int64)
//! and `scores` [N]; torchvision's detectors export this way. The RGB frame
//! is resized (bilinear) to the model's fixed input size in Rust, and the
//! boxes are scaled back to the frame. Boxes keep when their score is above
//! the confidence threshold C_t and their class is one of `classes`.
//!
//! A missing library, a missing model, or a model with other inputs or
//! outputs is an error that says which and what was expected.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::session::Session;
use ort::value::Tensor;
use serde::{Deserialize, Serialize};

use super::{BoxSource, DetBox, TruthBoxes};
use crate::error::{Error, Result};
use crate::frame::RgbFrame;

/// Settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OnnxConfig {
    pub model: PathBuf,
    /// C_t: boxes need a score higher than this (default 0.5).
    pub confidence: f32,
    /// Classes kept (default [1]: asparagus).
    pub classes: Vec<i64>,
    /// Intra-op threads (default 2).
    pub threads: usize,
}

impl Default for OnnxConfig {
    fn default() -> Self {
        OnnxConfig {
            model: PathBuf::from("models/detector.onnx"),
            confidence: 0.5,
            classes: vec![1],
            threads: 2,
        }
    }
}

static ENV: OnceLock<std::result::Result<ort::environment::Environment, String>> = OnceLock::new();

/// Load the ONNX Runtime library once per process.
fn environment() -> Result<&'static ort::environment::Environment> {
    ENV.get_or_init(|| {
        let path = std::env::var("ORT_DYLIB_PATH").map_err(|_| {
            "ONNX Runtime library not found: set ORT_DYLIB_PATH to libonnxruntime.so (scripts/test fetches onnxruntime 1.32.0 from PyPI into .cache/)".to_string()
        })?;
        if !Path::new(&path).is_file() {
            return Err(format!("ONNX Runtime library not found: ORT_DYLIB_PATH={path} is not a file"));
        }
        let builder = ort::init_from(&path).map_err(|e| format!("loading ONNX Runtime from {path}: {e}"))?;
        builder
            .with_name("asparagus-vision")
            .build()
            .map_err(|e| format!("starting ONNX Runtime from {path}: {e}"))
    })
    .as_ref()
    .map_err(|e| Error::Config(e.clone()))
}

/// The detector.
pub struct OnnxDetector {
    pub cfg: OnnxConfig,
    session: Session,
    input: String,
    /// Model input size (W, H).
    pub input_size: (usize, usize),
}

impl OnnxDetector {
    pub fn new(cfg: OnnxConfig) -> Result<Self> {
        let path = cfg.model.clone();
        if !path.is_file() {
            return Err(Error::Format {
                path: path.clone(),
                what: "ONNX model not found".into(),
            });
        }
        let env = environment()?;
        let fmt = |what: String| Error::Format {
            path: path.clone(),
            what,
        };
        let session = Session::builder(env)
            .and_then(|mut b| {
                b = b.with_intra_threads(cfg.threads.max(1))?;
                b.commit_from_file(&path)
            })
            .map_err(|e| fmt(format!("ONNX Runtime cannot load the model: {e}")))?;
        let ins = session.inputs();
        let expect = "one input [3, H, W] float32 (H and W fixed) and outputs boxes [N, 4], labels [N], scores [N]";
        if ins.len() != 1 {
            return Err(fmt(format!("the model has {} inputs; expected {expect}", ins.len())));
        }
        let i0 = &ins[0];
        let shape: Vec<i64> = i0
            .dtype()
            .tensor_shape()
            .map(|s| s.iter().copied().collect())
            .unwrap_or_default();
        let is_f32 = i0.dtype().tensor_type() == Some(ort::value::TensorElementType::Float32);
        if !is_f32 || shape.len() != 3 || shape[0] != 3 || shape[1] <= 0 || shape[2] <= 0 {
            return Err(fmt(format!(
                "input {:?} is {:?} {shape:?}; expected {expect}",
                i0.name(),
                i0.dtype().tensor_type()
            )));
        }
        let names: Vec<&str> = session.outputs().iter().map(|o| o.name()).collect();
        for want in ["boxes", "labels", "scores"] {
            if !names.contains(&want) {
                return Err(fmt(format!("outputs are {names:?}, no {want:?}; expected {expect}")));
            }
        }
        Ok(OnnxDetector {
            input: i0.name().to_string(),
            input_size: (shape[2] as usize, shape[1] as usize),
            session,
            cfg,
        })
    }
}

/// Bilinear resize of interleaved RGB to planar [3, h, w] in 0..1.
pub fn to_chw(rgb: &RgbFrame, w: usize, h: usize) -> Result<Vec<f32>> {
    let (sw, sh) = (rgb.width as usize, rgb.height as usize);
    if sw == 0 || sh == 0 || rgb.data.len() != 3 * sw * sh {
        return Err(Error::Frame(format!(
            "RGB frame {}x{} carries {} bytes, expected {}",
            sw,
            sh,
            rgb.data.len(),
            3 * sw * sh
        )));
    }
    let mut out = vec![0f32; 3 * w * h];
    for y in 0..h {
        let fy = ((y as f32 + 0.5) * sh as f32 / h as f32 - 0.5).clamp(0.0, (sh - 1) as f32);
        let (y0, ty) = (fy.floor() as usize, fy.fract());
        let y1 = (y0 + 1).min(sh - 1);
        for x in 0..w {
            let fx = ((x as f32 + 0.5) * sw as f32 / w as f32 - 0.5).clamp(0.0, (sw - 1) as f32);
            let (x0, tx) = (fx.floor() as usize, fx.fract());
            let x1 = (x0 + 1).min(sw - 1);
            for c in 0..3 {
                let p = |xx: usize, yy: usize| rgb.data[3 * (yy * sw + xx) + c] as f32;
                let v = (p(x0, y0) * (1.0 - tx) + p(x1, y0) * tx) * (1.0 - ty)
                    + (p(x0, y1) * (1.0 - tx) + p(x1, y1) * tx) * ty;
                out[c * w * h + y * w + x] = v / 255.0;
            }
        }
    }
    Ok(out)
}

impl BoxSource for OnnxDetector {
    fn name(&self) -> String {
        format!("onnx:{}", self.cfg.model.display())
    }

    fn detect(&mut self, rgb: &RgbFrame, _: Option<&TruthBoxes>) -> Result<Vec<DetBox>> {
        let (w, h) = self.input_size;
        let data = to_chw(rgb, w, h)?;
        let path = self.cfg.model.clone();
        let fmt = |what: String| Error::Format {
            path: path.clone(),
            what,
        };
        let tensor = Tensor::from_array(([3usize, h, w], data)).map_err(|e| fmt(format!("input tensor: {e}")))?;
        let outputs = self
            .session
            .run(ort::inputs![self.input.as_str() => tensor])
            .map_err(|e| fmt(format!("inference failed: {e}")))?;
        let get_f32 = |name: &str| -> Result<(Vec<i64>, Vec<f32>)> {
            let v = outputs.get(name).ok_or_else(|| fmt(format!("no output {name:?}")))?;
            let (s, d) = v
                .try_extract_tensor::<f32>()
                .map_err(|e| fmt(format!("output {name:?} is not float32: {e}")))?;
            Ok((s.iter().copied().collect(), d.to_vec()))
        };
        let (bs, boxes) = get_f32("boxes")?;
        let (_, scores) = get_f32("scores")?;
        let lv = outputs
            .get("labels")
            .ok_or_else(|| fmt("no output \"labels\"".into()))?;
        let labels: Vec<i64> = match lv.try_extract_tensor::<i64>() {
            Ok((_, d)) => d.to_vec(),
            Err(_) => {
                let (_, d) = lv
                    .try_extract_tensor::<f32>()
                    .map_err(|e| fmt(format!("output \"labels\" is neither int64 nor float32: {e}")))?;
                d.iter().map(|&x| x as i64).collect()
            }
        };
        let n = scores.len();
        if bs.len() != 2 || bs[1] != 4 || boxes.len() != 4 * n || labels.len() != n {
            return Err(fmt(format!(
                "outputs disagree: boxes {bs:?}, {} labels, {} scores",
                labels.len(),
                n
            )));
        }
        let (sx, sy) = (rgb.width as f32 / w as f32, rgb.height as f32 / h as f32);
        Ok((0..n)
            .filter(|&i| scores[i] > self.cfg.confidence && self.cfg.classes.contains(&labels[i]))
            .filter(|&i| boxes[4 * i..4 * i + 4].iter().all(|v| v.is_finite()))
            .map(|i| DetBox {
                x0: boxes[4 * i] * sx,
                y0: boxes[4 * i + 1] * sy,
                x1: boxes[4 * i + 2] * sx,
                y1: boxes[4 * i + 3] * sy,
                score: scores[i],
                class: labels[i],
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(w: u32, h: u32, v: u8) -> RgbFrame {
        RgbFrame {
            width: w,
            height: h,
            data: vec![v; 3 * (w * h) as usize],
            timestamp: 0.0,
        }
    }

    fn model(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("models").join(name)
    }

    /// The committed test model through ONNX Runtime: boxes parsed, scaled to
    /// the frame, filtered by C_t and class; the scores prove the pixels got in.
    #[test]
    fn the_test_model_runs_and_boxes_map_to_the_frame() {
        let mut d = OnnxDetector::new(OnnxConfig {
            model: model("test_detector.onnx"),
            confidence: 0.0,
            classes: vec![1, 2],
            threads: 1,
        })
        .expect("the README test command provides ORT_DYLIB_PATH");
        assert_eq!(d.input_size, (576, 360));
        // A 1152x720 frame (twice the input) of grey 153 = 0.6.
        let b = d.detect(&frame(1152, 720, 153), None).unwrap();
        assert_eq!(b.len(), 2);
        assert_eq!([b[0].x0, b[0].y0, b[0].x1, b[0].y1], [20.0, 40.0, 220.0, 440.0]);
        // (ReduceMean over 622,080 floats rounds in its last digits.)
        assert!(
            (b[0].score - 0.6).abs() < 1e-3 && (b[1].score - 0.4).abs() < 1e-3,
            "{b:?}"
        );
        assert_eq!((b[0].class, b[1].class), (1, 2));
        // C_t and the class filter.
        d.cfg.confidence = 0.5;
        assert_eq!(d.detect(&frame(576, 360, 153), None).unwrap().len(), 1);
        d.cfg.confidence = 0.0;
        d.cfg.classes = vec![2];
        let only2 = d.detect(&frame(576, 360, 153), None).unwrap();
        assert_eq!(only2.len(), 1);
        assert_eq!(only2[0].class, 2);
        // A frame whose bytes do not match its size.
        let mut bad = frame(10, 10, 0);
        bad.data.pop();
        assert!(d
            .detect(&bad, None)
            .unwrap_err()
            .to_string()
            .contains("carries 299 bytes"));
    }

    #[test]
    fn missing_and_unexpected_models_are_clear_errors() {
        let e = OnnxDetector::new(OnnxConfig {
            model: model("no_such.onnx"),
            ..Default::default()
        })
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("no_such.onnx") && e.contains("not found"), "{e}");
        let e = OnnxDetector::new(OnnxConfig {
            model: model("test_wrong_io.onnx"),
            ..Default::default()
        })
        .err()
        .unwrap()
        .to_string();
        assert!(
            e.contains("test_wrong_io.onnx") && e.contains("expected one input [3, H, W]"),
            "{e}"
        );
        // Not a model at all.
        let dir = tempfile::tempdir().unwrap();
        let junk = dir.path().join("junk.onnx");
        std::fs::write(&junk, b"not protobuf").unwrap();
        let e = OnnxDetector::new(OnnxConfig {
            model: junk,
            ..Default::default()
        })
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("junk.onnx") && e.contains("cannot load"), "{e}");
    }

    #[test]
    fn resize_is_bilinear_and_planar() {
        // 2x1 frame: red then blue; resized to 4x1, the ends keep their colours.
        let f = RgbFrame {
            width: 2,
            height: 1,
            data: vec![255, 0, 0, 0, 0, 255],
            timestamp: 0.0,
        };
        let c = to_chw(&f, 4, 1).unwrap();
        assert_eq!(&c[0..4], &[1.0, 0.75, 0.25, 0.0]); // red plane
        assert_eq!(&c[8..12], &[0.0, 0.25, 0.75, 1.0]); // blue plane
    }
}
