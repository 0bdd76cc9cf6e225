//! The RGB → depth homography H_p (thesis section 4.5.1, eqs. 4.7-4.9):
//! estimated from corresponding points by the normalised DLT (Hartley
//! normalisation, h33 = 1, least squares) and then Levenberg-Marquardt on
//! the reprojection error of eq. 4.9, Σ (u − (h11 û + h12 v̂ + h13)/(h31 û +
//! h32 v̂ + h33))² + (v − …)². `calibrate homography` reads the pairs from a
//! CSV file and writes the result as TOML.

use glam::{DMat3, DVec3};

use crate::error::{Error, Result};

/// A row-major 3x3 homography.
pub type H = [[f64; 3]; 3];

/// A correspondence: (û, v̂) in the source image, (u, v) in the target image.
pub type Pair = ((f64, f64), (f64, f64));

/// Map a point through `h`; `None` at the line at infinity.
pub fn apply(h: &H, p: (f64, f64)) -> Option<(f64, f64)> {
    let w = h[2][0] * p.0 + h[2][1] * p.1 + h[2][2];
    if !(w.abs() > 1e-12) {
        return None;
    }
    Some((
        (h[0][0] * p.0 + h[0][1] * p.1 + h[0][2]) / w,
        (h[1][0] * p.0 + h[1][1] * p.1 + h[1][2]) / w,
    ))
}

fn to_mat(h: &H) -> DMat3 {
    DMat3::from_cols_array_2d(h).transpose()
}

fn from_mat(m: DMat3) -> H {
    m.transpose().to_cols_array_2d()
}

/// The inverse homography, scaled to h33 = 1 where possible; an error when
/// `h` is singular or so ill-conditioned that its inverse is meaningless
/// (Frobenius condition number ‖H‖ ‖H⁻¹‖ above 1e12).
pub fn invert(h: &H) -> Result<H> {
    let m = to_mat(h);
    let fro = |m: &DMat3| m.to_cols_array().iter().map(|x| x * x).sum::<f64>().sqrt();
    let bad = |why: String| {
        Error::Config(format!(
            "homography is singular or near-singular ({why}); it cannot map depth pixels back to RGB"
        ))
    };
    if !h.iter().flatten().all(|x| x.is_finite()) {
        return Err(bad("not finite".into()));
    }
    let det = m.determinant();
    if det == 0.0 {
        return Err(bad("det 0".into()));
    }
    let inv = m.inverse();
    let cond = fro(&m) * fro(&inv);
    if !(cond.is_finite() && cond < 1e12) {
        return Err(bad(format!("condition number {cond:.3e}")));
    }
    let s = if inv.z_axis.z.abs() > 1e-12 {
        1.0 / inv.z_axis.z
    } else {
        1.0
    };
    Ok(from_mat(inv * s))
}

/// Root-mean-square reprojection error, pixels: the square root of eq. 4.9's
/// sum over the points divided by their number (a per-point Euclidean
/// distance, as OpenCV reports it).
pub fn rmse(h: &H, pairs: &[Pair]) -> f64 {
    let s: f64 = pairs
        .iter()
        .map(|&(a, b)| match apply(h, a) {
            Some(p) => (p.0 - b.0).powi(2) + (p.1 - b.1).powi(2),
            None => f64::INFINITY,
        })
        .sum();
    (s / pairs.len().max(1) as f64).sqrt()
}

