//! `adapters`: the GPU adapters wgpu can see.

use asparagus_vision::gpu::context::{describe, list_adapters, LAVAPIPE_HINT};
use serde::Serialize;

use super::{Ctx, Report};

#[derive(Serialize)]
struct Adapter {
    name: String,
    device_type: String,
    backend: String,
    driver: String,
    #[serde(skip)]
    line: String,
}

#[derive(Serialize)]
struct AdaptersReport {
    adapters: Vec<Adapter>,
}

impl Report for AdaptersReport {
    fn text(&self) -> String {
        if self.adapters.is_empty() {
            return format!("no adapters; {LAVAPIPE_HINT}\n");
        }
        self.adapters.iter().map(|a| format!("{}\n", a.line)).collect()
    }
}

pub fn run(ctx: &Ctx) -> anyhow::Result<()> {
    let adapters = list_adapters()
        .iter()
        .map(|i| Adapter {
            name: i.name.clone(),
            device_type: format!("{:?}", i.device_type),
            backend: format!("{:?}", i.backend),
            driver: i.driver.clone(),
            line: describe(i),
        })
        .collect();
    ctx.emit(&AdaptersReport { adapters })
}
