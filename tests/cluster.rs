//! Clustering on real data against PCL 1.13's EuclideanClusterExtraction
//! (figures measured on this project's machines; scripts/peers/run
//! reproduces them), on both backends and the kd-tree oracle.

use std::process::Command;

use serde_json::Value;

fn run(args: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_asparagus-vision"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn clusters_equal_pcl_with_the_given_planes() {
    let frame = "data/depth_frames/pcl_openni_2012/frame_20121214T142256.332395_depth.tiff";
    let cases: [(&[&str], &str, u64, &[u64]); 2] = [
        (
            &["--input", "data/pcl_tutorial_scans/table_scene_lms400_downsampled.pcd"],
            "given:-0.00660,-0.87511,-0.48388,-1.17744",
            20_887,
            &[17875, 1386, 312, 262],
        ),
        (
            &["--input", frame, "--calib", "calibration/openni_525.toml"],
            "given:-0.07649,0.68821,0.72147,-0.71188",
            74_954,
            &[20946, 13018, 2486, 512, 431],
        ),
    ];
    for (input, plane, left, sizes) in cases {
        for mode in [&["--backend", "cpu"][..], &["--backend", "gpu"], &["--oracle"]] {
            let mut args = vec!["cluster"];
            args.extend_from_slice(input);
            args.extend_from_slice(&[
                "--remove-plane",
                plane,
                "--threshold",
                "0.01",
                "--tolerance",
                "0.02",
                "--min",
                "100",
                "--max",
                "25000",
                "--json",
            ]);
            args.extend_from_slice(mode);
            let v = run(&args);
            assert_eq!(v["points_after_plane"], left, "{args:?}");
            let got: Vec<u64> = v["clusters"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_u64().unwrap())
                .collect();
            assert_eq!(got, sizes, "{args:?}");
        }
    }
}
