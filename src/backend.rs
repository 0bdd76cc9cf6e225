//! Where the heavy stages run: the CPU twins or a GPU adapter, and how the
//! user's choice (`--backend`, `[gpu]`, `ASPARAGUS_ADAPTER`) picks one.

use std::sync::Arc;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::gpu::{GpuContext, GpuOptions};

/// Which backend the user asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum BackendChoice {
    /// A hardware GPU when one exists, else the CPU.
    Auto,
    Cpu,
    /// Any GPU adapter, software (lavapipe) included.
    Gpu,
}

/// The `[gpu]` section: which adapter the GPU backend takes.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct GpuConfig {
    /// Take the adapter whose name contains this substring (case-insensitive);
    /// the `ASPARAGUS_ADAPTER` environment variable overrides it. Unset: the
    /// first hardware adapter.
    pub adapter: Option<String>,
}

/// Where the heavy stages run.
#[derive(Clone, Debug)]
pub enum Backend {
    Cpu,
    Gpu(Arc<GpuContext>),
}

impl Backend {
    /// Resolve a choice: `Auto` takes a hardware adapter or falls back to the
    /// CPU (a software adapter is slower than the CPU backend); `Gpu` takes
    /// any adapter and is an error when there is none.
    pub fn select(choice: BackendChoice, cfg: &GpuConfig) -> Result<Backend> {
        let forced = std::env::var("ASPARAGUS_ADAPTER").is_ok_and(|s| !s.is_empty());
        match choice {
            BackendChoice::Cpu => Ok(Backend::Cpu),
            BackendChoice::Gpu => Ok(Backend::Gpu(Arc::new(GpuContext::new(&GpuOptions {
                adapter: cfg.adapter.clone(),
                allow_software: true,
            })?))),
            BackendChoice::Auto => match GpuContext::new(&GpuOptions {
                adapter: cfg.adapter.clone(),
                allow_software: forced,
            }) {
                Ok(ctx) => Ok(Backend::Gpu(Arc::new(ctx))),
                Err(e) if forced => Err(e),
                Err(e) => {
                    tracing::info!("no hardware GPU, using the CPU backend ({e})");
                    Ok(Backend::Cpu)
                }
            },
        }
    }

    /// "cpu" or "gpu".
    pub fn name(&self) -> &'static str {
        match self {
            Backend::Cpu => "cpu",
            Backend::Gpu(_) => "gpu",
        }
    }

    /// The adapter's name, or the CPU's description.
    pub fn adapter(&self) -> String {
        match self {
            Backend::Cpu => format!("cpu ({} threads)", rayon::current_num_threads()),
            Backend::Gpu(ctx) => ctx.adapter_name().to_string(),
        }
    }
}
