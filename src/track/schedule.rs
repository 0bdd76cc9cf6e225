//! Target scheduling, thesis sections 4.3.5 and 5.3 (lines ~5640-5720,
//! ~7150-7230): the `thesis` strategy — the qualifying entry with the lowest
//! ID (harvestable, attainable and confirmed), the exclusion zone of
//! eq. 4.6, the RHS-2 down position by Newton-Raphson over five iterations
//! (eqs. 5.1-5.2) and the grab offset d_g + V t_g (eq. 5.3).
//!
//! Positions along the row (x) are in the world frame; the exclusion zone is
//! read in the Base Link frame as the box from the arm's home forward by
//! V_g T_cy d_f, W wide across the row and H high: the spears that pass the
//! arm while it completes one cycle.

use super::register::Register;

/// δ_RHS of eq. 4.6: (V_g T_cy d_f, W, H), metres.
pub fn exclusion_zone(v_g: f64, t_cy: f64, d_f: f64, w: f64, h: f64) -> [f64; 3] {
    [v_g * t_cy * d_f, w, h]
}

/// The thesis strategy: the lowest qualifying ID; then every other entry
/// whose base lies within the exclusion zone ahead of the arm at `arm_x`
/// (world x of the arm's home) loses its attainable flag. Returns the target.
pub fn select_thesis(reg: &mut Register, arm_x: f64, zone: [f64; 3]) -> Option<u64> {
    let target = reg
        .entries
        .iter()
        .filter(|e| e.harvestable && e.attainable && e.confirmed)
        .map(|e| e.id)
        .min()?;
    for e in &mut reg.entries {
        let dx = e.base[0] - arm_x;
        if e.id != target && (0.0..=zone[0]).contains(&dx) && e.base[1].abs() <= zone[1] / 2.0 {
            e.attainable = false;
        }
    }
    Some(target)
}

/// Time for an axis to travel `dist` metres from rest to rest with speed
/// `v` and acceleration `a` (a = ∞: constant speed).
pub fn move_time(dist: f64, v: f64, a: f64) -> f64 {
    let d = dist.abs();
    if !a.is_finite() {
        return d / v;
    }
    if d < v * v / a {
        2.0 * (d / a).sqrt()
    } else {
        d / v + v / a
    }
}

/// The down position X_r of eqs. 5.1-5.2: X_r = X_p − X_d − d_d with X_d the
/// distance the spear travels towards the arm while the end-effector moves
/// from `x_now` to X_r, X_d = T(X_r) V_AHR. With constant speed from x_now = 0
/// this is the thesis' X_d = (X_r / V_RHS) V_AHR; `accel` adds the ramps.
/// Newton-Raphson over `iterations` steps (the thesis: five), numerical
/// derivative, from X_r = X_p − d_d.
pub fn down_position(x_p: f64, d_d: f64, x_now: f64, v_rhs: f64, accel: f64, v_ahr: f64, iterations: usize) -> f64 {
    let f = |x: f64| x - x_p + move_time(x - x_now, v_rhs, accel) * v_ahr + d_d;
    let mut x = x_p - d_d;
    for _ in 0..iterations {
        let h = 1e-7 * (1.0 + x.abs());
        let d = (f(x + h) - f(x - h)) / (2.0 * h);
        if !(d.abs() > 1e-12) {
            break;
        }
        x -= f(x) / d;
    }
    x
}

/// Where the grip command goes (eq. 5.3): d_g + X_g with X_g = V t_g.
pub fn grab_offset(d_g: f64, v: f64, t_g: f64) -> f64 {
    d_g + v * t_g
}

#[cfg(test)]
mod tests {
    use super::super::register::{Register, RegisterConfig};
    use super::*;

    #[test]
    fn eq_4_6_and_eq_5_3_by_hand() {
        // V_g 0.5 m/s, T_cy 2 s, d_f 1.2: 1.2 m ahead; W 0.6, H 0.3.
        assert_eq!(exclusion_zone(0.5, 2.0, 1.2, 0.6, 0.3), [1.2, 0.6, 0.3]);
        // d_g 0.05 m, 0.7 m/s, t_g 0.15 s: grip at 0.155 m.
        assert!((grab_offset(0.05, 0.7, 0.15) - 0.155).abs() < 1e-12);
    }

    #[test]
    fn newton_raphson_down_position_matches_the_closed_form() {
        // Constant speed from 0: X_r = (X_p − d_d) / (1 + V_AHR / V_RHS).
        // X_p 1.0, d_d 0.1, V_RHS 1.0, V_AHR 0.5: X_r = 0.9 / 1.5 = 0.6;
        // check: X_d = 0.6 / 1.0 · 0.5 = 0.3 and 1.0 − 0.3 − 0.1 = 0.6.
        let x = down_position(1.0, 0.1, 0.0, 1.0, f64::INFINITY, 0.5, 5);
        assert!((x - 0.6).abs() < 1e-9, "{x}");
        // With ramps (a = 2 m/s², trapezoid since the move is over v²/a = 0.5 m)
        // it takes x + 0.5 s: x − 2 + 0.5 (x + 0.5) + 0.1 = 0 → x = 1.65 / 1.5 = 1.1.
        let x = down_position(2.0, 0.1, 0.0, 1.0, 2.0, 0.5, 5);
        assert!((x - 1.1).abs() < 1e-9, "{x}");
        // A short move (triangle, T = 2 √(x / 2)): x + √(x / 2) = 0.9, so
        // √x = (−1/√2 + √(0.5 + 3.6)) / 2 and x = 0.434109; five iterations
        // from 0.9 converge.
        let exact = ((-(0.5f64).sqrt() + 4.1f64.sqrt()) / 2.0).powi(2);
        assert!((exact - 0.434109).abs() < 1e-6);
        let x = down_position(1.0, 0.1, 0.0, 1.0, 2.0, 0.5, 5);
        assert!((x - exact).abs() < 1e-9, "{x}");
        // One iteration is not enough: the solver really iterates.
        let x1 = down_position(1.0, 0.1, 0.0, 1.0, 2.0, 0.5, 1);
        assert!((x1 - exact).abs() > 1e-6, "{x1}");
    }

    #[test]
    fn thesis_strategy_lowest_qualifying_id_and_exclusion() {
        let mut r = Register::new(RegisterConfig {
            t_r: 0,
            ..Default::default()
        });
        r.detect([1.0, 0.0, 0.0], 0.1); // 1: not harvestable
        r.detect([1.5, 0.0, 0.0], 0.3); // 2: the target
        r.detect([1.8, 0.1, 0.0], 0.3); // 3: inside the zone ahead: unattainable
        r.detect([3.0, 0.0, 0.0], 0.3); // 4: beyond the zone
        for e in &mut r.entries {
            e.confirmed = true;
        }
        let zone = exclusion_zone(0.5, 2.0, 1.0, 0.6, 0.3); // 1.0 m ahead
        assert_eq!(select_thesis(&mut r, 1.0, zone), Some(2));
        assert!(!r.get(3).unwrap().attainable);
        assert!(r.get(4).unwrap().attainable && r.get(2).unwrap().attainable);
        // Next cycle: 2 harvested, 3 excluded, so 4.
        r.remove(2);
        assert_eq!(select_thesis(&mut r, 2.5, zone), Some(4));
    }
}
