//! 16-bit depth images (PNG and TIFF, one grey channel, raw sensor units,
//! 0 = no return) → [`DepthFrame`], and a PNG16 writer.

use std::path::Path;

use crate::calib::CameraCalibration;
use crate::error::{Error, Result};
use crate::frame::DepthFrame;

/// Read a 16-bit single-channel PNG or TIFF depth image (chosen by its magic bytes).
pub fn read_depth_image(path: &Path) -> Result<DepthFrame> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        read_png16(path, &bytes)
    } else if bytes.starts_with(b"II*\0") || bytes.starts_with(b"MM\0*") {
        read_tiff16(path, &bytes)
    } else {
        Err(Error::format(
            path,
            format!(
                "not a PNG or TIFF depth image (first bytes {:02x?})",
                &bytes[..bytes.len().min(8)]
            ),
        ))
    }
}

/// Read a depth image and check that it has the calibration's size.
pub fn read_depth_for(path: &Path, calib: &CameraCalibration) -> Result<DepthFrame> {
    let f = read_depth_image(path)?;
    if (f.width, f.height) != (calib.width, calib.height) {
        return Err(Error::format(
            path,
            format!(
                "depth image is {}x{} but the calibration{} is for {}x{}",
                f.width,
                f.height,
                if calib.name.is_empty() {
                    String::new()
                } else {
                    format!(" '{}'", calib.name)
                },
                calib.width,
                calib.height
            ),
        ));
    }
    Ok(f)
}

fn read_png16(path: &Path, bytes: &[u8]) -> Result<DepthFrame> {
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::IDENTITY);
    let mut reader = dec
        .read_info()
        .map_err(|e| Error::format(path, format!("PNG header: {e}")))?;
    let info = reader.info();
    let (w, h) = (info.width, info.height);
    if info.color_type != png::ColorType::Grayscale || info.bit_depth != png::BitDepth::Sixteen {
        return Err(Error::format(
            path,
            format!(
                "PNG is {:?} {:?}-bit; a depth image must be 16-bit greyscale",
                info.color_type, info.bit_depth as u8
            ),
        ));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| Error::format(path, "PNG image too large"))?;
    let mut buf = vec![0u8; size];
    reader
        .next_frame(&mut buf)
        .map_err(|e| Error::format(path, format!("PNG data: {e}")))?;
    let data = buf
        .chunks_exact(2)
        .take(w as usize * h as usize)
        .map(|c| u16::from_be_bytes([c[0], c[1]]))
        .collect();
    DepthFrame::new(w, h, data).map_err(|e| Error::format(path, e.to_string()))
}

fn read_tiff16(path: &Path, bytes: &[u8]) -> Result<DepthFrame> {
    use tiff::decoder::{Decoder, DecodingResult};
    let mut dec =
        Decoder::new(std::io::Cursor::new(bytes)).map_err(|e| Error::format(path, format!("TIFF header: {e}")))?;
    let (w, h) = dec
        .dimensions()
        .map_err(|e| Error::format(path, format!("TIFF dimensions: {e}")))?;
    let ct = dec
        .colortype()
        .map_err(|e| Error::format(path, format!("TIFF colour type: {e}")))?;
    if ct != tiff::ColorType::Gray(16) {
        return Err(Error::format(
            path,
            format!("TIFF is {ct:?}; a depth image must be 16-bit greyscale (Gray(16))"),
        ));
    }
    match dec
        .read_image()
        .map_err(|e| Error::format(path, format!("TIFF data: {e}")))?
    {
        DecodingResult::U16(data) => DepthFrame::new(w, h, data).map_err(|e| Error::format(path, e.to_string())),
        _ => Err(Error::format(path, "TIFF data is not 16-bit")),
    }
}

/// Write a depth frame as a 16-bit greyscale PNG.
pub fn write_png16(path: &Path, frame: &DepthFrame) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), frame.width, frame.height);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    let mut w = enc
        .write_header()
        .map_err(|e| Error::format(path, format!("PNG: {e}")))?;
    let bytes: Vec<u8> = frame.data.iter().flat_map(|d| d.to_be_bytes()).collect();
    w.write_image_data(&bytes)
        .map_err(|e| Error::format(path, format!("PNG: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame_path() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("data/depth_frames/pcl_openni_2012/frame_20121214T142256.332395_depth.tiff")
    }

    #[test]
    fn reads_the_openni_tiff() {
        let f = read_depth_image(&frame_path()).unwrap();
        assert_eq!((f.width, f.height), (640, 480));
        assert_eq!(f.data.iter().filter(|&&d| d != 0).count(), 271_328);
    }

    #[test]
    fn png16_round_trip() {
        let f = DepthFrame::new(5, 3, (0..15).map(|i| i * 4000 + 1).collect()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.png");
        write_png16(&p, &f).unwrap();
        assert_eq!(read_depth_image(&p).unwrap(), f);
    }

    #[test]
    fn wrong_size_missing_and_garbage_are_errors() {
        let calib = CameraCalibration {
            name: "kinect_v2".into(),
            width: 512,
            height: 424,
            fx: 365.0,
            fy: 365.0,
            cx: 256.0,
            cy: 212.0,
            depth_scale: 0.001,
            distortion: Default::default(),
        };
        let e = read_depth_for(&frame_path(), &calib).unwrap_err().to_string();
        assert!(
            e.contains("332395_depth.tiff") && e.contains("640x480") && e.contains("512x424"),
            "{e}"
        );
        let e = read_depth_image(Path::new("/no/such/depth.png"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/no/such/depth.png"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("junk.png");
        std::fs::write(&p, b"hello").unwrap();
        let e = read_depth_image(&p).unwrap_err().to_string();
        assert!(e.contains("junk.png") && e.contains("not a PNG or TIFF"), "{e}");
        // A truncated TIFF.
        let bytes = std::fs::read(frame_path()).unwrap();
        let p = dir.path().join("cut.tiff");
        std::fs::write(&p, &bytes[..bytes.len() / 3]).unwrap();
        let e = read_depth_image(&p).unwrap_err().to_string();
        assert!(e.contains("cut.tiff") && e.contains("TIFF"), "{e}");
    }
}
