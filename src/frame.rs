//! Frame types: what comes from the sensors (depth, RGB) and what the first
//! stage makes of it (an organised point cloud in the depth camera's frame).
//!
//! Units: depth arrives as raw sensor units (millimetres for every camera we
//! support) and leaves `depth_to_points` in metres; timestamps are seconds.

use glam::Vec4;

use crate::error::{Error, Result};

/// One depth image, row-major, raw sensor units (see `CameraCalibration::depth_scale`).
/// A value of 0 means "no return".
#[derive(Clone, Debug, PartialEq)]
pub struct DepthFrame {
    pub width: u32,
    pub height: u32,
    /// `width * height` samples, row-major.
    pub data: Vec<u16>,
    /// Capture time in seconds (sensor clock or host clock, see the source).
    pub timestamp: f64,
}

impl DepthFrame {
    /// A frame from raw samples; errors when the sample count does not match the size.
    pub fn new(width: u32, height: u32, data: Vec<u16>) -> Result<Self> {
        let expected = width as usize * height as usize;
        if data.len() != expected {
            return Err(Error::Frame(format!(
                "depth frame {width}x{height} needs {expected} samples, got {}",
                data.len()
            )));
        }
        Ok(DepthFrame {
            width,
            height,
            data,
            timestamp: 0.0,
        })
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True when the frame has no pixels.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

/// One RGB image, row-major, 8 bits per channel, interleaved R, G, B.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbFrame {
    pub width: u32,
    pub height: u32,
    /// `3 * width * height` bytes.
    pub data: Vec<u8>,
    /// Capture time in seconds.
    pub timestamp: f64,
}

/// An organised point cloud: one point per depth pixel, row-major, in the
/// depth camera's frame (x right, y down, z along the optical axis), metres.
/// `w` is 1.0 for a valid point and 0.0 for an invalid one (whose xyz are 0).
#[derive(Clone, Debug, PartialEq)]
pub struct OrganisedCloud {
    pub width: u32,
    pub height: u32,
    pub points: Vec<Vec4>,
}

impl OrganisedCloud {
    /// Number of valid points (w > 0).
    pub fn valid_count(&self) -> usize {
        self.points.iter().filter(|p| p.w > 0.0).count()
    }

    /// Axis-aligned bounding box of the valid points, `None` when there are none.
    pub fn bbox(&self) -> Option<([f32; 3], [f32; 3])> {
        let mut it = self.points.iter().filter(|p| p.w > 0.0);
        let first = it.next()?;
        let (mut lo, mut hi) = (first.truncate(), first.truncate());
        for p in it {
            lo = lo.min(p.truncate());
            hi = hi.max(p.truncate());
        }
        Some((lo.to_array(), hi.to_array()))
    }
}
