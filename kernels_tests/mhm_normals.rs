//! mhm_normals: GPU normals against the CPU twin's on seeded simulated
//! frames and edge cases. Tolerance: the same validity and sample points
//! always; normals bit-identical, or within 1e-5 relative where a GPU fuses
//! a multiply-add.

use asparagus_vision::cpu;
use asparagus_vision::soil::gpu::SoilKernels;
use asparagus_vision::soil::{self, MhmConfig};

use crate::common::{gpu, sim_clouds};

#[test]
fn gpu_mhm_matches_cpu_on_seeded_frames() {
    let ctx = gpu();
    let k = SoilKernels::new(ctx).unwrap();
    let cfg = MhmConfig::default();
    let mut inexact = 0;
    for (f, cloud) in sim_clouds(20, 300).iter().enumerate() {
        let (g, (gn, gs, gc)) = k.mhm(ctx, &cfg, cloud.width, cloud.height, &cloud.points).unwrap();
        let params = soil::mhm_params(&cfg, cloud.width, cloud.height);
        let ns = params.n_samples() as usize;
        let (mut cn, mut cs) = (vec![glam::Vec4::ZERO; ns], vec![glam::Vec4::ZERO; ns]);
        cpu::mhm_normals::mhm_normals(&params, &cloud.points, &mut cn, &mut cs);
        assert_eq!(gs, cs, "frame {f}: samples");
        for (i, (a, b)) in gn.iter().zip(&cn).enumerate() {
            assert_eq!(a.w, b.w, "frame {f} sample {i}: validity");
            if a != b {
                let rel = (*a - *b).length() / b.length();
                assert!(rel < 1e-5, "frame {f} sample {i}: {a} vs {b}");
                inexact += 1;
            }
        }
        // Group counts on the GPU's normals: exactly the CPU twin's.
        let mut cc = vec![0u32; ns];
        cpu::mhm_group::mhm_group(&params, &gn, &gs, &mut cc);
        assert_eq!(gc, cc, "frame {f}: group counts");
        let c = soil::mhm_cpu(&cfg, cloud.width, cloud.height, &cloud.points).unwrap();
        assert_eq!(g.group, c.group, "frame {f}: l_max");
        assert_eq!(g.group_size, c.group_size, "frame {f}: l_max size");
        match (g.plane, c.plane) {
            (Some(a), Some(b)) => (0..4).for_each(|i| assert!((a[i] - b[i]).abs() < 1e-5, "frame {f}: {a:?} vs {b:?}")),
            (a, b) => assert_eq!(a.is_some(), b.is_some(), "frame {f}"),
        }
    }
    println!("normals differing in the last bits: {inexact}");
}
