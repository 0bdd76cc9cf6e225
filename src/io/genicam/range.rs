//! A GenICam range component (the depth a ToF camera sends) as our depth
//! frame. The camera's value v means `v * scale + offset` metres (SFNC's
//! Scan3dCoordinateScale / Scan3dCoordinateOffset, or the configured scale
//! for a plain Mono16 stream); the frame carries it in the calibration's
//! depth unit, 0 for no return. Pixel data is little-endian (GigE Vision
//! and USB3 Vision transmit multi-byte pixels least significant byte first).

use crate::error::{Error, Result};

/// The pixel formats a range component comes in (PFNC codes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RangePixel {
    Mono16,
    Coord3dC16,
}

impl RangePixel {
    pub const MONO16: u32 = 0x0110_0007;
    pub const COORD3D_C16: u32 = 0x0110_00B8;

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "Mono16" => Ok(RangePixel::Mono16),
            "Coord3D_C16" => Ok(RangePixel::Coord3dC16),
            _ => Err(Error::Config(format!(
                "[genicam] pixel_format {name:?}: expected Coord3D_C16 or Mono16"
            ))),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            RangePixel::Mono16 => "Mono16",
            RangePixel::Coord3dC16 => "Coord3D_C16",
        }
    }

    pub fn code(self) -> u32 {
        match self {
            RangePixel::Mono16 => Self::MONO16,
            RangePixel::Coord3dC16 => Self::COORD3D_C16,
        }
    }
}

/// How a camera's range values become depth.
#[derive(Clone, Debug, PartialEq)]
pub struct RangeFormat {
    pub pixel: RangePixel,
    pub width: u32,
    pub height: u32,
    /// Metres per camera unit, and the offset added (metres).
    pub scale_m: f64,
    pub offset_m: f64,
    /// The value that means "no return" (Scan3dInvalidDataValue), besides 0.
    pub invalid: Option<u16>,
    /// Metres per unit of the frame handed over (the calibration's depth_scale).
    pub out_scale_m: f64,
}

impl RangeFormat {
    /// The frame's samples from one buffer's image: its format and size
    /// must be the configured ones (an error saying which differs).
    pub fn depth(&self, pixel_format: u32, width: u32, height: u32, bytes: &[u8]) -> Result<Vec<u16>> {
        if pixel_format != self.pixel.code() {
            return Err(Error::Frame(format!(
                "pixel format 0x{pixel_format:08X}, expected {} (0x{:08X})",
                self.pixel.name(),
                self.pixel.code()
            )));
        }
        if (width, height) != (self.width, self.height) {
            return Err(Error::Frame(format!(
                "frame is {width}x{height}, the camera was set to {}x{}",
                self.width, self.height
            )));
        }
        let n = width as usize * height as usize;
        if bytes.len() < 2 * n {
            return Err(Error::Frame(format!(
                "{width}x{height} {} needs {} bytes, the buffer has {}",
                self.pixel.name(),
                2 * n,
                bytes.len()
            )));
        }
        let raw = bytes[..2 * n].chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]]));
        let invalid = self.invalid.unwrap_or(0);
        if self.offset_m == 0.0 && self.scale_m == self.out_scale_m {
            return Ok(raw.map(|v| if v == invalid { 0 } else { v }).collect());
        }
        let (k, c) = (self.scale_m / self.out_scale_m, self.offset_m / self.out_scale_m);
        Ok(raw
            .map(|v| {
                if v == 0 || v == invalid {
                    return 0;
                }
                let d = (v as f64 * k + c).round();
                // Beyond the frame's range, or at or before the camera: no return.
                if (1.0..=65535.0).contains(&d) {
                    d as u16
                } else {
                    0
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fmt(scale: f64, offset: f64, out: f64) -> RangeFormat {
        RangeFormat {
            pixel: RangePixel::Mono16,
            width: 2,
            height: 2,
            scale_m: scale,
            offset_m: offset,
            invalid: Some(0xFFFF),
            out_scale_m: out,
        }
    }

    fn le(v: &[u16]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn same_unit_copies_and_blanks_the_invalid_value() {
        let f = fmt(0.001, 0.0, 0.001);
        let d = f.depth(RangePixel::MONO16, 2, 2, &le(&[1, 0x1234, 0xFFFF, 0])).unwrap();
        assert_eq!(d, vec![1, 0x1234, 0, 0]);
    }

    #[test]
    fn scale_and_offset_are_carried_into_the_frame_unit() {
        // 0.25 mm units with a 0.1 m offset, handed over in mm.
        let f = fmt(0.00025, 0.1, 0.001);
        let d = f.depth(RangePixel::MONO16, 2, 2, &le(&[4000, 1, 0, 0xFFFF])).unwrap();
        assert_eq!(d, vec![1100, 100, 0, 0]);
        // A negative offset that puts a return at or before the camera: none.
        let g = fmt(0.001, -0.5, 0.001);
        assert_eq!(
            g.depth(RangePixel::MONO16, 2, 2, &le(&[400, 501, 1, 2])).unwrap(),
            vec![0, 1, 0, 0]
        );
    }

    #[test]
    fn wrong_format_size_or_length_is_an_error_naming_it() {
        let f = fmt(0.001, 0.0, 0.001);
        let e = f.depth(0x0108_0001, 2, 2, &le(&[0; 4])).unwrap_err().to_string();
        assert!(e.contains("0x01080001") && e.contains("Mono16"), "{e}");
        let e = f.depth(RangePixel::MONO16, 3, 2, &le(&[0; 6])).unwrap_err().to_string();
        assert!(e.contains("3x2") && e.contains("2x2"), "{e}");
        let e = f.depth(RangePixel::MONO16, 2, 2, &le(&[0; 3])).unwrap_err().to_string();
        assert!(e.contains("8 bytes") && e.contains("has 6"), "{e}");
    }
}
