//! The simulator, measured: determinism, analytic accuracy, the ToF noise and
//! flying-pixel models, and the consistency of its ground truth.

use asparagus_vision::sim::{
    self,
    scene::{BedShape, BedSpec, Material, ObjectClass, SceneBuilder, Shape},
    tof::FLYING_BIT,
    truth, Profile, Simulator, TofConfig,
};
use glam::DVec3;

fn flat_bed() -> BedSpec {
    BedSpec {
        shape: BedShape::Flat,
        roughness: 0.0,
        bumps_per_m2: 0.0,
        bump_height: 0.0,
        bump_radius: (0.1, 0.1),
    }
}

fn flat_scene_sim(tilt: f64, height: f64, tof: TofConfig, add: impl FnOnce(&mut SceneBuilder)) -> Simulator {
    let mut p = Profile::parse("field-nz").unwrap();
    p.tilt_deg = tilt;
    p.camera_height = height;
    let bed = flat_bed().build(1, -2.0, 8.0, 3.0, 0.01);
    let mut b = SceneBuilder::new(bed, flat_bed(), Material::Soil);
    add(&mut b);
    Simulator::from_scene(p, tof, 3, b.scene, sim::kinect_v2(), sim::rgb_camera())
}

fn files(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn same_seed_same_bytes_whatever_the_thread_count() {
    let render = |threads: usize, seed: u64| {
        let dir = tempfile::tempdir().unwrap();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let s = Simulator::new(Profile::parse("field-nz").unwrap(), TofConfig::default(), seed, 3).unwrap();
            for k in [0, 2] {
                truth::write_frame(dir.path(), &s.frame(k)).unwrap();
            }
        });
        files(dir.path())
    };
    let a = render(2, 11);
    assert_eq!(a.len(), 12, "six files per frame");
    assert_eq!(a, render(2, 11), "same seed, same bytes");
    assert_eq!(a, render(1, 11), "thread count does not change the output");
    assert_ne!(a, render(2, 12), "another seed, another scene");
}

#[test]
fn a_plane_renders_at_the_analytic_ray_plane_depth() {
    for (tilt, height) in [(45.0, 0.95), (70.0, 1.2)] {
        let s = flat_scene_sim(tilt, height, TofConfig::off(), |_| {});
        let f = s.frame(0);
        let cam = s.depth_camera(0);
        let mut n = 0;
        for (i, &z) in f.clean_z.iter().enumerate() {
            let Some(ray) = cam.ray(i) else { continue };
            let d = cam.world_from_cam * ray;
            let t = -cam.position.z / d.z;
            if d.z >= 0.0 || t > 8.0 {
                continue;
            }
            assert!((z as f64 - t).abs() < 1e-4, "pixel {i}: rendered {z}, analytic {t}");
            let mm = f.depth.data[i] as f64 / 1000.0;
            assert!(
                (mm - t).abs() <= 0.0005 + 1e-6,
                "pixel {i}: quantised {mm}, analytic {t}"
            );
            n += 1;
        }
        assert!(n > 100_000, "{n} soil pixels checked");
    }
}

