//! The wgpu context: adapter choice, device creation, error scopes, readback.
//!
//! Adapter choice: `ASPARAGUS_ADAPTER=<substring>` (or `gpu.adapter` in the
//! config) picks by name, case-insensitive, and fails with the list of
//! adapters when nothing matches. Otherwise a discrete GPU is preferred, then
//! integrated, virtual and other; a software (CPU) adapter such as lavapipe is
//! taken only when `allow_software` is set. Timestamp queries (the GPU
//! frame's per-stage times) are enabled when the adapter offers them inside
//! encoders; `ASPARAGUS_NO_TIMESTAMPS=1` leaves them off. Nothing here panics: a missing
//! adapter, a failed device request or a validation error is an [`Error::Gpu`].

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use wgpu::util::DeviceExt;

use crate::error::{Error, Result};

/// Invocations per workgroup of every 1-D kernel (keep in sync with
/// `shaders/common.wgsl::WG_SIZE`).
pub const WG_SIZE: u32 = 256;

/// Most workgroups along one dispatch dimension (WebGPU's guaranteed limit).
pub const MAX_GROUPS_PER_DIM: u32 = 65_535;

/// How to install the software adapter our tests and CI use.
pub const LAVAPIPE_HINT: &str =
    "install lavapipe (software Vulkan) with `apt-get install -y mesa-vulkan-drivers libvulkan1`, \
     or run with `--backend cpu`";

/// How to pick an adapter.
#[derive(Clone, Debug, Default)]
pub struct GpuOptions {
    /// Substring of the adapter name; `ASPARAGUS_ADAPTER` overrides it.
    pub adapter: Option<String>,
    /// Accept a software adapter (lavapipe, SwiftShader, WARP).
    pub allow_software: bool,
}

/// One wgpu device and queue, shared by every kernel of a process.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    /// True when `Features::SUBGROUP` was offered and enabled.
    pub subgroups: bool,
    /// True when timestamp queries inside encoders were offered and enabled
    /// (the GPU frame's per-stage times).
    pub timestamps: bool,
    uncaptured: Arc<Mutex<Vec<String>>>,
    /// Queue submissions and mapped readbacks so far (every submission of
    /// this crate goes through [`GpuContext::submit`], every readback
    /// through [`GpuContext::read_mapped`]; `tests/gpu_frame.rs` counts them).
    submissions: AtomicU64,
    readbacks: AtomicU64,
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuContext").field("adapter", &self.info.name).finish()
    }
}

fn instance() -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = wgpu::Backends::VULKAN | wgpu::Backends::METAL | wgpu::Backends::DX12;
    desc.flags = wgpu::InstanceFlags::from_build_config();
    wgpu::Instance::new(desc.with_env())
}

/// Every adapter wgpu can see, for `--list-adapters` and error messages.
pub fn list_adapters() -> Vec<wgpu::AdapterInfo> {
    let inst = instance();
    pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()))
        .iter()
        .map(|a| a.get_info())
        .collect()
}

/// A one-line description of an adapter.
pub fn describe(info: &wgpu::AdapterInfo) -> String {
    format!(
        "{} ({:?}, {:?}, driver {})",
        info.name, info.device_type, info.backend, info.driver
    )
}

fn type_rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

