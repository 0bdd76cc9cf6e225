//! 16-bit depth images (PNG and TIFF, one grey channel, raw sensor units,
//! 0 = no return) → [`DepthFrame`], and a PNG16 writer.

use std::path::Path;

use crate::calib::CameraCalibration;
use crate::error::{Error, Result};
use crate::frame::DepthFrame;

/// Pixels a depth image may have unless `ASPARAGUS_MAX_PIXELS` says
/// otherwise (8192 x 8192; decoding takes 4 bytes a pixel).
pub const MAX_PIXELS: u64 = 1 << 26;

/// The largest image the readers decode ([`MAX_PIXELS`], or `ASPARAGUS_MAX_PIXELS`).
pub fn max_pixels() -> u64 {
    std::env::var("ASPARAGUS_MAX_PIXELS")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(MAX_PIXELS)
}

/// Read a 16-bit single-channel PNG or TIFF depth image (chosen by its magic bytes).
pub fn read_depth_image(path: &Path) -> Result<DepthFrame> {
    read_checked(path, None)
}

/// The image's size from its header, checked against `expect` (the
/// calibration's size and name) and the pixel limit before anything is decoded.
fn check_size(path: &Path, (w, h): (u32, u32), expect: Option<&CameraCalibration>) -> Result<()> {
    if let Some(calib) = expect {
        if (w, h) != (calib.width, calib.height) {
            return Err(Error::format(
                path,
                format!(
                    "depth image is {w}x{h} but the calibration{} is for {}x{}",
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
    }
    let limit = max_pixels();
    if w as u64 * h as u64 > limit {
        return Err(Error::format(
            path,
            format!("depth image is {w}x{h}, more than the reader's limit of {limit} pixels (set ASPARAGUS_MAX_PIXELS to raise it)"),
        ));
    }
    Ok(())
}

fn read_checked(path: &Path, expect: Option<&CameraCalibration>) -> Result<DepthFrame> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode_depth_image(path, &bytes, expect)
}

/// Decode PNG or TIFF bytes (`path` names them in errors), checked against
/// `expect` and the pixel limit from the header before decoding.
pub fn decode_depth_image(path: &Path, bytes: &[u8], expect: Option<&CameraCalibration>) -> Result<DepthFrame> {
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        read_png16(path, bytes, expect)
    } else if bytes.starts_with(b"II*\0") || bytes.starts_with(b"MM\0*") {
        read_tiff16(path, bytes, expect)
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

/// Read a depth image and check that it has the calibration's size (from
/// its header, before decoding).
pub fn read_depth_for(path: &Path, calib: &CameraCalibration) -> Result<DepthFrame> {
    read_checked(path, Some(calib))
}

fn read_png16(path: &Path, bytes: &[u8], expect: Option<&CameraCalibration>) -> Result<DepthFrame> {
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::IDENTITY);
    let mut reader = dec
        .read_info()
        .map_err(|e| Error::format(path, format!("PNG header: {e}")))?;
    let info = reader.info();
    let (w, h) = (info.width, info.height);
    check_size(path, (w, h), expect)?;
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

fn read_tiff16(path: &Path, bytes: &[u8], expect: Option<&CameraCalibration>) -> Result<DepthFrame> {
    use tiff::decoder::{Decoder, DecodingResult};
    let mut dec =
        Decoder::new(std::io::Cursor::new(bytes)).map_err(|e| Error::format(path, format!("TIFF header: {e}")))?;
    let (w, h) = dec
        .dimensions()
        .map_err(|e| Error::format(path, format!("TIFF dimensions: {e}")))?;
    check_size(path, (w, h), expect)?;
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
    fn a_huge_image_is_refused_from_its_header() {
        // A 9000 x 9000 all-zero PNG: a small file, 324 MB once decoded.
        let dir = std::env::temp_dir().join(format!("asparagus-bomb-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("bomb.png");
        {
            let file = std::fs::File::create(&p).unwrap();
            let mut enc = png::Encoder::new(std::io::BufWriter::new(file), 9_000, 9_000);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Sixteen);
            let mut w = enc.write_header().unwrap().into_stream_writer().unwrap();
            let row = vec![0u8; 18_000];
            for _ in 0..9_000 {
                std::io::Write::write_all(&mut w, &row).unwrap();
            }
            w.finish().unwrap();
        }
        let e = read_depth_image(&p).unwrap_err().to_string();
        assert!(e.contains("9000x9000") && e.contains("limit of 67108864"), "{e}");
        let calib = crate::sim::kinect_v2();
        let e = read_depth_for(&p, &calib).unwrap_err().to_string();
        assert!(e.contains("but the calibration") && e.contains("512x424"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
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
