//! Colour images → [`RgbFrame`]: 8-bit PNG (RGB, RGBA or grey) and baseline
//! JPEG, their size checked against the readers' pixel limit before decoding.

use std::path::Path;

use crate::error::{Error, Result};
use crate::frame::RgbFrame;

/// Decode PNG or JPEG bytes (`path` names them in errors).
pub fn decode_rgb(path: &Path, bytes: &[u8]) -> Result<RgbFrame> {
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        decode_png(path, bytes)
    } else if bytes.starts_with(&[0xff, 0xd8]) {
        decode_jpeg(path, bytes)
    } else {
        Err(Error::format(
            path,
            format!(
                "not a PNG or JPEG image (first bytes {:02x?})",
                &bytes[..bytes.len().min(8)]
            ),
        ))
    }
}

/// Read a colour image file.
pub fn read_rgb(path: &Path) -> Result<RgbFrame> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode_rgb(path, &bytes)
}

fn check(path: &Path, w: u32, h: u32) -> Result<()> {
    let limit = super::depth_image::max_pixels();
    if w == 0 || h == 0 || w as u64 * h as u64 > limit {
        return Err(Error::format(
            path,
            format!("colour image is {w}x{h}: empty, or more than the reader's limit of {limit} pixels (ASPARAGUS_MAX_PIXELS)"),
        ));
    }
    Ok(())
}

fn decode_png(path: &Path, bytes: &[u8]) -> Result<RgbFrame> {
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec
        .read_info()
        .map_err(|e| Error::format(path, format!("PNG header: {e}")))?;
    let (w, h) = (reader.info().width, reader.info().height);
    check(path, w, h)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| Error::format(path, "PNG image too large"))?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| Error::format(path, format!("PNG data: {e}")))?;
    let n = w as usize * h as usize;
    let data = match info.color_type {
        png::ColorType::Rgb => buf[..3 * n].to_vec(),
        png::ColorType::Rgba => buf.chunks_exact(4).take(n).flat_map(|c| [c[0], c[1], c[2]]).collect(),
        png::ColorType::Grayscale => buf[..n].iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => buf.chunks_exact(2).take(n).flat_map(|c| [c[0], c[0], c[0]]).collect(),
        other => {
            return Err(Error::format(
                path,
                format!("PNG colour type {other:?} is not an image"),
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

fn decode_jpeg(path: &Path, bytes: &[u8]) -> Result<RgbFrame> {
    let mut dec = jpeg_decoder::Decoder::new(std::io::Cursor::new(bytes));
    dec.read_info()
        .map_err(|e| Error::format(path, format!("JPEG header: {e}")))?;
    let info = dec.info().ok_or_else(|| Error::format(path, "JPEG header: no frame"))?;
    let (w, h) = (info.width as u32, info.height as u32);
    check(path, w, h)?;
    let pixels = dec
        .decode()
        .map_err(|e| Error::format(path, format!("JPEG data: {e}")))?;
    let n = w as usize * h as usize;
    let data = match info.pixel_format {
        jpeg_decoder::PixelFormat::RGB24 => pixels,
        jpeg_decoder::PixelFormat::L8 => pixels.iter().flat_map(|&g| [g, g, g]).collect(),
        other => {
            return Err(Error::format(
                path,
                format!("JPEG pixel format {other:?}: only RGB and grey"),
            ))
        }
    };
    if data.len() != 3 * n {
        return Err(Error::format(path, "JPEG data: short image"));
    }
    Ok(RgbFrame {
        width: w,
        height: h,
        data,
        timestamp: 0.0,
    })
}
