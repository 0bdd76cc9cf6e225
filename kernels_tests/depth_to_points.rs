//! depth_to_points: GPU (lavapipe in CI) against the CPU twin.
//!
//! Tolerance: bit-identical. Both sides compute z = d * depth_scale and
//! p = ray * z as single correctly-rounded f32 multiplies from the same ray
//! table (Vulkan requires OpFMul to be correctly rounded), so every point,
//! with or without distortion, must have the same bits. The acceptance bound
//! with distortion (1e-6 m) is checked explicitly as well.

use asparagus_vision::calib::{CameraCalibration, Distortion, RayTable};
use asparagus_vision::cloud::{CloudConfig, CropBox};
use asparagus_vision::cpu;
use asparagus_vision::gpu::depth_to_points::DepthToPoints;
use asparagus_vision::layout::DepthToPointsParams;
use glam::Vec4;

use crate::common::{dump, gpu, Rng};

struct Case {
    name: String,
    calib: CameraCalibration,
    cfg: CloudConfig,
    depth: Vec<u16>,
}

fn camera(rng: &mut Rng, w: u32, h: u32, distorted: bool) -> CameraCalibration {
    let f = rng.range(0.5, 1.5) * w.max(h) as f64;
    CameraCalibration {
        name: String::new(),
        width: w,
        height: h,
        fx: f,
        fy: f * rng.range(0.98, 1.02),
        cx: w as f64 / 2.0 + rng.range(-5.0, 5.0),
        cy: h as f64 / 2.0 + rng.range(-5.0, 5.0),
        depth_scale: if rng.below(4) == 0 { 0.000125 } else { 0.001 },
        distortion: if distorted {
            Distortion {
                k1: rng.range(-0.3, 0.3),
                k2: rng.range(-0.2, 0.2),
                k3: rng.range(-0.05, 0.05),
                p1: rng.range(-0.002, 0.002),
                p2: rng.range(-0.002, 0.002),
                ..Default::default()
            }
        } else {
            Distortion::default()
        },
    }
}

/// Depth with holes, out-of-range returns and the full u16 range.
fn depth(rng: &mut Rng, n: usize) -> Vec<u16> {
    (0..n)
        .map(|_| match rng.below(10) {
            0 => 0,
            1 => rng.below(65_536) as u16,
            2 => rng.below(150) as u16,
            _ => rng.range(400.0, 4500.0) as u16,
        })
        .collect()
}

fn cases() -> Vec<Case> {
    let sizes = [
        (512, 424),
        (640, 480),
        (513, 7),
        (1, 1),
        (7, 513),
        (255, 1),
        (257, 3),
        (300, 301),
        (33, 17),
        (2, 1),
        (1, 3),
        (100, 100),
    ];
    let mut out = Vec::new();
    let mut rng = Rng::new(2026);
    for i in 0..24 {
        let (w, h) = sizes[i % sizes.len()];
        let distorted = i % 3 != 0;
        let calib = camera(&mut rng, w, h, distorted);
        let crop = (i % 4 == 1)
            .then(|| CropBox::from_mount(0.95, 45.0, [-1.0, -0.3, -0.05], [rng.range(0.5, 3.0) as f32, 0.3, 0.4]));
        let cfg = CloudConfig {
            z_min: rng.range(0.0, 0.6) as f32,
            z_max: rng.range(2.0, 9.0) as f32,
            crop,
        };
        let depth = depth(&mut rng, (w * h) as usize);
        out.push(Case {
            name: format!(
                "seeded_{i}_{w}x{h}{}{}",
                if distorted { "_dist" } else { "" },
                if i % 4 == 1 { "_crop" } else { "" }
            ),
            calib,
            cfg,
            depth,
        });
    }
    // Edge cases: all zero, all beyond range (all invalid).
    for (name, fill) in [("all_zero_512x424", 0u16), ("all_invalid_640x480", 60_000u16)] {
        let (w, h) = if name.contains("512") { (512, 424) } else { (640, 480) };
        out.push(Case {
            name: name.into(),
            calib: camera(&mut rng, w, h, true),
            cfg: CloudConfig::default(),
            depth: vec![fill; (w * h) as usize],
        });
    }
    out
}

fn cpu_points(p: &DepthToPointsParams, depth: &[u16], rays: &RayTable) -> Vec<Vec4> {
    let mut out = vec![Vec4::splat(f32::NAN); depth.len()];
    cpu::depth_to_points::depth_to_points(p, depth, &rays.rays, &mut out).unwrap();
    out
}

#[test]
fn gpu_matches_cpu_bit_for_bit() {
    let ctx = gpu();
    let kernel = DepthToPoints::new(ctx).unwrap();
    let cases = cases();
    assert!(cases.len() >= 20);
    let mut checked_big = false;
    for c in &cases {
        let rays = c.calib.ray_table();
        let params = c.cfg.params(&rays);
        let bufs = kernel.buffers(ctx, c.calib.width, c.calib.height).unwrap();
        bufs.write_rays(ctx, &rays).unwrap();
        let g = kernel.run(ctx, &bufs, &params, &c.depth).unwrap();
        let cp = cpu_points(&params, &c.depth, &rays);
        let mut first_bad = None;
        let mut max_err = 0f32;
        for (i, (a, b)) in g.iter().zip(&cp).enumerate() {
            max_err = max_err.max((*a - *b).abs().max_element());
            if a.to_array().map(f32::to_bits) != b.to_array().map(f32::to_bits) && first_bad.is_none() {
                first_bad = Some(i);
            }
        }
        if let Some(i) = first_bad {
            let dir = dump(&c.name, bytemuck::cast_slice(&g), bytemuck::cast_slice(&cp));
            panic!(
                "{}: GPU and CPU differ first at pixel {i}: gpu {:?} cpu {:?} (depth {}); max |diff| {max_err} m; outputs in {}",
                c.name,
                g[i],
                cp[i],
                c.depth[i],
                dir.display()
            );
        }
        assert!(max_err <= 1e-6, "{}: {max_err}", c.name);
        let valid = cp.iter().filter(|p| p.w > 0.0).count();
        if c.name.starts_with("all_") {
            assert_eq!(valid, 0, "{}", c.name);
        } else if c.depth.len() > 1000 {
            assert!(valid > 0, "{}: a seeded frame must have valid points", c.name);
        }
        checked_big |= c.depth.len() > 65_535;
    }
    assert!(checked_big, "at least one frame has more than 65,535 pixels");
}

