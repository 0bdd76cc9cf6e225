//! Shared test rig: one GPU context for the whole test binary, seeded
//! inputs, and a dump of both outputs when a comparison fails.

use std::path::PathBuf;
use std::sync::OnceLock;

use asparagus_vision::gpu::{context::LAVAPIPE_HINT, GpuContext, GpuOptions};

/// The shared context. A missing adapter fails the test (never a silent pass).
pub fn gpu() -> &'static GpuContext {
    static CTX: OnceLock<Result<GpuContext, String>> = OnceLock::new();
    let r = CTX.get_or_init(|| {
        GpuContext::new(&GpuOptions {
            adapter: None,
            allow_software: true,
        })
        .map_err(|e| e.to_string())
    });
    match r {
        Ok(ctx) => ctx,
        Err(e) => panic!("GPU kernel tests need a Vulkan adapter: {e}\nTo run them on the CPU, {LAVAPIPE_HINT}."),
    }
}

/// Small seeded generator for test inputs (xorshift64*).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
    /// Uniform integer in [0, n).
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n.max(1)
    }
}

/// The MHM uniform of a `cols x rows` grid of samples one pixel apart
/// (ψ1 = 0.985, about cos 10°; ψ2 = 3 cm).
pub fn mhm_grid(cols: u32, rows: u32) -> asparagus_vision::layout::MhmParams {
    asparagus_vision::layout::MhmParams {
        width: cols,
        height: rows,
        alpha: 1,
        beta: 1,
        n_cols: cols,
        n_rows: rows,
        psi1: 0.985,
        psi2: 0.03,
        ..Default::default()
    }
}

/// MHM's grid samples (normal, point) for `ns` samples: mostly one plane
/// (normals of many lengths), some clutter, some invalid.
pub fn mhm_samples(rng: &mut Rng, ns: usize) -> (Vec<glam::Vec4>, Vec<glam::Vec4>) {
    use glam::Vec4;
    (0..ns)
        .map(|_| {
            let r = rng.range(0.0, 1.0);
            let (x, y) = (rng.range(-1.0, 1.0) as f32, rng.range(-1.0, 1.0) as f32);
            if r < 0.1 {
                (Vec4::ZERO, Vec4::ZERO)
            } else if r < 0.3 {
                (
                    Vec4::new(rng.range(-1.0, 1.0) as f32, rng.range(-1.0, 1.0) as f32, -1.0, 1.0),
                    Vec4::new(x, y, 1.2, 1.0),
                )
            } else {
                let n =
                    Vec4::new(0.05 * rng.range(-1.0, 1.0) as f32, 0.7, -0.7, 1.0) * (1.0 + rng.range(0.0, 50.0) as f32);
                (
                    Vec4::new(n.x, n.y, n.z, 1.0),
                    Vec4::new(x, y, 1.0 + y + 0.01 * rng.range(-1.0, 1.0) as f32, 1.0),
                )
            }
        })
        .unzip()
}

/// Write both outputs of a failed comparison to `kernels_tests/failures/`
/// (ignored by git) and return the folder, for the failure message.
pub fn dump(name: &str, gpu: &[u8], cpu: &[u8]) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("kernels_tests/failures");
    let _ = std::fs::create_dir_all(&dir);
    let _ = std::fs::write(dir.join(format!("{name}.gpu.bin")), gpu);
    let _ = std::fs::write(dir.join(format!("{name}.cpu.bin")), cpu);
    dir
}

/// Organised clouds of simulated frames (Kinect v2, ToF effects on), seeded:
/// `n` frames cycling through field and lab profiles.
pub fn sim_clouds(n: usize, seed: u64) -> Vec<asparagus_vision::OrganisedCloud> {
    use asparagus_vision::sim::{Profile, Simulator, TofConfig};
    let profiles = [
        "field-nz",
        "lab-sandbox:theta=35,cl=3",
        "field-ca",
        "lab-sandbox:theta=55,cl=6",
        "dowel-grid:pos=7",
    ];
    let calib = asparagus_vision::sim::kinect_v2();
    let mut stage =
        asparagus_vision::CloudStage::new(&asparagus_vision::Backend::Cpu, &calib, &Default::default()).unwrap();
    (0..n)
        .map(|i| {
            let p = Profile::parse(profiles[i % profiles.len()]).unwrap();
            let sim = Simulator::new(p, TofConfig::default(), seed + i as u64, 2).unwrap();
            stage.run(&sim.frame(i % 2).depth).unwrap()
        })
        .collect()
}

/// A cloud's points above its RANSAC plane (2 cm band; everything below
/// dropped), clustered: (plane, points, clusters, label of each point or
/// u32::MAX). `None` when the cloud has no plane.
pub fn clustered(
    cloud: &asparagus_vision::OrganisedCloud,
    min_size: usize,
) -> Option<asparagus_vision::bench::Clustered> {
    asparagus_vision::bench::clustered(cloud, min_size).ok()
}
