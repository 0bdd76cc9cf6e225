//! The first program to run: one real depth frame → an organised point cloud.
//!
//! ```text
//! cargo run --release --example depth_to_cloud            # CPU backend
//! cargo run --release --example depth_to_cloud -- gpu     # any GPU adapter (lavapipe too)
//! ```
//! It reads `data/depth_frames/pcl_openni_2012/…332395_depth.tiff` with the
//! intrinsics in `calibration/openni_525.toml`, converts it (thesis eq. 3.1),
//! prints what it found and writes `target/depth_to_cloud.pcd` (open it with
//! `pcl_viewer` or Open3D).

use std::path::Path;

use asparagus_vision::{cloud::CloudConfig, io, Backend, BackendChoice, CameraCalibration, CloudStage};

fn main() -> anyhow::Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let choice = match std::env::args().nth(1).as_deref() {
        Some("gpu") => BackendChoice::Gpu,
        Some("auto") => BackendChoice::Auto,
        _ => BackendChoice::Cpu,
    };
    let calib = CameraCalibration::load(&root.join("calibration/openni_525.toml"))?;
    let frame = io::depth_image::read_depth_for(
        &root.join("data/depth_frames/pcl_openni_2012/frame_20121214T142256.332395_depth.tiff"),
        &calib,
    )?;
    let backend = Backend::select(choice, &Default::default())?;
    let mut stage = CloudStage::new(&backend, &calib, &CloudConfig::default())?;
    let cloud = stage.run(&frame)?;
    println!("backend: {} ({})", backend.name(), backend.adapter());
    println!(
        "{}x{} pixels, {} valid points",
        cloud.width,
        cloud.height,
        cloud.valid_count()
    );
    if let Some((lo, hi)) = cloud.bbox() {
        println!("bounding box (m, camera frame): {lo:?} .. {hi:?}");
    }
    let out = root.join("target/depth_to_cloud.pcd");
    io::pcd::write_pcd_binary(&out, &cloud)?;
    println!("wrote {}", out.display());
    Ok(())
}
