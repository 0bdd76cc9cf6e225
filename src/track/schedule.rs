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

use serde::{Deserialize, Serialize};

use super::arm::ArmConfig;
use super::register::{Entry, Register};

/// Which target comes next.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Strategy {
    /// The thesis: the lowest qualifying ID, with the exclusion zone.
    Thesis,
    /// Of the next few qualifying spears, the order that completes the most
    /// harvest cycles under the rail kinematics; its first spear.
    Lookahead,
}

impl std::str::FromStr for Strategy {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "thesis" => Ok(Strategy::Thesis),
            "lookahead" => Ok(Strategy::Lookahead),
            _ => Err(format!("strategy {s:?}: expected thesis or lookahead")),
        }
    }
}

fn qualifies(e: &Entry) -> bool {
    e.harvestable && e.attainable && e.confirmed && !e.harvested
}

/// δ_RHS of eq. 4.6: (V_g T_cy d_f, W, H), metres.
pub fn exclusion_zone(v_g: f64, t_cy: f64, d_f: f64, w: f64, h: f64) -> [f64; 3] {
    [v_g * t_cy * d_f, w, h]
}

/// The thesis strategy: the lowest qualifying ID.
pub fn select_thesis(reg: &Register) -> Option<u64> {
    reg.entries.iter().filter(|e| qualifies(e)).map(|e| e.id).min()
}

/// Once the arm has taken `target` (it is within reach), every other entry
/// whose base lies within the exclusion zone ahead of the arm at `arm_x`
/// (world x of the arm's home) loses its attainable flag (section 4.3.5). A
/// target found out of reach is not taken, and excludes nothing.
pub fn exclude_zone(reg: &mut Register, target: u64, arm_x: f64, zone: [f64; 3]) {
    for e in &mut reg.entries {
        let dx = e.base[0] - arm_x;
        if e.id != target && (0.0..=zone[0]).contains(&dx) && e.base[1].abs() <= zone[1] / 2.0 {
            e.attainable = false;
        }
    }
}

/// One harvest cycle, planned: starting at time offset `tau` with the
/// end-effector at (x_e, y_e) (Base Link) for a spear at (x, y) now; returns
/// when the cycle ends and where the end-effector is then, or `None` when
/// the spear cannot be gripped (X_r off the rails, or the spear passes).
pub(crate) fn plan_cycle(
    cfg: &ArmConfig,
    v: f64,
    tau: f64,
    from: (f64, f64),
    spear: (f64, f64),
) -> Option<(f64, f64, f64)> {
    let r = &cfg.rails;
    let xs_tau = spear.0 - v * tau;
    // Beyond the rails' front the arm waits at the front.
    let t_y = move_time(spear.1 - from.1, r.speed[1], r.accel[1]);
    let x_r = down_position(xs_tau, cfg.d_down(v), from.0, r.speed[0], r.accel[0], v, t_y, 5).min(r.workspace.max[0]);
    r.workspace.check([x_r, spear.1, 0.0]).ok()?;
    let arrival =
        tau + move_time(x_r - from.0, r.speed[0], r.accel[0]).max(move_time(spear.1 - from.1, r.speed[1], r.accel[1]));
    let ahead = |t: f64| spear.0 - v * t - x_r;
    if ahead(arrival) < 0.0 {
        return None;
    }
    let when = |gap: f64| {
        if v > 1e-9 {
            tau + (xs_tau - x_r - gap) / v
        } else {
            f64::NEG_INFINITY
        }
    };
    let down_end = when(cfg.d_down(v)).max(arrival) + move_time(cfg.z_down, r.speed[2], r.accel[2]);
    let grab = when(grab_offset(cfg.d_g, v, cfg.t_g)).max(down_end);
    if ahead(grab + cfg.t_g) < -0.01 {
        return None;
    }
    let end = grab + cfg.t_g + move_time(cfg.z_down, r.speed[2], r.accel[2]).max(cfg.t_drop);
    Some((end, x_r, spear.1))
}

