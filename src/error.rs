//! The library's one error type: every failure says what went wrong and where.
//!
//! External data (files, frames, replies from hardware) never panics the
//! library; it comes back as an [`Error`] whose message names the file, the
//! field or byte offset, and what was expected.

use std::path::{Path, PathBuf};

/// Result alias used throughout the library.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in asparagus-vision.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be opened or read.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file was read but its contents are not what the format requires.
    #[error("{path}: {what}")]
    Format { path: PathBuf, what: String },
    /// A depth or RGB frame does not fit the calibration or the stage it is fed to.
    #[error("frame: {0}")]
    Frame(String),
    /// A calibration or configuration value is out of range or inconsistent.
    #[error("config: {0}")]
    Config(String),
    /// The GPU backend failed: no adapter, a device error, a validation error.
    #[error("gpu: {0}")]
    Gpu(String),
    /// A device (motion controller, encoder interface) failed, refused a
    /// command, timed out or sent something that is not its protocol; the
    /// message names the device, the command and what came back.
    #[error("{device}: {what}")]
    Device { device: String, what: String },
    /// A motion target outside the configured workspace; nothing was sent.
    #[error("workspace: {0}")]
    Workspace(String),
}

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// A device error.
    pub fn device(device: impl Into<String>, what: impl Into<String>) -> Self {
        Error::Device {
            device: device.into(),
            what: what.into(),
        }
    }

    /// A format error in `path`.
    pub fn format(path: &Path, what: impl Into<String>) -> Self {
        Error::Format {
            path: path.to_path_buf(),
            what: what.into(),
        }
    }
}