impl GpuContext {
    /// Pick an adapter and open a device on it.
    pub fn new(opts: &GpuOptions) -> Result<Self> {
        let inst = instance();
        let adapters = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()));
        let names: Vec<String> = adapters.iter().map(|a| describe(&a.get_info())).collect();
        let listing = if names.is_empty() {
            "none".to_string()
        } else {
            names.join("; ")
        };
        let filter = std::env::var("ASPARAGUS_ADAPTER")
            .ok()
            .filter(|s| !s.is_empty())
            .or_else(|| opts.adapter.clone());
        let mut candidates: Vec<wgpu::Adapter> = match &filter {
            Some(f) => {
                let f = f.to_lowercase();
                let hits: Vec<_> = adapters
                    .into_iter()
                    .filter(|a| a.get_info().name.to_lowercase().contains(&f))
                    .collect();
                if hits.is_empty() {
                    return Err(Error::Gpu(format!(
                        "no adapter name contains {f:?} (ASPARAGUS_ADAPTER); adapters found: {listing}"
                    )));
                }
                hits
            }
            None => {
                let hits: Vec<_> = adapters
                    .into_iter()
                    .filter(|a| opts.allow_software || a.get_info().device_type != wgpu::DeviceType::Cpu)
                    .collect();
                if hits.is_empty() {
                    let what = if opts.allow_software {
                        "no GPU adapter"
                    } else {
                        "no hardware GPU adapter"
                    };
                    return Err(Error::Gpu(format!(
                        "{what} found (adapters: {listing}); {LAVAPIPE_HINT}"
                    )));
                }
                hits
            }
        };
        candidates.sort_by_key(|a| type_rank(a.get_info().device_type));
        let adapter = candidates.swap_remove(0);
        Self::open(adapter)
    }

    fn open(adapter: wgpu::Adapter) -> Result<Self> {
        let info = adapter.get_info();
        let subgroups = adapter.features().contains(wgpu::Features::SUBGROUP);
        let mut required_features = wgpu::Features::empty();
        if subgroups {
            required_features |= wgpu::Features::SUBGROUP;
        }
        let ts = wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS;
        let timestamps = adapter.features().contains(ts) && std::env::var_os("ASPARAGUS_NO_TIMESTAMPS").is_none();
        if timestamps {
            required_features |= ts;
        }
        let desc = wgpu::DeviceDescriptor {
            label: Some("asparagus-vision"),
            required_features,
            required_limits: adapter.limits(),
            ..Default::default()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc))
            .map_err(|e| Error::Gpu(format!("request_device on {}: {e}", describe(&info))))?;
        let uncaptured = Arc::new(Mutex::new(Vec::new()));
        let sink = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            tracing::error!("wgpu uncaptured error: {e}");
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        Ok(GpuContext {
            device,
            queue,
            info,
            subgroups,
            timestamps,
            uncaptured,
            submissions: AtomicU64::new(0),
            readbacks: AtomicU64::new(0),
        })
    }

    /// The adapter's name (lavapipe reports "llvmpipe (LLVM …)").
    pub fn adapter_name(&self) -> &str {
        &self.info.name
    }

    /// True for a software rasteriser such as lavapipe.
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// Run `f` inside validation and out-of-memory error scopes; any error
    /// they catch (or any uncaptured error raised meanwhile) is returned,
    /// labelled with `what`.
    pub fn scoped<T>(&self, what: &str, f: impl FnOnce() -> T) -> Result<T> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let v = pollster::block_on(validation.pop());
        let o = pollster::block_on(oom.pop());
        if let Some(e) = v.or(o) {
            return Err(Error::Gpu(format!("{what}: {e}")));
        }
        self.take_uncaptured(what)?;
        Ok(out)
    }

    fn take_uncaptured(&self, what: &str) -> Result<()> {
        let mut v = self
            .uncaptured
            .lock()
            .map_err(|_| Error::Gpu("error sink poisoned".into()))?;
        if v.is_empty() {
            return Ok(());
        }
        let msg = v.join("; ");
        v.clear();
        Err(Error::Gpu(format!("{what}: {msg}")))
    }

    /// A shader module from `shaders/NAME.wgsl` with imports resolved.
    pub fn shader(&self, name: &str) -> Result<wgpu::ShaderModule> {
        let src = crate::gpu::shaders::source(name)?;
        self.scoped(&format!("compiling shaders/{name}.wgsl"), || {
            self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(name),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            })
        })
    }

    /// A buffer initialised from `data`.
    pub fn buffer_init(&self, label: &str, data: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: data,
            usage,
        })
    }

    /// Submit one command buffer (counted).
    pub fn submit(&self, commands: wgpu::CommandBuffer) -> wgpu::SubmissionIndex {
        self.submissions.fetch_add(1, Ordering::Relaxed);
        self.queue.submit([commands])
    }

    /// Queue submissions made through [`GpuContext::submit`] so far.
    pub fn submissions(&self) -> u64 {
        self.submissions.load(Ordering::Relaxed)
    }

    /// Buffers mapped and read back through [`GpuContext::read_mapped`] so far.
    pub fn readbacks(&self) -> u64 {
        self.readbacks.load(Ordering::Relaxed)
    }

    /// Block until all submitted work is done.
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| Error::Gpu(format!("waiting for the queue: {e}")))
    }

    /// Map a `MAP_READ` buffer whose copy has been submitted, and return its
    /// first `len` elements.
    pub fn read_mapped<T: bytemuck::Pod>(&self, staging: &wgpu::Buffer, len: usize) -> Result<Vec<T>> {
        let mut out = Vec::new();
        self.read_mapped_into(staging, len, &mut out)?;
        Ok(out)
    }

    /// [`GpuContext::read_mapped`] into `out` (cleared first): no allocation
    /// once `out` has held `len` elements (the GPU frame's readback).
    pub fn read_mapped_into<T: bytemuck::Pod>(
        &self,
        staging: &wgpu::Buffer,
        len: usize,
        out: &mut Vec<T>,
    ) -> Result<()> {
        let pending = self.map_pending(staging, (len * std::mem::size_of::<T>()) as u64, None);
        self.read_pending(pending, staging, out)
    }

    /// Ask for a `MAP_READ` buffer's first `bytes` once the work submitted so
    /// far is done (counted as a readback), without waiting:
    /// [`GpuContext::read_pending`] waits for `after` (the submission that
    /// fills it; `None`: everything submitted) and copies it out.
    pub fn map_pending(&self, staging: &wgpu::Buffer, bytes: u64, after: Option<wgpu::SubmissionIndex>) -> PendingRead {
        if bytes == 0 {
            return PendingRead { bytes, after, rx: None };
        }
        self.readbacks.fetch_add(1, Ordering::Relaxed);
        let (tx, rx) = std::sync::mpsc::channel();
        staging.slice(..bytes).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        PendingRead {
            bytes,
            after,
            rx: Some(rx),
        }
    }

    /// Wait for a [`PendingRead`] of `staging`, copy it into `out` (cleared
    /// first) and unmap the buffer.
    pub fn read_pending<T: bytemuck::Pod>(
        &self,
        pending: PendingRead,
        staging: &wgpu::Buffer,
        out: &mut Vec<T>,
    ) -> Result<()> {
        out.clear();
        let Some(rx) = pending.rx else { return Ok(()) };
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: pending.after,
                timeout: None,
            })
            .map_err(|e| Error::Gpu(format!("waiting for the queue: {e}")))?;
        rx.recv()
            .map_err(|_| Error::Gpu("readback: map callback never ran".into()))?
            .map_err(|e| Error::Gpu(format!("readback: {e}")))?;
        {
            let slice = staging.slice(..pending.bytes);
            let view = slice
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("readback: {e}")))?;
            out.extend_from_slice(bytemuck::cast_slice::<u8, T>(&view));
        }
        staging.unmap();
        Ok(())
    }
}

/// A readback asked for by [`GpuContext::map_pending`] and not yet read.
pub struct PendingRead {
    bytes: u64,
    after: Option<wgpu::SubmissionIndex>,
    rx: Option<std::sync::mpsc::Receiver<std::result::Result<(), wgpu::BufferAsyncError>>>,
}

/// Workgroup grid for `n` items of a 1-D kernel: x at most 65,535 groups,
/// then rows in y (the shader's `linear_index` undoes it).
pub fn grid_1d(n: u32) -> (u32, u32) {
    let groups = n.div_ceil(WG_SIZE).max(1);
    if groups <= MAX_GROUPS_PER_DIM {
        (groups, 1)
    } else {
        let y = groups.div_ceil(MAX_GROUPS_PER_DIM);
        (groups.div_ceil(y), y)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn grid_covers_every_item() {
        for n in [0u32, 1, 255, 256, 257, 65_535 * 256, 65_535 * 256 + 1, 40_000_000] {
            let (x, y) = super::grid_1d(n);
            assert!(x <= super::MAX_GROUPS_PER_DIM && y <= super::MAX_GROUPS_PER_DIM);
            assert!(x as u64 * y as u64 * super::WG_SIZE as u64 >= n as u64, "{n}");
        }
    }
}
