//! spear_model: GPU (lavapipe) models against the CPU twin's on the clusters
//! of seeded simulated frames. Tolerance: the same validity (fragments
//! flagged alike) and point counts always; z-height and bottom (a max and a
//! min of the same f32 values) exactly; widths within
//! 1e-6 m; base, top and length within 1e-4 m — square roots and
//! normalisations may differ by ulps on a GPU, and the base's extrapolation
//! along the fitted line magnifies them on short, noisy clusters. The twin is also
//! checked against the f64 reference model: validity and z-height always, and
//! the base within 1 mm for at least 90 % of the clusters (f32 and f64 heights
//! may band a boundary point differently).

use asparagus_vision::cpu;
use asparagus_vision::gpu::spear_model::SpearModel;
use asparagus_vision::layout::SpearOut;
use asparagus_vision::spear::{self, SpearModelConfig};

use crate::common::{clustered, gpu, sim_clouds};

#[test]
fn gpu_spear_models_match_cpu() {
    let ctx = gpu();
    let k = SpearModel::new(ctx).unwrap();
    let (mut models, mut near, mut fragments) = (0, 0, 0);
    for (f, cloud) in sim_clouds(6, 700).iter().enumerate() {
        let Some((plane, rest, clusters, labels)) = clustered(cloud, 20) else {
            continue;
        };
        let mcfg = SpearModelConfig::default();
        let params = mcfg.params(plane, rest.len(), clusters.len());
        let g = k.models(ctx, &params, &rest, &labels).unwrap();
        let mut c = vec![SpearOut::default(); clusters.len()];
        cpu::spear_model::spear_model(&params, &rest, &labels, &mut c);
        for (i, (a, b)) in g.iter().zip(&c).enumerate() {
            assert_eq!((a.valid, a.n_points), (b.valid, b.n_points), "frame {f} cluster {i}");
            assert_eq!((a.z_height, a.bottom), (b.z_height, b.bottom), "frame {f} cluster {i}");
            let close = |x: &[f32], y: &[f32], t: f32| x.iter().zip(y).all(|(p, q)| (p - q).abs() <= t);
            assert!(
                close(&a.base, &b.base, 1e-4) && close(&a.top, &b.top, 1e-4),
                "frame {f} cluster {i}: {a:?} vs {b:?}"
            );
            assert!(
                (a.length - b.length).abs() <= 1e-4 && close(&a.widths, &b.widths, 1e-6),
                "frame {f} cluster {i}: {a:?} vs {b:?}"
            );
            // The f64 reference on the same cluster.
            let r = spear::spear_model_with(&mcfg, plane, &rest, &clusters[i], i, &mut Default::default());
            assert_eq!(
                r.map(|m| 1 + mcfg.is_fragment(&m) as u32).unwrap_or(0),
                b.valid,
                "frame {f} cluster {i}: reference {r:?} vs twin {b:?}"
            );
            fragments += (b.valid == 2) as usize;
            if let Some(r) = r {
                assert!((r.z_height - b.z_height as f64).abs() < 1e-5, "frame {f} cluster {i}");
                assert!((r.bottom - b.bottom as f64).abs() < 1e-5, "frame {f} cluster {i}");
                let d = (0..3)
                    .map(|k| (r.base[k] - b.base[k] as f64).powi(2))
                    .sum::<f64>()
                    .sqrt();
                // f32 and f64 heights can put a point on either side of a band
                // boundary, which moves a small cluster's centroids: count, don't fail.
                near += (d < 1e-3) as usize;
                models += 1;
            }
        }
    }
    assert!(models > 20, "{models} models compared");
    assert!(fragments > 0, "no fragment among the clusters: the flag is untested");
    assert!(
        near * 10 >= models * 9,
        "only {near} of {models} twin bases within 1 mm of the f64 reference"
    );
    println!("{near} of {models} twin bases within 1 mm of the f64 reference");
}
