//! What a GenICam source counts, for the run's report.

use serde::Serialize;

use crate::track::sync::SyncStats;

/// The source's counters, in the run's report.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CameraReport {
    pub device: String,
    pub model: String,
    pub pixel_format: String,
    pub width: u32,
    pub height: u32,
    /// The frame rate the camera reports (free run), frames/s.
    pub frame_rate: Option<f64>,
    pub exposure_us: Option<f64>,
    pub trigger: String,
    /// Frames the camera numbered while the source ran (its frame ids, and
    /// its outages at their length): each was delivered, passed over (`stale`) or `lost`.
    pub numbered: u64,
    /// Frames handed to the engine.
    pub delivered: u64,
    /// aravis' stream statistics over every connection: buffers completed,
    /// failed (missing packets, timeouts) and underruns (GigE Vision: each
    /// packet of a frame that found no free buffer, so the consumer fell
    /// behind; the frame itself is a gap in `lost`).
    pub completed: u64,
    pub failed: u64,
    pub underruns: u64,
    /// Frames passed over because a newer one was waiting (`latest`): the
    /// consumer fell behind.
    pub stale: u64,
    /// Frames of the wrong size or pixel format, dropped.
    pub wrong_format: u64,
    /// Frames the camera sent that never reached the engine whole: gaps in
    /// its frame ids (failed buffers and underruns leave gaps too), and the
    /// frames of its outages (their length at its frame rate).
    pub lost: u64,
    /// Seconds the camera sent nothing across its outages, from the last
    /// frame before each to the first after reopening it.
    pub outage_s: f64,
    /// The frames of `lost` counted for the outages (their length at the
    /// frame rate); the rest are gaps in the frame ids.
    pub outage_lost: u64,
    /// Times the camera was lost, and reopened.
    pub disconnects: u64,
    pub reconnects: u64,
    /// Failed reopening attempts.
    pub reconnect_failures: u64,
    /// The RGB camera's matching, when there is one.
    pub sync: Option<SyncStats>,
    pub last_error: Option<String>,
}