#[test]
fn cpu_twin_follows_eq_3_1_and_the_valid_range() {
    let calib = CameraCalibration {
        name: String::new(),
        width: 4,
        height: 2,
        fx: 2.0,
        fy: 4.0,
        cx: 1.0,
        cy: 0.5,
        depth_scale: 0.001,
        distortion: Distortion::default(),
    };
    let rays = calib.ray_table();
    let cfg = CloudConfig {
        z_min: 0.5,
        z_max: 2.0,
        crop: None,
    };
    let p = cfg.params(&rays);
    let depth = [1000, 0, 499, 2000, 2001, 1500, 1000, 65535];
    let pts = cpu_points(&p, &depth, &rays);
    // (u, v) = (0, 0), z = 1: x = (0 - 1) * 1 / 2, y = (0 - 0.5) * 1 / 4.
    assert_eq!(pts[0], Vec4::new(-0.5, -0.125, 1.0, 1.0));
    assert_eq!(pts[1], Vec4::ZERO, "no return");
    assert_eq!(pts[2], Vec4::ZERO, "nearer than z_min");
    assert_eq!(pts[3].w, 1.0, "z_max is inclusive");
    assert_eq!(pts[4], Vec4::ZERO, "beyond z_max");
    // (u, v) = (1, 1), z = 1.5
    let z = 1500f32 * 0.001f32;
    assert_eq!(pts[5], Vec4::new(0.0, (0.5f64 / 4.0) as f32 * z, z, 1.0));
    assert!((z - 1.5).abs() < 1e-6);
    assert_eq!(pts[7], Vec4::ZERO);
}

#[test]
fn crop_box_keeps_only_points_inside_the_bed_box() {
    // Camera 0.95 m over a flat bed at 45°; points on the soil have bed z = 0.
    let calib = asparagus_vision::bench::synthetic_camera(64, 48);
    let rays = calib.ray_table();
    let crop = CropBox::from_mount(0.95, 45.0, [-10.0, -10.0, 0.02], [10.0, 10.0, 1.0]);
    let cfg = CloudConfig {
        z_min: 0.1,
        z_max: 8.0,
        crop: Some(crop.clone()),
    };
    let p = cfg.params(&rays);
    // Render the soil plane exactly: range along each ray to bed z = 0.
    let r = crop.bed_from_camera[2];
    let soil: Vec<u16> = rays
        .rays
        .iter()
        .map(|ray| {
            let denom = r[0] * ray.x + r[1] * ray.y + r[2];
            let z = -r[3] / denom;
            if denom < 0.0 && z < 60.0 {
                (z * 1000.0).round() as u16
            } else {
                0
            }
        })
        .collect();
    // 5 cm nearer along each ray lifts points off the soil (bed z > 2 cm for most).
    let lifted: Vec<u16> = soil.iter().map(|&d| if d > 300 { d - 150 } else { 0 }).collect();
    let on_soil = cpu_points(&p, &soil, &rays).iter().filter(|q| q.w > 0.0).count();
    let above = cpu_points(&p, &lifted, &rays).iter().filter(|q| q.w > 0.0).count();
    assert_eq!(on_soil, 0, "soil points lie below the box's 2 cm floor");
    assert!(above > 64 * 48 / 4, "{above} lifted points kept");

    let ctx = gpu();
    let kernel = DepthToPoints::new(ctx).unwrap();
    let bufs = kernel.buffers(ctx, 64, 48).unwrap();
    bufs.write_rays(ctx, &rays).unwrap();
    assert_eq!(
        kernel.run(ctx, &bufs, &p, &lifted).unwrap(),
        cpu_points(&p, &lifted, &rays)
    );
}

#[test]
fn mismatched_sizes_are_errors_not_panics() {
    let ctx = gpu();
    let kernel = DepthToPoints::new(ctx).unwrap();
    let calib = asparagus_vision::bench::synthetic_camera(8, 8);
    let rays = calib.ray_table();
    let p = CloudConfig::default().params(&rays);
    let bufs = kernel.buffers(ctx, 8, 8).unwrap();
    assert!(kernel.run(ctx, &bufs, &p, &[0u16; 63]).is_err());
    let other = asparagus_vision::bench::synthetic_camera(4, 4).ray_table();
    assert!(bufs.write_rays(ctx, &other).is_err());
    assert!(kernel.buffers(ctx, 0, 8).is_err());
    let mut out = vec![Vec4::ZERO; 10];
    assert!(cpu::depth_to_points::depth_to_points(&p, &[0u16; 64], &rays.rays, &mut out).is_err());
}