#[test]
fn a_vertical_cylinder_renders_at_the_analytic_ray_cylinder_depth() {
    let (c, r) = (DVec3::new(0.95, 0.01, 0.0), 0.02);
    let mut label = 0;
    let top = 0.3;
    let s = flat_scene_sim(45.0, 0.95, TofConfig::off(), |b| {
        label = b.dowel(c.x, c.y, top, 2.0 * r);
    });
    let f = s.frame(0);
    let cam = s.depth_camera(0);
    let (mut n, mut caps) = (0, 0);
    for (i, &l) in f.depth_labels.iter().enumerate() {
        if l != label {
            continue;
        }
        let d = cam.world_from_cam * cam.ray(i).unwrap();
        let o = cam.position;
        // (o + t d - c)_xy^2 = r^2, nearest root.
        let (wx, wy) = (o.x - c.x, o.y - c.y);
        let qa = d.x * d.x + d.y * d.y;
        let qb = 2.0 * (wx * d.x + wy * d.y);
        let qc = wx * wx + wy * wy - r * r;
        let mut t = (-qb - (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
        if o.z + t * d.z > top {
            // Above the side: the ray meets the flat top.
            t = (top - o.z) / d.z;
            let p = o + d * t;
            assert!((p.x - c.x).powi(2) + (p.y - c.y).powi(2) <= r * r + 1e-12);
            caps += 1;
        }
        assert!(
            (f.clean_z[i] as f64 - t).abs() < 1e-4,
            "pixel {i}: rendered {}, analytic {t}",
            f.clean_z[i]
        );
        n += 1;
    }
    assert!(n > 200 && caps > 20, "{n} cylinder pixels checked, {caps} on the top");
}

#[test]
fn range_noise_matches_the_configured_model_at_1_and_1_5_m() {
    let tof = TofConfig {
        noise: true,
        ..TofConfig::off()
    };
    for height in [1.0, 1.5] {
        // Straight down over a flat bed: the central patch sees the soil at `height`.
        let s = flat_scene_sim(90.0, height, tof.clone(), |_| {});
        let cam = s.depth_camera(0);
        let (w, h) = (512usize, 424usize);
        let mut sum2 = 0.0;
        let mut expected2 = 0.0;
        let mut n = 0.0;
        for k in 0..4 {
            let f = s.frame(k);
            for v in h / 2 - 40..h / 2 + 40 {
                for u in w / 2 - 40..w / 2 + 40 {
                    let i = v * w + u;
                    let len = cam.ray(i).unwrap().length();
                    let (clean, meas) = (f.clean_z[i] as f64 * len, f.depth.data[i] as f64 / 1000.0 * len);
                    sum2 += (meas - clean).powi(2);
                    // Incidence: ray against the soil normal (straight down: cos = 1 / len).
                    expected2 += tof.sigma(clean, 1.0 / len).powi(2);
                    n += 1.0;
                }
            }
        }
        let (measured, expected) = ((sum2 / n).sqrt(), (expected2 / n).sqrt());
        let err = (measured / expected - 1.0).abs();
        println!(
            "height {height} m: measured sigma {measured:.5} m, model {expected:.5} m ({:.1} %)",
            err * 100.0
        );
        assert!(err < 0.10, "at {height} m: measured {measured}, model {expected}");
    }
}

#[test]
fn flying_pixels_along_spear_edges_occur_at_the_configured_rate() {
    let tof = TofConfig::default();
    let s = Simulator::new(Profile::parse("field-nz").unwrap(), tof.clone(), 21, 40).unwrap();
    let (mut edges, mut flying) = (0usize, 0usize);
    for k in (0..40).step_by(8) {
        let f = s.frame(k);
        for v in 0..424 {
            for u in 0..512 {
                let i = v * 512 + u;
                let l = f.depth_labels[i];
                let obj = (l & !FLYING_BIT) as usize;
                let is_spear = obj >= 2 && s.scene.objects[obj - 2].class == ObjectClass::Spear;
                if l == 0 || !is_spear {
                    continue; // no return (dropped) or not a spear
                }
                let (jump, _) = sim::tof::discontinuity(&f.clean_z, 512, 424, u, v);
                if jump > tof.flying_jump {
                    edges += 1;
                    flying += (l & FLYING_BIT != 0) as usize;
                }
            }
        }
    }
    let rate = flying as f64 / edges as f64;
    println!(
        "spear edge pixels {edges}, flying {flying}: rate {rate:.3} (configured {})",
        tof.flying_rate
    );
    assert!(edges > 1000, "{edges} spear edge pixels");
    assert!((rate / tof.flying_rate - 1.0).abs() < 0.10, "rate {rate}");
}

#[test]
fn pixels_labelled_spear_k_lie_on_spear_k() {
    let tof = TofConfig::default();
    let s = Simulator::new(Profile::parse("field-nz").unwrap(), tof.clone(), 5, 30).unwrap();
    let (mut total, mut ok) = (0usize, 0usize);
    for k in [0, 15, 29] {
        let f = s.frame(k);
        let cam = s.depth_camera(k);
        for (i, &l) in f.depth_labels.iter().enumerate() {
            let obj = l as usize;
            if l & FLYING_BIT != 0 || obj < 2 || s.scene.objects[obj - 2].class != ObjectClass::Spear {
                continue;
            }
            let ray = cam.ray(i).unwrap();
            let z = f.depth.data[i] as f64 / 1000.0;
            let p = cam.to_world(ray * z);
            let sigma = tof.sigma(z * ray.length(), 1.0);
            // Distance to the nearest cone axis of object `l`, against that cone's radius there.
            let inside = s
                .scene
                .primitives
                .iter()
                .filter(|q| q.label == l)
                .any(|q| match q.shape {
                    Shape::Cone(c) => {
                        let (dist, radius) = c.axis_distance(p);
                        dist <= radius + 3.0 * sigma + 0.0005
                    }
                    Shape::Sphere(_) | Shape::Disc(_) => false,
                });
            total += 1;
            ok += inside as usize;
        }
    }
    let frac = ok as f64 / total as f64;
    println!(
        "{ok} of {total} spear pixels within radius + 3 sigma of their spear's axis ({:.2} %)",
        frac * 100.0
    );
    assert!(total > 1000 && frac >= 0.99, "{ok}/{total}");
}

#[test]
fn ground_truth_is_complete() {
    let s = Simulator::new(Profile::parse("field-nz").unwrap(), TofConfig::default(), 2, 10).unwrap();
    let f = s.frame(9);
    let t = &f.truth;
    assert!(!t.spears.is_empty());
    assert!((t.robot_x - 9.0 * 0.3 / 30.0).abs() < 1e-12);
    assert_eq!(t.encoder_counts, (0.09f64 * s.profile.counts_per_metre).round() as i64);
    // The soil plane's normal points at the camera: the camera origin is on its positive side.
    assert!(t.soil_plane_camera[3] > 0.9);
    for sp in &t.spears {
        assert!(sp.base_camera[2] > 0.0 && sp.diameter >= 0.008 && sp.diameter <= 0.025);
        assert_eq!(sp.eligible, !sp.malformed && !sp.fallen && sp.z_height >= 0.23);
    }
    let xml = truth::voc_xml("x.png", 576, 360, t);
    assert!(xml.matches("<object>").count() >= 1 && xml.contains("<name>aspa</name>"));
}

#[test]
fn field_rows_have_the_thesis_density_and_eligibility() {
    let p = Profile::parse("field-nz").unwrap();
    let s = Simulator::new(p.clone(), TofConfig::off(), 9, 1).unwrap();
    let per_m = s.scene.spears.len() as f64 / p.length;
    let pairs = s.scene.spears.iter().filter(|x| x.flags.pair).count();
    let hidden = s.scene.spears.iter().filter(|x| x.flags.hidden).count();
    assert!(pairs > 10 && hidden > 5, "{pairs} paired, {hidden} hidden");
    let eligible = s.scene.spears.iter().filter(|x| x.eligible).count() as f64 / s.scene.spears.len() as f64;
    println!(
        "{per_m:.2} spears/m ({pairs} paired, {hidden} hidden), {:.1} % eligible",
        eligible * 100.0
    );
    assert!((per_m - 12.7).abs() < 0.05);
    // Table 5.4: 223 eligible of 761 spears (see src/sim/profile.rs).
    assert!((eligible - 0.293).abs() < 0.05, "{eligible}");
}

/// The thesis cleared a zone before each test section: no spear stands
/// there, and the rest of the row keeps its density.
#[test]
fn a_cleared_zone_holds_no_spears() {
    let p = Profile::parse("field-nz:clear_from=5,clear_to=7").unwrap();
    let s = Simulator::new(p.clone(), TofConfig::off(), 9, 1).unwrap();
    let inside = s.scene.spears.iter().filter(|x| (5.0..7.0).contains(&x.base.x)).count();
    // Pair partners and hidden spears stand a few cm from their primary.
    assert!(inside <= 2, "{inside} spears in the cleared zone");
    let per_m = s.scene.spears.len() as f64 / (p.length - 2.0);
    assert!((per_m - 12.7).abs() < 0.3, "{per_m} spears/m outside the zone");
    let plain = Simulator::new(Profile::parse("field-nz").unwrap(), TofConfig::off(), 9, 1).unwrap();
    let before = plain
        .scene
        .spears
        .iter()
        .filter(|x| (5.0..7.0).contains(&x.base.x))
        .count();
    assert!(before > 15, "{before} spears there without the zone");
}

#[test]
fn bad_profiles_are_errors() {
    for bad in [
        "field-xx",
        "lab-sandbox:cl=9",
        "dowel-grid:pos=45",
        "field-nz:speed=fast",
        "field-nz:foo=1",
        "field-nz:sensor=quiet",
    ] {
        assert!(Profile::parse(bad).is_err(), "{bad}");
    }
    assert_eq!(Profile::parse("lab-sandbox:theta=55,cl=6").unwrap().clutter, 6);
}

#[test]
fn optional_effects_do_what_they_say() {
    let base = Simulator::new(Profile::parse("field-nz").unwrap(), TofConfig::off(), 4, 1).unwrap();
    let clean = base.frame(0);
    // Multipath: soil next to objects reads farther by the configured bias.
    let mp = TofConfig {
        multipath_bias: 0.02,
        ..TofConfig::off()
    };
    let s = Simulator::new(Profile::parse("field-nz").unwrap(), mp, 4, 1).unwrap();
    let f = s.frame(0);
    let biased = f
        .measured_z
        .iter()
        .zip(&clean.measured_z)
        .filter(|(a, b)| (**a - **b - 0.02).abs() < 1e-6)
        .count();
    assert!(biased > 50, "{biased} soil pixels carry the bias");
    // Sunlight: more noise and more dropouts.
    let noisy = |sun: f64| {
        let t = TofConfig {
            sunlight: sun,
            ..TofConfig::default()
        };
        let f = Simulator::new(Profile::parse("field-nz").unwrap(), t, 4, 1)
            .unwrap()
            .frame(0);
        let err: f64 = f
            .measured_z
            .iter()
            .zip(&f.clean_z)
            .filter(|(m, _)| **m > 0.0)
            .map(|(m, c)| (*m as f64 - *c as f64).powi(2))
            .sum();
        (err, f.depth.data.iter().filter(|&&d| d == 0).count())
    };
    let ((e0, d0), (e1, d1)) = (noisy(0.0), noisy(1.0));
    assert!(
        e1 > 4.0 * e0 && d1 > d0,
        "sun: error {e0} -> {e1}, dropouts {d0} -> {d1}"
    );
}

#[test]
fn field_profiles_have_the_field_sensor_and_the_lab_its_own() {
    let field = TofConfig::field();
    assert_eq!(Profile::parse("field-nz").unwrap().tof(), field);
    assert_eq!(Profile::parse("field-ca").unwrap().tof(), field);
    assert_eq!(Profile::parse("field-nz:sensor=lab").unwrap().tof(), TofConfig::lab());
    assert_eq!(Profile::parse("dowel-grid").unwrap().tof(), TofConfig::lab());
    assert_eq!(Profile::parse("lab-sandbox:sensor=field").unwrap().tof(), field);
    // The thesis' "approximately 10mm" at the working range, and more than the lab's.
    assert!(field.sigma(1.4, 1.0) >= 0.010, "{}", field.sigma(1.4, 1.0));
    assert!(TofConfig::lab().sigma(1.4, 1.0) < field.sigma(1.4, 1.0));
    assert!(field.fixed_pattern > 0.0 && field.motion_time > 0.0 && field.multipath_bias > 0.0);
    // `default` is the profile's own sensor; `lab` and `field` name one.
    assert_eq!(TofConfig::parse("default", &field).unwrap(), field);
    assert_eq!(TofConfig::parse("lab", &field).unwrap(), TofConfig::lab());
    assert_eq!(
        TofConfig::parse("field:fixed_pattern=0", &TofConfig::lab())
            .unwrap()
            .fixed_pattern,
        0.0
    );
    assert!(TofConfig::parse("quiet", &field).is_err());
}

/// Each pixel's range error in frame k (metres along the ray), from the
/// measured and clean z of `s`'s central 160 x 160 patch.
fn range_errors(s: &Simulator, k: usize) -> Vec<f64> {
    let cam = s.depth_camera(k);
    let f = s.frame(k);
    let mut out = Vec::new();
    for v in 212 - 80..212 + 80 {
        for u in 256 - 80..256 + 80 {
            let i = v * 512 + u;
            let len = cam.ray(i).unwrap().length();
            out.push((f.measured_z[i] as f64 - f.clean_z[i] as f64) * len);
        }
    }
    out
}

#[test]
fn the_fixed_pattern_is_the_same_every_frame_and_has_its_sigma() {
    let tof = TofConfig {
        fixed_pattern: 0.004,
        ..TofConfig::off()
    };
    let s = flat_scene_sim(90.0, 1.2, tof.clone(), |_| {});
    let (a, b) = (range_errors(&s, 0), range_errors(&s, 3));
    let n = a.len() as f64;
    let (mean, sd) = {
        let m = a.iter().sum::<f64>() / n;
        (m, (a.iter().map(|e| (e - m).powi(2)).sum::<f64>() / n).sqrt())
    };
    println!("fixed pattern: mean {mean:.5} m, sigma {sd:.5} m over {n} pixels");
    assert!(
        (sd / 0.004 - 1.0).abs() < 0.05 && mean.abs() < 2e-4,
        "mean {mean}, sigma {sd}"
    );
    // Frame to frame the same offsets (up to f32 rounding of z).
    let most = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert!(most < 1e-5, "frames differ by up to {most} m");
    // Another sensor (another run's seed): another pattern.
    let other = Simulator::from_scene(
        s.profile.clone(),
        tof,
        4,
        s.scene.clone(),
        sim::kinect_v2(),
        sim::rgb_camera(),
    );
    let c = range_errors(&other, 0);
    let same = a.iter().zip(&c).filter(|(x, y)| (*x - *y).abs() < 1e-5).count();
    assert!(same < a.len() / 100, "{same} of {} pixels keep their offset", a.len());
}

#[test]
fn motion_blur_mixes_edges_only_while_the_camera_moves() {
    let tof = TofConfig {
        motion_time: 0.05,
        ..TofConfig::off()
    };
    let mixed = |speed: f64| {
        let s = Simulator::new(
            Profile::parse(&format!("field-nz:speed={speed}")).unwrap(),
            tof.clone(),
            21,
            2,
        )
        .unwrap();
        let f = s.frame(1);
        let (mut flagged, mut moved) = (0, 0);
        for i in 0..f.clean_z.len() {
            if f.depth_labels[i] & FLYING_BIT != 0 {
                flagged += 1;
                moved += ((f.measured_z[i] - f.clean_z[i]).abs() > 1e-4) as usize;
            }
        }
        (flagged, moved)
    };
    assert_eq!(mixed(0.0), (0, 0));
    // 0.7 m/s x 50 ms = 35 mm of travel: spear edges smear over pixels.
    let (flagged, moved) = mixed(0.7);
    println!("motion blur at 0.7 m/s: {flagged} pixels mixed, {moved} of them off their clean depth");
    assert!(
        flagged > 100 && moved as f64 > 0.9 * flagged as f64,
        "{flagged} flagged, {moved} moved"
    );
}