/// The lookahead strategy: over orders of the (at most six) nearest
/// qualifying spears, the one that completes the most cycles (ties: the
/// earlier finish); returns its first spear.
pub fn select_lookahead(reg: &mut Register, base_link_x: f64, v: f64, arm: [f64; 3], cfg: &ArmConfig) -> Option<u64> {
    let mut cands: Vec<(u64, f64, f64)> = reg
        .entries
        .iter()
        .filter(|e| qualifies(e))
        .map(|e| (e.id, e.base[0] - base_link_x, e.base[1]))
        .collect();
    cands.sort_by(|a, b| a.1.total_cmp(&b.1));
    cands.truncate(6);
    // Depth-first over orders, at most four deep.
    fn dfs(
        cfg: &ArmConfig,
        v: f64,
        cands: &[(u64, f64, f64)],
        used: &mut Vec<bool>,
        tau: f64,
        at: (f64, f64),
        depth: usize,
    ) -> (usize, f64) {
        let mut best = (0, tau);
        if depth == 0 {
            return best;
        }
        for i in 0..cands.len() {
            if used[i] {
                continue;
            }
            let Some((end, x, y)) = plan_cycle(cfg, v, tau, at, (cands[i].1, cands[i].2)) else {
                continue;
            };
            used[i] = true;
            let (n, fin) = dfs(cfg, v, cands, used, end, (x, y), depth - 1);
            used[i] = false;
            if n + 1 > best.0 || (n + 1 == best.0 && fin < best.1) {
                best = (n + 1, fin);
            }
        }
        best
    }
    let mut used = vec![false; cands.len()];
    let mut pick: Option<(usize, f64, u64)> = None;
    for i in 0..cands.len() {
        let Some((end, x, y)) = plan_cycle(cfg, v, 0.0, (arm[0], arm[1]), (cands[i].1, cands[i].2)) else {
            // Not reachable from here; behind the arm it never will be.
            if cands[i].1 < 0.0 {
                if let Some(e) = reg.get_mut(cands[i].0) {
                    e.attainable = false;
                }
            }
            continue;
        };
        used[i] = true;
        let (n, fin) = dfs(cfg, v, &cands, &mut used, end, (x, y), 3);
        used[i] = false;
        let score = (n + 1, fin);
        if pick.is_none_or(|(bn, bf, _)| score.0 > bn || (score.0 == bn && score.1 < bf)) {
            pick = Some((score.0, score.1, cands[i].0));
        }
    }
    pick.map(|p| p.2)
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

/// A rest-to-rest move of `d` (signed) with speed `v` and acceleration `a`
/// (triangle when too short to reach `v`), `t` seconds after its start: the
/// distance covered so far and whether it is still moving. The rails model
/// and the Galil simulator both move their axes by it.
pub fn trapezoid(d: f64, v: f64, a: f64, t: f64) -> (f64, bool) {
    let total = move_time(d, v, a);
    if !(t < total) || d == 0.0 {
        return (d, false);
    }
    let dist = d.abs();
    let (t_acc, v_peak) = if dist < v * v / a {
        ((dist / a).sqrt(), (dist * a).sqrt())
    } else {
        (v / a, v)
    };
    let s = if t < t_acc {
        0.5 * a * t * t
    } else if t < total - t_acc {
        0.5 * a * t_acc * t_acc + v_peak * (t - t_acc)
    } else {
        let r = total - t;
        dist - 0.5 * a * r * r
    };
    (d.signum() * s.max(0.0), true)
}

/// The down position X_r of eqs. 5.1-5.2: X_r = X_p − X_d − d_d with X_d the
/// distance the spear travels towards the arm while the end-effector moves
/// from `x_now` to X_r, X_d = T(X_r) V_AHR. With constant speed from x_now = 0
/// this is the thesis' X_d = (X_r / V_RHS) V_AHR; `accel` adds the ramps.
/// Newton-Raphson over `iterations` steps (the thesis: five), numerical
/// derivative, from X_r = X_p − d_d.
///
/// `t_other` is the longest move time of the other axes (the y move runs at
/// the same time; the spear keeps coming until both are done; 0 for the
/// thesis' x-only form).
#[allow(clippy::too_many_arguments)]
pub fn down_position(
    x_p: f64,
    d_d: f64,
    x_now: f64,
    v_rhs: f64,
    accel: f64,
    v_ahr: f64,
    t_other: f64,
    iterations: usize,
) -> f64 {
    let f = |x: f64| x - x_p + move_time(x - x_now, v_rhs, accel).max(t_other) * v_ahr + d_d;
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
        let x = down_position(1.0, 0.1, 0.0, 1.0, f64::INFINITY, 0.5, 0.0, 5);
        assert!((x - 0.6).abs() < 1e-9, "{x}");
        // With ramps (a = 2 m/s², trapezoid since the move is over v²/a = 0.5 m)
        // it takes x + 0.5 s: x − 2 + 0.5 (x + 0.5) + 0.1 = 0 → x = 1.65 / 1.5 = 1.1.
        let x = down_position(2.0, 0.1, 0.0, 1.0, 2.0, 0.5, 0.0, 5);
        assert!((x - 1.1).abs() < 1e-9, "{x}");
        // A short move (triangle, T = 2 √(x / 2)): x + √(x / 2) = 0.9, so
        // √x = (−1/√2 + √(0.5 + 3.6)) / 2 and x = 0.434109; five iterations
        // from 0.9 converge.
        let exact = ((-(0.5f64).sqrt() + 4.1f64.sqrt()) / 2.0).powi(2);
        assert!((exact - 0.434109).abs() < 1e-6);
        let x = down_position(1.0, 0.1, 0.0, 1.0, 2.0, 0.5, 0.0, 5);
        assert!((x - exact).abs() < 1e-9, "{x}");
        // One iteration is not enough: the solver really iterates.
        let x1 = down_position(1.0, 0.1, 0.0, 1.0, 2.0, 0.5, 0.0, 1);
        assert!((x1 - exact).abs() > 1e-6, "{x1}");
    }

    /// Two spears: an old one (lowest ID) that the arm can only just reach,
    /// and two newer ones close together. The thesis goes for the old one
    /// and has no time for the others; the lookahead finds the order that
    /// grips more.
    #[test]
    fn lookahead_beats_lowest_id_when_the_oldest_costs_the_rest() {
        let cfg = ArmConfig::default();
        let mut r = Register::new(RegisterConfig {
            t_r: 0,
            ..Default::default()
        });
        // Base Link at world x 0, arm at home; robot at 0.7 m/s.
        r.detect([0.45, -0.3, 0.0], 0.3); // 1: near, far across
        r.detect([0.9, 0.3, 0.0], 0.3); // 2
        r.detect([1.1, 0.3, 0.0], 0.3); // 3
        for e in &mut r.entries {
            e.confirmed = true;
        }
        let v = 0.7;
        let count = |order: &[usize]| {
            let (mut tau, mut at, mut n) = (0.0, (0.0, 0.0), 0);
            for &i in order {
                let e = &r.entries[i];
                if let Some((end, x, y)) = plan_cycle(&cfg, v, tau, at, (e.base[0], e.base[1])) {
                    tau = end;
                    at = (x, y);
                    n += 1;
                }
            }
            n
        };
        let thesis_first = count(&[0, 1, 2]);
        let mut q = r.clone();
        let pick = select_lookahead(&mut q, 0.0, v, [0.0; 3], &cfg).unwrap();
        let order: Vec<usize> = std::iter::once(pick as usize - 1)
            .chain((0..3).filter(|&i| i != pick as usize - 1))
            .collect();
        assert!(count(&order) >= thesis_first, "lookahead {order:?} vs thesis");
        // And the best of all orders is what the lookahead counts.
        let best = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]]
            .iter()
            .map(|o| count(o))
            .max()
            .unwrap();
        assert_eq!(count(&order).max(count(&[order[0], order[2], order[1]])), best);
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
        assert_eq!(select_thesis(&r), Some(2));
        assert!(
            r.get(3).unwrap().attainable,
            "nothing is excluded before the target is taken"
        );
        exclude_zone(&mut r, 2, 1.0, zone);
        assert!(!r.get(3).unwrap().attainable);
        assert!(r.get(4).unwrap().attainable && r.get(2).unwrap().attainable);
        // Next cycle: 2 harvested, 3 excluded, so 4.
        r.get_mut(2).unwrap().harvested = true;
        assert_eq!(select_thesis(&r), Some(4));
    }
}