/// Least-squares homography (h33 = 1) from point pairs (from, to), solved by
/// normal equations on Hartley-normalised coordinates. `None` when degenerate.
pub fn fit_normalised(pairs: &[Pair]) -> Option<[[f64; 3]; 3]> {
    if pairs.len() < 4 {
        return None;
    }
    let norm = |pts: &mut dyn Iterator<Item = (f64, f64)>| {
        let v: Vec<(f64, f64)> = pts.collect();
        let n = v.len() as f64;
        let (mx, my) = (
            v.iter().map(|p| p.0).sum::<f64>() / n,
            v.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let md = v
            .iter()
            .map(|p| ((p.0 - mx).powi(2) + (p.1 - my).powi(2)).sqrt())
            .sum::<f64>()
            / n;
        let s = if md > 0.0 { std::f64::consts::SQRT_2 / md } else { 1.0 };
        DMat3::from_cols(
            DVec3::new(s, 0.0, 0.0),
            DVec3::new(0.0, s, 0.0),
            DVec3::new(-s * mx, -s * my, 1.0),
        )
    };
    let ta = norm(&mut pairs.iter().map(|p| p.0));
    let tb = norm(&mut pairs.iter().map(|p| p.1));
    let mut ata = [[0f64; 8]; 8];
    let mut atb = [0f64; 8];
    for &((x, y), (u, v)) in pairs {
        let a = ta * DVec3::new(x, y, 1.0);
        let b = tb * DVec3::new(u, v, 1.0);
        let rows = [
            ([a.x, a.y, 1.0, 0.0, 0.0, 0.0, -b.x * a.x, -b.x * a.y], b.x),
            ([0.0, 0.0, 0.0, a.x, a.y, 1.0, -b.y * a.x, -b.y * a.y], b.y),
        ];
        for (r, rhs) in rows {
            for i in 0..8 {
                atb[i] += r[i] * rhs;
                for j in 0..8 {
                    ata[i][j] += r[i] * r[j];
                }
            }
        }
    }
    let h = solve8(ata, atb, 1e-12)?;
    let hn = DMat3::from_cols(
        DVec3::new(h[0], h[3], h[6]),
        DVec3::new(h[1], h[4], h[7]),
        DVec3::new(h[2], h[5], 1.0),
    );
    let m = tb.inverse() * hn * ta;
    let m = m * (1.0 / m.z_axis.z);
    Some([
        [m.x_axis.x, m.y_axis.x, m.z_axis.x],
        [m.x_axis.y, m.y_axis.y, m.z_axis.y],
        [m.x_axis.z, m.y_axis.z, m.z_axis.z],
    ])
}

/// The normalised DLT alone.
pub fn dlt(pairs: &[Pair]) -> Result<H> {
    if pairs.len() < 4 {
        return Err(Error::Config(format!(
            "a homography needs at least 4 point pairs, got {}",
            pairs.len()
        )));
    }
    if pairs
        .iter()
        .any(|&((a, b), (c, d))| ![a, b, c, d].iter().all(|x| x.is_finite()))
    {
        return Err(Error::Config("homography: a point is not finite".into()));
    }
    fit_normalised(pairs)
        .ok_or_else(|| Error::Config("homography: the points are degenerate (collinear or repeated)".into()))
}

/// DLT then Levenberg-Marquardt on eq. 4.9 (8 parameters, h33 = 1).
pub fn fit(pairs: &[Pair]) -> Result<H> {
    let h0 = dlt(pairs)?;
    let mut p: [f64; 8] = [
        h0[0][0], h0[0][1], h0[0][2], h0[1][0], h0[1][1], h0[1][2], h0[2][0], h0[2][1],
    ];
    let hm = |p: &[f64; 8]| -> H { [[p[0], p[1], p[2]], [p[3], p[4], p[5]], [p[6], p[7], 1.0]] };
    let cost = |p: &[f64; 8]| rmse(&hm(p), pairs).powi(2) * pairs.len() as f64;
    let mut lambda = 1e-3;
    let mut c = cost(&p);
    for _ in 0..100 {
        // Analytic Jacobian of the residuals r = (u' − u, v' − v).
        let mut jtj = [[0.0f64; 8]; 8];
        let mut jtr = [0.0f64; 8];
        for &((x, y), (u, v)) in pairs {
            let w = p[6] * x + p[7] * y + 1.0;
            let nu = p[0] * x + p[1] * y + p[2];
            let nv = p[3] * x + p[4] * y + p[5];
            let (pu, pv) = (nu / w, nv / w);
            let ju = [x / w, y / w, 1.0 / w, 0.0, 0.0, 0.0, -pu * x / w, -pu * y / w];
            let jv = [0.0, 0.0, 0.0, x / w, y / w, 1.0 / w, -pv * x / w, -pv * y / w];
            for (j, r) in [(ju, pu - u), (jv, pv - v)] {
                for a in 0..8 {
                    jtr[a] += j[a] * r;
                    for b in 0..8 {
                        jtj[a][b] += j[a] * j[b];
                    }
                }
            }
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj;
            for (i, row) in a.iter_mut().enumerate() {
                row[i] *= 1.0 + lambda;
            }
            let Some(step) = solve8(a, jtr.map(|x| -x), 1e-300) else {
                break;
            };
            let mut q = p;
            for i in 0..8 {
                q[i] += step[i];
            }
            let cq = cost(&q);
            if cq < c {
                let done = (c - cq) <= 1e-15 * c.max(1e-300);
                p = q;
                c = cq;
                lambda = (lambda * 0.3).max(1e-12);
                improved = !done;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    Ok(hm(&p))
}

/// Gauss-Jordan with partial pivoting on an 8x8 system; `None` when a pivot
/// is at most `eps` or the solution is not finite (also the DLT's solver).
pub(crate) fn solve8(mut a: [[f64; 8]; 8], mut b: [f64; 8], eps: f64) -> Option<[f64; 8]> {
    for c in 0..8 {
        let p = (c..8).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if !(a[p][c].abs() > eps) {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        for r in 0..8 {
            if r != c {
                let f = a[r][c] / a[c][c];
                let pivot = a[c];
                for (x, q) in a[r].iter_mut().zip(pivot).skip(c) {
                    *x -= f * q;
                }
                b[r] -= f * b[c];
            }
        }
    }
    let mut x = [0f64; 8];
    for i in 0..8 {
        x[i] = b[i] / a[i][i];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// A homography as TOML (`[homography] rgb_to_depth = [[…], […], […]]`).
pub fn to_toml(h: &H, pairs: usize, rmse_px: f64) -> String {
    format!(
        "# RGB pixel -> depth pixel homography H_p (thesis eq. 4.7), fitted to {pairs} pairs, reprojection RMSE {rmse_px:.4} px\n[homography]\nrgb_to_depth = {:?}\n",
        h
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> H {
        [[0.78, 0.05, 12.0], [-0.03, 0.82, 25.0], [1.2e-5, -2.0e-5, 1.0]]
    }

    fn grid(n: usize) -> Vec<(f64, f64)> {
        (0..n)
            .map(|k| {
                (
                    20.0 + 540.0 * ((k * 7) % n) as f64 / n as f64,
                    15.0 + 330.0 * k as f64 / n as f64,
                )
            })
            .collect()
    }

    #[test]
    fn exact_pairs_reproject_to_a_micro_pixel() {
        let h = truth();
        let pairs: Vec<Pair> = grid(36).into_iter().map(|a| (a, apply(&h, a).unwrap())).collect();
        let f = fit(&pairs).unwrap();
        assert!(rmse(&f, &pairs) <= 1e-6, "{}", rmse(&f, &pairs));
    }

    /// Pixel noise of RMS magnitude σ (σ/√2 per coordinate, the measure the
    /// RMSE uses) on 40 target points: the fit's RMSE stays within 1.2 σ
    /// (its expectation is σ √((n − 4) / n), the 8 parameters absorbing part).
    #[test]
    fn noisy_pairs_stay_within_1_2_sigma() {
        let h = truth();
        let sigma = 0.5;
        // Deterministic Gaussian noise (Box-Muller on a counter hash).
        for seed in 1..=10u64 {
            let g = |k: u64| crate::sim::tof::gaussian(seed, k) * sigma / std::f64::consts::SQRT_2;
            let pairs: Vec<Pair> = grid(40)
                .into_iter()
                .enumerate()
                .map(|(i, a)| {
                    let b = apply(&h, a).unwrap();
                    (a, (b.0 + g(2 * i as u64), b.1 + g(2 * i as u64 + 1)))
                })
                .collect();
            let f = fit(&pairs).unwrap();
            let e = rmse(&f, &pairs);
            assert!(e <= 1.2 * sigma, "seed {seed}: RMSE {e} vs σ {sigma}");
            // LM does not do worse than the DLT it starts from.
            assert!(e <= rmse(&dlt(&pairs).unwrap(), &pairs) + 1e-12);
        }
    }

    #[test]
    fn degenerate_inputs_and_singular_matrices_are_errors() {
        assert!(fit(&[((0.0, 0.0), (1.0, 1.0)); 3]).is_err());
        let line: Vec<Pair> = (0..6)
            .map(|k| ((k as f64, 2.0 * k as f64), (k as f64, k as f64)))
            .collect();
        assert!(fit(&line).is_err());
        assert!(invert(&[[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]).is_err());
        assert!(invert(&[[1.0, 0.0, 0.0], [0.0, 1e-15, 0.0], [0.0, 0.0, 1.0]]).is_err());
        let hi = invert(&truth()).unwrap();
        let p = apply(&hi, apply(&truth(), (100.0, 200.0)).unwrap()).unwrap();
        assert!((p.0 - 100.0).abs() < 1e-9 && (p.1 - 200.0).abs() < 1e-9);
    }
}
