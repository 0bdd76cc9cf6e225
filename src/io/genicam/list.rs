//! The GenICam cameras aravis finds (`asparagus-vision cameras`), and the
//! lock every call into aravis' global device list takes.

use std::sync::Mutex;

use aravis::prelude::*;
use aravis::Camera;
use serde::Serialize;

/// aravis' device list is global state: one caller at a time.
pub(super) static ARAVIS: Mutex<()> = Mutex::new(());

/// A camera aravis found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeviceInfo {
    /// The id `genicam:ID` opens.
    pub id: String,
    pub vendor: String,
    pub model: String,
    pub serial: String,
    pub protocol: String,
    pub address: String,
    pub pixel_formats: Vec<String>,
    /// Why the camera could not be opened to read its pixel formats.
    pub error: Option<String>,
}

/// An aravis error as "what: its message".
pub(super) fn gerr(what: &str, e: aravis::glib::Error) -> String {
    format!("{what}: {}", e.message())
}

/// The ids of the GenICam cameras that answer discovery (none is opened).
pub fn discover() -> Vec<String> {
    let _g = ARAVIS.lock().unwrap_or_else(|p| p.into_inner());
    // SAFETY: the lock above makes this the only caller of aravis' device list.
    let found = unsafe { aravis::get_device_list() };
    found.iter().map(|d| d.id.to_string_lossy().into_owned()).collect()
}

/// The GenICam cameras on every interface aravis has (GigE Vision, USB3
/// Vision), each opened to read its serial number and pixel formats.
pub fn list() -> Vec<DeviceInfo> {
    let found = {
        let _g = ARAVIS.lock().unwrap_or_else(|p| p.into_inner());
        // SAFETY: the lock above makes this the only caller of aravis' device list.
        unsafe { aravis::get_device_list() }
    };
    found
        .into_iter()
        .map(|d| {
            let s = |c: &std::ffi::CString| c.to_string_lossy().into_owned();
            let id = s(&d.id);
            let mut info = DeviceInfo {
                id: id.clone(),
                vendor: s(&d.vendor),
                model: s(&d.model),
                serial: String::new(),
                protocol: s(&d.protocol),
                address: s(&d.address),
                pixel_formats: Vec::new(),
                error: None,
            };
            let cam = {
                let _g = ARAVIS.lock().unwrap_or_else(|p| p.into_inner());
                Camera::new(Some(&id))
            };
            match cam {
                Ok(cam) => {
                    info.serial = cam.device_serial_number().map(|g| g.to_string()).unwrap_or_default();
                    match cam.dup_available_pixel_formats_as_strings() {
                        Ok(f) => info.pixel_formats = f.iter().map(|g| g.to_string()).collect(),
                        Err(e) => info.error = Some(gerr("pixel formats", e)),
                    }
                }
                Err(e) => info.error = Some(gerr("open", e)),
            }
            info
        })
        .collect()
}
