//! Criterion benchmarks: each kernel on the CPU backend and on the GPU
//! backend (whatever adapter exists; lavapipe figures are never performance
//! claims). `cargo bench --bench kernels`.

use asparagus_vision::{bench, cloud::CloudConfig, Backend, BackendChoice, CloudStage};
use criterion::{criterion_group, criterion_main, Criterion};

fn depth_to_points(c: &mut Criterion) {
    let mut backends = vec![Backend::Cpu];
    match Backend::select(BackendChoice::Gpu, &Default::default()) {
        Ok(b) => backends.push(b),
        Err(e) => eprintln!("no GPU row: {e}"),
    }
    for (w, h) in [(512, 424), (640, 480)] {
        let calib = bench::synthetic_camera(w, h);
        let frame = bench::synthetic_depth(w, h, 7);
        let mut group = c.benchmark_group(format!("depth_to_points/{w}x{h}"));
        for b in &backends {
            let mut stage = CloudStage::new(b, &calib, &CloudConfig::default()).expect("stage");
            group.bench_function(format!("{} ({})", b.name(), b.adapter()), |bench| {
                bench.iter(|| stage.run_in_place(&frame).expect("run"))
            });
        }
        group.finish();
    }
}

criterion_group!(benches, depth_to_points);
criterion_main!(benches);
