//! The soil plane on real data against PCL 1.13's SACSegmentation (figures
//! measured on this project's machines with optimised coefficients,
//! threshold 0.01 m, 1000 iterations), on both backends; and "no plane" for
//! degenerate input.

use asparagus_vision::io::{depth_image, pcd};
use asparagus_vision::soil::{self, PlaneMethod, SoilConfig};
use asparagus_vision::{Backend, BackendChoice, CameraCalibration, CloudStage, OrganisedCloud};
use glam::Vec4;

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn openni() -> OrganisedCloud {
    let calib = CameraCalibration::load(&root().join("calibration/openni_525.toml")).unwrap();
    let f = depth_image::read_depth_for(
        &root().join("data/depth_frames/pcl_openni_2012/frame_20121214T142256.332395_depth.tiff"),
        &calib,
    )
    .unwrap();
    CloudStage::new(&Backend::Cpu, &calib, &Default::default())
        .unwrap()
        .run(&f)
        .unwrap()
}

fn table() -> OrganisedCloud {
    pcd::read_pcd(&root().join("data/pcl_tutorial_scans/table_scene_lms400_downsampled.pcd"))
        .unwrap()
        .into_cloud()
}

fn backends() -> Vec<Backend> {
    vec![
        Backend::Cpu,
        Backend::select(BackendChoice::Gpu, &Default::default()).expect("a GPU adapter (lavapipe)"),
    ]
}

fn check(name: &str, fit: &soil::PlaneFit, pcl: [f64; 4], pcl_inliers: u64) {
    let p = fit.plane.unwrap_or_else(|| panic!("{name}: no plane"));
    // PCL's plane up to the sign of the whole vector.
    let s = if p[0] * pcl[0] + p[1] * pcl[1] + p[2] * pcl[2] < 0.0 {
        -1.0
    } else {
        1.0
    };
    for i in 0..3 {
        assert!(
            (s * p[i] - pcl[i]).abs() <= 0.005,
            "{name}: normal {p:?} vs PCL {pcl:?}"
        );
    }
    assert!((s * p[3] - pcl[3]).abs() <= 0.005, "{name}: d {p:?} vs PCL {pcl:?}");
    let rel = (fit.inliers as f64 - pcl_inliers as f64).abs() / pcl_inliers as f64;
    assert!(rel <= 0.01, "{name}: {} inliers vs PCL {pcl_inliers}", fit.inliers);
    println!(
        "{name}: plane {p:?} ({} inliers) vs PCL {pcl:?} ({pcl_inliers})",
        fit.inliers
    );
}

#[test]
fn ransac_matches_pcl_on_real_data() {
    let mut cfg = SoilConfig::default();
    cfg.ransac.threshold = 0.01;
    cfg.ransac.hypotheses = 1000;
    let (o, t) = (openni(), table());
    for b in backends() {
        let fit = soil::fit_plane(&b, PlaneMethod::Ransac, &cfg, &o).unwrap();
        check(
            &format!("openni/{}", b.name()),
            &fit,
            [-0.07649, 0.68821, 0.72147, -0.71188],
            196_375,
        );
        let fit = soil::fit_plane(&b, PlaneMethod::Ransac, &cfg, &t).unwrap();
        check(
            &format!("table/{}", b.name()),
            &fit,
            [-0.00660, -0.87511, -0.48388, -1.17744],
            20_162,
        );
    }
}

#[test]
fn mhm_finds_the_floor_of_the_openni_frame() {
    let cfg = SoilConfig::default();
    let o = openni();
    for b in backends() {
        let fit = soil::fit_plane(&b, PlaneMethod::Mhm, &cfg, &o).unwrap();
        // The same floor as PCL's RANSAC, to MHM's looser tolerance (its fit is to the group's samples).
        let p = fit.plane.expect("MHM plane");
        let pcl = [0.07649, -0.68821, -0.72147, 0.71188];
        let dot: f64 = (0..3).map(|i| p[i] * pcl[i]).sum();
        assert!(dot > 0.999 && (p[3] - pcl[3]).abs() < 0.01, "{}: {p:?}", b.name());
        assert!(fit.inliers > 180_000, "{}: {} inliers", b.name(), fit.inliers);
    }
    // MHM needs an organised cloud.
    assert!(soil::fit_plane(&Backend::Cpu, PlaneMethod::Mhm, &cfg, &table()).is_err());
}

#[test]
fn degenerate_input_gives_no_plane() {
    let cfg = SoilConfig::default();
    let organised = |f: &dyn Fn(usize, usize) -> Vec4| OrganisedCloud {
        width: 64,
        height: 48,
        points: (0..48)
            .flat_map(|v| (0..64).map(move |u| (u, v)))
            .map(|(u, v)| f(u, v))
            .collect(),
    };
    let clouds = [
        ("all invalid", organised(&|_, _| Vec4::ZERO)),
        (
            "collinear",
            organised(&|u, v| {
                if v == 10 {
                    Vec4::new(u as f32 * 0.01, 0.0, 1.0, 1.0)
                } else {
                    Vec4::ZERO
                }
            }),
        ),
        (
            "two valid points",
            organised(&|u, v| {
                if v == 0 && u < 2 {
                    Vec4::new(u as f32, 0.0, 1.0, 1.0)
                } else {
                    Vec4::ZERO
                }
            }),
        ),
        (
            "no plane (random depths)",
            organised(&|u, v| {
                let h = asparagus_vision::rng::hash3(5, u as u32, v as u32) as f32 / u32::MAX as f32;
                let z = 0.5 + 3.0 * h;
                Vec4::new((u as f32 - 32.0) / 60.0 * z, (v as f32 - 24.0) / 60.0 * z, z, 1.0)
            }),
        ),
    ];
    for b in backends() {
        for (name, c) in &clouds {
            for m in [PlaneMethod::Ransac, PlaneMethod::Mhm] {
                let fit = soil::fit_plane(&b, m, &cfg, c).unwrap();
                assert!(fit.plane.is_none(), "{name}, {m:?} on {}: {fit:?}", b.name());
            }
        }
    }
}
