//! Spear stages on the CPU: the band-wise closest-point (CP) filter (thesis
//! section 3.5.3, eq. 3.35) and spear models from clusters (section 3.6.1).
//! These are the f64 references; the GPU kernels over all clusters at once
//! are `shaders/cp_filter.wgsl` and `shaders/spear_model.wgsl` (f32 twins in
//! `src/cpu/`), not yet chained into the engine (see the README).
//!
//! Both cut a cluster into bands by planes parallel to the soil plane,
//! evenly spaced along its normal between the cluster's lowest and highest
//! points (heights h = a x + b y + c z + d with the unit normal towards the
//! camera, so h > 0 above the soil).
//!
//! "The closest point in the band to the z-axis of the camera" (line ~3880)
//! is read as the point with the smallest range along the optical axis (the
//! smallest camera z): flying pixels smear *behind* a spear along the
//! optical axis (Figure 3.7), so the front-most point of a band is the one
//! that lies on the true surface; the distance to the optical axis as a line
//! would instead favour whichever side of the spear faces the image centre.

use glam::{DVec3, Vec4};
use serde::{Deserialize, Serialize};

/// CP filter settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CpFilterConfig {
    /// Bands per cluster (default 10; 1 to 256, 0 is taken as 1 and more as 256).
    pub bands: usize,
    /// Points farther than this from their band's pilot point, measured in the
    /// band plane (eq. 3.35), are flying pixels, metres (default 0.02).
    pub threshold: f32,
    /// Grow the threshold with the pilot point's depth z, as
    /// `threshold` · max(1, z / 1 m) (default true; false is the thesis'
    /// constant threshold). ToF range noise grows with range (`sim::TofConfig`:
    /// σ ∝ range^1.5), and the pilot is the *nearest* of its band's noisy
    /// points, so a constant threshold cuts more and more of a far spear's own
    /// back half and pulls its base towards the camera. `eval spears` (base
    /// error p95) and `eval cp-filter` (dowel means against truth) measure
    /// both settings with `--config`; growth as z^0.5 and z^1.5 measured
    /// worse than z on `eval spears`.
    pub range_scaled: bool,
    /// A band whose nearest point keeps less than this fraction of the band
    /// is suspect (default 0.5; 0 never suspects, the thesis' filter). Low
    /// bands often hold a stray in front of the spear — a weed blade, a soil
    /// crumb above the soil band, a mixed pixel — and the thesis' pilot, the
    /// nearest point, then keeps the stray and removes the spear's own
    /// points, pulling its base towards the camera (`eval spears`: most base
    /// errors over 15 mm at 1-2 m were that).
    pub min_support: f32,
    /// In a suspect band the pilot is the nearest point lying within `gate`
    /// x the threshold (in the band plane) of the pilot of the nearest band
    /// that is not suspect (above first); with none there the nearest point
    /// stays the pilot (default 0.5). A spear is a vertical column, so the
    /// column's point is taken over a stray beside it; a band whose nearest
    /// point is the spear, with flying pixels behind it, keeps its pilot.
    pub gate: f32,
    /// After the pilot's pass, a kept point farther than this x the
    /// threshold from its band's mean depth, in front or behind, is dropped
    /// too (default 0.5; 0: no trim, the thesis' filter). Depth is measured
    /// from the pilot along its view direction in the band plane. Flying
    /// pixels lie behind a spear, mixed with the background; at its foot,
    /// where the background is near, they fall inside the pilot's window.
    /// The pilot, the band's nearest point, is its most forward noise draw,
    /// so a window anchored on it moves from frame to frame and keeps the
    /// band's whole front tail but only part of its back. A window about the
    /// band's mean is steadier and even on both sides, so it does not pull
    /// the centroid forward (a trim behind the mean alone pulled `eval
    /// spears`' bases towards the camera). `eval cp-filter` and `eval
    /// spears` measure it, and `--config` with `depth_trim = 0` the window
    /// alone: the dowels' filtered base-point spread falls by 4-6 %, the
    /// field spears' base error p95 by 0.4-1.3 mm.
    pub depth_trim: f32,
}

impl Default for CpFilterConfig {
    fn default() -> Self {
        CpFilterConfig {
            bands: 10,
            threshold: 0.02,
            range_scaled: true,
            min_support: 0.5,
            gate: 0.5,
            depth_trim: 0.5,
        }
    }
}

impl CpFilterConfig {
    /// The `cp_filter` kernel's uniform for `n_clusters` clusters of
    /// `n_points` points on `plane`.
    pub fn params(&self, plane: [f64; 4], n_points: usize, n_clusters: usize) -> crate::layout::CpFilterParams {
        crate::layout::CpFilterParams {
            plane: plane.map(|v| v as f32),
            n_points: n_points as u32,
            n_clusters: n_clusters as u32,
            n_bands: self.bands.clamp(1, 256) as u32,
            threshold: self.threshold,
            range_scaled: self.range_scaled as u32,
            min_support: self.min_support,
            gate: self.gate,
            depth_trim: self.depth_trim,
        }
    }

    /// The threshold of a band whose pilot point lies at depth `z`, metres.
    pub fn threshold_at(&self, z: f64) -> f64 {
        let t = self.threshold as f64;
        if self.range_scaled {
            t * z.max(1.0)
        } else {
            t
        }
    }
}

/// Spear-model settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpearModelConfig {
    /// n_m: bisecting planes per cluster, giving n_m − 1 bands (default 8;
    /// at most 16 bands, the GPU kernel's limit too).
    pub planes: usize,
    /// Clusters whose lowest point is higher than this above the soil are
    /// fragments and are rejected (the thesis' SE2 remedy, line ~8460), metres (default 0.05).
    pub max_base_height: f32,
    /// Move band centroids from the visible front surface to the axis, along
    /// the view direction by π/4 of half the cluster's median band width (the
    /// mean depth of a cylinder's visible half behind its front line; default
    /// true; the thesis used the raw centroids). One width for every band: a
    /// band's own span is a noisy reading of the same diameter, and a per-band
    /// correction carried that noise into the base line's lean (`eval
    /// cp-filter`'s base-point spread, filtered and unfiltered, fell by about
    /// a sixth against per-band widths).
    pub surface_correction: bool,
    /// Lowest band centroids the base line is fitted through by least squares
    /// (default 5 of the 7 bands; 2 is the thesis' line q1 → q0, which carries
    /// the noise of two centroids into the extrapolation: `eval cp-filter`
    /// measures both). 6 steadies the dowels' base points further, but `eval
    /// harvest --speeds 0.7` gave about 0.02 lower Targets precision with it
    /// on three of four seeded rows, so 5 stays.
    pub base_fit_bands: usize,
    /// A fitted base line leaning more than this from the soil normal is
    /// noise, not lean (spears lean up to about 30°, thesis chapter 3.2.1); the
    /// base is then dropped straight down from the lowest centroid, degrees
    /// (default 30; 90 never drops, as the thesis).
    pub max_lean_deg: f32,
    /// Prior spread of a spear's lean from the soil normal, degrees (default
    /// 7; 90 or more, or 0: no prior, the plain least-squares line). Spears grow
    /// nearly upright, and a far spear's few noisy centroids fitted alone give
    /// a lean that is mostly noise, extrapolated to the soil: the base line's
    /// slope is the posterior mean under a zero-mean lean prior of this
    /// spread (ridge regression), slope = Σ(c - c̄)(h - h̄) / (Σ(h - h̄)² + λ)
    /// with λ = σ_c² / tan²(prior), σ_c² = (`range_sigma_1m` · z^1.5)² / n̄
    /// the centroid variance (n̄ points per band at depth z). Near, well-seen
    /// spears keep their measured lean; `eval spears` measures it with
    /// `--max-tilt 35` too.
    pub lean_prior_deg: f32,
    /// Range σ of one point at 1 m, metres, growing as z^1.5 (default 0.004:
    /// the simulated sensor's 3 mm at normal incidence, more on a spear's
    /// oblique flanks; `sim::TofConfig`).
    pub range_sigma_1m: f32,
}

impl Default for SpearModelConfig {
    fn default() -> Self {
        SpearModelConfig {
            planes: 8,
            max_base_height: 0.05,
            surface_correction: true,
            base_fit_bands: 5,
            max_lean_deg: 30.0,
            lean_prior_deg: 7.0,
            range_sigma_1m: 0.004,
        }
    }
}

impl SpearModelConfig {
    /// The `spear_model` kernel's uniform for `n_clusters` clusters of
    /// `n_points` points on `plane`.
    pub fn params(&self, plane: [f64; 4], n_points: usize, n_clusters: usize) -> crate::layout::SpearModelParams {
        crate::layout::SpearModelParams {
            plane: plane.map(|v| v as f32),
            n_points: n_points as u32,
            n_clusters: n_clusters as u32,
            n_bands: self.planes.saturating_sub(1).clamp(1, 16) as u32,
            surface_correction: self.surface_correction as u32,
            max_base_height: self.max_base_height,
            base_fit_bands: self.base_fit_bands.min(16) as u32,
            max_lean_tan: (self.max_lean_deg.clamp(0.0, 90.0) as f64).to_radians().tan().min(1e30) as f32,
            lean_lambda_1m: self.lean_lambda_1m() as f32,
        }
    }

    /// σ² / tan²(prior) at 1 m and one point per band, m² (0: no prior). The
    /// base line's ridge is this x z³ / n̄.
    pub fn lean_lambda_1m(&self) -> f64 {
        let prior = self.lean_prior_deg as f64;
        let on = prior > 0.0 && prior < 90.0 && self.range_sigma_1m > 0.0;
        if !on {
            return 0.0;
        }
        let s = self.range_sigma_1m as f64;
        s * s / prior.to_radians().tan().powi(2)
    }
}

/// One modelled spear, in the depth camera's frame (metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SpearObservation {
    /// Where the model's axis meets the soil plane.
    pub base: [f64; 3],
    pub top: [f64; 3],
    /// Polyline length base → band centroids → top.
    pub length: f64,
    /// Height of the top above the soil plane.
    pub z_height: f64,
    /// Band widths across the view direction, bottom to top.
    pub widths: Widths,
    pub n_points: usize,
    pub cluster_id: usize,
}

/// Is a spear's top seen, or may the spear go on where the camera cannot
/// see? Looking along the row, a spear is often crossed by a nearer one or a
/// leaf: its cluster ends where the occluder begins, and its length is then
/// only a lower bound. With `rows` > 0 the register averages only the
/// lengths of detections whose top is seen against something farther away
/// ([`crate::track::register::Register::sighting`]); off by default, as in
/// the thesis (every length counts). On `eval harvest` (`[top_view] rows =
/// 3` in the configuration) it raises Harvests recall at 0.3 m/s and lowers
/// Targets Only precision at 0.7 m/s: the lengths it leaves out are short
/// ones, so short spears whose clusters take in something taller are
/// classified harvestable more often.
/// Most short far-range lengths come from clusters broken by range noise and
/// flying pixels, not from occluders, and this test does not see those.
///
/// The test, on the raw depth image (so both backends share it): project
/// the model's top point into the depth image (pinhole and Brown-Conrady);
/// the top may be hidden when any of the `rows` pixels above it, in its
/// column and the two beside it, holds a return nearer the camera than the
/// top by more than `closer` metres, or lies beyond the image's edge.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TopViewConfig {
    /// Rows above the top to look at (default 0: never hidden, every length
    /// counts, as in the thesis; 3 is a working value).
    pub rows: u32,
    /// A return this much nearer than the top hides it, metres (default 0.03).
    pub closer: f64,
}

impl Default for TopViewConfig {
    fn default() -> Self {
        TopViewConfig { rows: 0, closer: 0.03 }
    }
}

/// [`TopViewConfig`]'s test for one camera.
#[derive(Clone, Debug)]
pub struct TopView {
    pub cfg: TopViewConfig,
    calib: crate::calib::CameraCalibration,
}

impl TopView {
    pub fn new(calib: &crate::calib::CameraCalibration, cfg: TopViewConfig) -> Self {
        TopView {
            cfg,
            calib: calib.clone(),
        }
    }

    /// May the top point `top` (camera frame, metres) be hidden in `depth`?
    /// A frame of another size than the calibration's: always.
    pub fn hidden(&self, depth: &crate::frame::DepthFrame, top: [f64; 3]) -> bool {
        let c = &self.calib;
        if self.cfg.rows == 0 {
            return false;
        }
        if !(top[2] > 0.0) || (depth.width, depth.height) != (c.width, c.height) {
            return true;
        }
        let (xd, yd) = c.distortion.distort(top[0] / top[2], top[1] / top[2]);
        let (u, v) = ((c.fx * xd + c.cx).round(), (c.fy * yd + c.cy).round());
        let rows = self.cfg.rows as f64;
        if !(u >= 1.0 && u <= c.width as f64 - 2.0 && v >= rows && v < c.height as f64) {
            return true;
        }
        let (u, v, w) = (u as usize, v as usize, c.width as usize);
        let near = top[2] - self.cfg.closer;
        (v - self.cfg.rows as usize..v).any(|r| {
            // A frame whose data is short (its fields are public) hides the top.
            (u - 1..=u + 1).any(|q| {
                depth
                    .data
                    .get(r * w + q)
                    .is_none_or(|&d| d != 0 && (d as f64 * c.depth_scale) < near)
            })
        })
    }
}

/// Height of `p` above `plane` in f64 (the reference's test of "above the soil").
pub fn height_above(plane: &[f64; 4], p: Vec4) -> f64 {
    height(plane, v3(p))
}

fn height(plane: &[f64; 4], p: DVec3) -> f64 {
    plane[0] * p.x + plane[1] * p.y + plane[2] * p.z + plane[3]
}

fn v3(p: Vec4) -> DVec3 {
    DVec3::new(p.x as f64, p.y as f64, p.z as f64)
}

/// Bands a model can have (the GPU kernel's limit as well).
pub const MAX_BANDS: usize = crate::cpu::spear_model::MAX_BANDS;

/// Band widths of one model, bottom to top (non-empty bands only), stored
/// inline so a model is built without allocating.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Widths {
    n: usize,
    w: [f64; MAX_BANDS],
}

impl Widths {
    /// The first [`MAX_BANDS`] of `w`.
    pub fn from_slice(w: &[f64]) -> Self {
        let mut out = Widths::default();
        for &v in w {
            out.push(v);
        }
        out
    }

    fn push(&mut self, v: f64) {
        if self.n < MAX_BANDS {
            self.w[self.n] = v;
            self.n += 1;
        }
    }
}

impl std::ops::Deref for Widths {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        &self.w[..self.n]
    }
}

impl Serialize for Widths {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        let mut q = s.serialize_seq(Some(self.n))?;
        for v in self.iter() {
            q.serialize_element(v)?;
        }
        q.end()
    }
}

/// Reusable buffers of [`cp_filter_with`] and [`spear_model_with`]: after the
/// largest cluster has been seen once, neither allocates.
#[derive(Default)]
pub struct SpearScratch {
    band: Vec<u8>,
}

impl SpearScratch {
    /// Room for clusters of up to `points` points without reallocating.
    pub fn with_capacity(points: usize) -> Self {
        SpearScratch {
            band: Vec::with_capacity(points),
        }
    }

    /// Band of each point of `idx` into `self.band`: 0..bands, with the
    /// cluster's lowest and highest heights, or `None` for a flat cluster.
    fn bands_of(&mut self, plane: &[f64; 4], points: &[Vec4], idx: &[u32], bands: usize) -> Option<(f64, f64)> {
        let (lo, hi) = idx.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &i| {
            let x = height(plane, v3(points[i as usize]));
            (a.min(x), b.max(x))
        });
        self.band.clear();
        if !(hi > lo) || bands == 0 {
            return None;
        }
        let step = (hi - lo) / bands as f64;
        self.band.extend(
            idx.iter()
                .map(|&i| (((height(plane, v3(points[i as usize])) - lo) / step) as usize).min(bands - 1) as u8),
        );
        Some((lo, hi))
    }
}

/// The CP filter: the indices of `cluster` that are not flying pixels.
pub fn cp_filter(cfg: &CpFilterConfig, plane: [f64; 4], points: &[Vec4], cluster: &[u32]) -> Vec<u32> {
    let mut kept = Vec::new();
    cp_filter_with(cfg, plane, points, cluster, &mut SpearScratch::default(), &mut kept);
    kept
}

/// [`cp_filter`] into `kept` (cleared first), with reusable scratch.
pub fn cp_filter_with(
    cfg: &CpFilterConfig,
    plane: [f64; 4],
    points: &[Vec4],
    cluster: &[u32],
    scratch: &mut SpearScratch,
    kept: &mut Vec<u32>,
) {
    kept.clear();
    // As the kernel's uniform (`CpFilterConfig::params`): 0 is taken as 1.
    let bands = cfg.bands.clamp(1, 256);
    if scratch.bands_of(&plane, points, cluster, bands).is_none() {
        kept.extend_from_slice(cluster);
        return;
    }
    let n = DVec3::new(plane[0], plane[1], plane[2]);
    // Eq. 3.35 in the band plane: the distance without its part along the soil normal.
    let apart = |a: DVec3, b: DVec3| {
        let d = a - b;
        (d - n * d.dot(n)).length()
    };
    // Pilot point per band: the smallest camera z.
    let mut pilot = [None::<DVec3>; 256];
    for (k, &i) in cluster.iter().enumerate() {
        let p = v3(points[i as usize]);
        let slot = &mut pilot[scratch.band[k] as usize];
        if slot.is_none_or(|q| p.z < q.z) {
            *slot = Some(p);
        }
    }
    // Support: how many of its band the nearest point keeps.
    let (mut total, mut support) = ([0u32; 256], [0u32; 256]);
    for (k, &i) in cluster.iter().enumerate() {
        let b = scratch.band[k] as usize;
        let (p, pp) = (v3(points[i as usize]), pilot[b].unwrap_or_default());
        total[b] += 1;
        support[b] += (apart(p, pp) <= cfg.threshold_at(pp.z)) as u32;
    }
    let trusted = |b: usize| total[b] > 0 && support[b] as f32 >= cfg.min_support * total[b] as f32;
    // Each suspect band's nearest trusted band (above first), found once per band.
    let mut reference = [None::<usize>; 256];
    for (b, r) in reference[..bands].iter_mut().enumerate() {
        if !trusted(b) {
            *r = (1..bands).find_map(|d| {
                if b + d < bands && trusted(b + d) {
                    Some(b + d)
                } else if b >= d && trusted(b - d) {
                    Some(b - d)
                } else {
                    None
                }
            });
        }
    }
    // A suspect band's pilot: the nearest point near its reference band's pilot.
    let mut gated = [None::<DVec3>; 256];
    for (k, &i) in cluster.iter().enumerate() {
        let b = scratch.band[k] as usize;
        let Some(r) = reference[b] else {
            continue;
        };
        let (p, rp) = (v3(points[i as usize]), pilot[r].unwrap_or_default());
        let slot = &mut gated[b];
        if apart(p, rp) <= cfg.gate as f64 * cfg.threshold_at(rp.z) && slot.is_none_or(|q| p.z < q.z) {
            *slot = Some(p);
        }
    }
    let pilot_of = |b: usize| gated[b].or(pilot[b]);
    let keeps = |k: usize, i: u32| {
        pilot_of(scratch.band[k] as usize).is_none_or(|pp| apart(v3(points[i as usize]), pp) <= cfg.threshold_at(pp.z))
    };
    // The depth trim: each band's kept points' mean depth behind its pilot,
    // along the pilot's view direction in the band plane.
    let mut view = [(DVec3::ZERO, DVec3::ZERO); 256];
    if cfg.depth_trim > 0.0 {
        for (b, v) in view[..bands].iter_mut().enumerate() {
            if let Some(pp) = pilot_of(b) {
                *v = (pp, (pp - n * pp.dot(n)).normalize_or_zero());
            }
        }
    }
    let behind = |k: usize, i: u32| {
        let (pp, v) = view[scratch.band[k] as usize];
        (v3(points[i as usize]) - pp).dot(v)
    };
    let mut depth = [(0.0f64, 0u32); 256];
    if cfg.depth_trim > 0.0 {
        for (k, &i) in cluster.iter().enumerate() {
            if keeps(k, i) {
                let s = &mut depth[scratch.band[k] as usize];
                s.0 += behind(k, i);
                s.1 += 1;
            }
        }
    }
    kept.extend(cluster.iter().enumerate().filter_map(|(k, &i)| {
        if !keeps(k, i) {
            return None;
        }
        if cfg.depth_trim > 0.0 {
            let b = scratch.band[k] as usize;
            let (sum, count) = depth[b];
            let t = cfg.threshold_at(pilot_of(b).unwrap_or_default().z);
            if (behind(k, i) - sum / count.max(1) as f64).abs() > cfg.depth_trim as f64 * t {
                return None;
            }
        }
        Some(i)
    }));
}

/// The median of band widths as the kernel picks it: the ⌊n/2⌋-th smallest
/// (the upper median of an even count).
/// At most [`MAX_BANDS`] widths are read; no allocation (the frame path's rule).
pub fn median_width(w: &[f64]) -> f64 {
    let mut a = [0f64; MAX_BANDS];
    let n = w.len().min(MAX_BANDS);
    a[..n].copy_from_slice(&w[..n]);
    let s = &mut a[..n];
    s.sort_unstable_by(f64::total_cmp);
    s.get(n / 2).copied().unwrap_or(0.0)
}

/// The spear model of one cluster (section 3.6.1), `None` for a fragment
/// (lowest point above `max_base_height`) or a flat cluster.
pub fn spear_model(
    cfg: &SpearModelConfig,
    plane: [f64; 4],
    points: &[Vec4],
    cluster: &[u32],
    cluster_id: usize,
) -> Option<SpearObservation> {
    spear_model_with(cfg, plane, points, cluster, cluster_id, &mut SpearScratch::default())
}

/// [`spear_model`] with reusable scratch (allocation-free).
pub fn spear_model_with(
    cfg: &SpearModelConfig,
    plane: [f64; 4],
    points: &[Vec4],
    cluster: &[u32],
    cluster_id: usize,
    scratch: &mut SpearScratch,
) -> Option<SpearObservation> {
    let bands = cfg.planes.saturating_sub(1).clamp(1, MAX_BANDS);
    let (lo, hi) = scratch.bands_of(&plane, points, cluster, bands)?;
    if lo > cfg.max_base_height as f64 {
        return None;
    }
    let n = DVec3::new(plane[0], plane[1], plane[2]);
    let mut sums = [(DVec3::ZERO, 0usize); MAX_BANDS];
    for (k, &i) in cluster.iter().enumerate() {
        let s = &mut sums[scratch.band[k] as usize];
        s.0 += v3(points[i as usize]);
        s.1 += 1;
    }
    let mut q = [DVec3::ZERO; MAX_BANDS];
    let mut nq = 0;
    let mut views = [DVec3::ZERO; MAX_BANDS];
    let mut widths = Widths::default();
    for (b, &(sum, count)) in sums[..bands].iter().enumerate() {
        if count == 0 {
            continue;
        }
        let c = sum / count as f64;
        // View direction in the band plane, and the direction across it.
        let view = c - n * c.dot(n);
        let view = if view.length() > 0.0 {
            view.normalize()
        } else {
            DVec3::X
        };
        let across = n.cross(view).normalize();
        let (mut a0, mut a1) = (f64::INFINITY, f64::NEG_INFINITY);
        for (k, &i) in cluster.iter().enumerate() {
            if scratch.band[k] as usize == b {
                let s = v3(points[i as usize]).dot(across);
                a0 = a0.min(s);
                a1 = a1.max(s);
            }
        }
        let w = a1 - a0;
        widths.push(w);
        q[nq] = c;
        views[nq] = view;
        nq += 1;
    }
    if cfg.surface_correction && nq > 0 {
        let r = std::f64::consts::FRAC_PI_4 * median_width(&widths.w[..nq]) / 2.0;
        for (c, v) in q[..nq].iter_mut().zip(&views) {
            *c += *v * r;
        }
    }
    let q = &q[..nq];
    let q0 = *q.first()?;
    // The thesis extends the line q1 → q0 to the soil; `base_fit_bands` > 2
    // fits that line by least squares through the lowest centroids instead.
    let k = cfg.base_fit_bands.clamp(2, q.len().max(2)).min(q.len());
    let base = if k >= 2 {
        let lows = &q[..k];
        let hm = lows.iter().map(|&c| height(&plane, c)).sum::<f64>() / k as f64;
        let cm = lows.iter().copied().sum::<DVec3>() / k as f64;
        let (mut num, mut den) = (DVec3::ZERO, 0.0);
        for c in lows {
            let h = height(&plane, *c);
            num += (*c - cm) * (h - hm);
            den += (h - hm) * (h - hm);
        }
        // The lean prior's ridge (see `SpearModelConfig::lean_prior_deg`).
        let z = q0.z.max(0.0);
        let ridge = cfg.lean_lambda_1m() * z * z * z * nq as f64 / cluster.len().max(1) as f64;
        let slope = num / (den + ridge).max(1e-300);
        // The slope's part across the normal: tan of the lean.
        let lean = (slope - n * slope.dot(n)).length() / slope.dot(n).abs().max(1e-12);
        if den > 1e-12 && lean <= (cfg.max_lean_deg as f64).to_radians().tan() {
            // c(h) = cm + (h - hm) · slope; the base is c(0).
            cm - slope * hm
        } else {
            q0 - n * height(&plane, q0)
        }
    } else {
        q0 - n * height(&plane, q0)
    };
    // Project onto the plane exactly (the fit's c(0) lies on it up to rounding).
    let base = base - n * height(&plane, base);
    let qt = *q.last()?;
    let top = qt + n * (hi - height(&plane, qt));
    let mut length = (q0 - base).length();
    for w in q.windows(2) {
        length += (w[1] - w[0]).length();
    }
    length += (top - qt).length();
    Some(SpearObservation {
        base: base.to_array(),
        top: top.to_array(),
        length,
        z_height: hi,
        widths,
        n_points: cluster.len(),
        cluster_id,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The surface correction's one width: the ⌊n/2⌋-th smallest, by sort
    /// here and by rank in the kernel's twin, equal on ties and even counts.
    #[test]
    fn the_median_band_width_is_the_upper_median_in_both_twins() {
        let cases: [&[f64]; 5] = [
            &[3.0, 1.0, 2.0],
            &[4.0, 1.0, 3.0, 2.0],
            &[2.0, 2.0, 1.0, 2.0],
            &[0.5],
            &[],
        ];
        for (w, want) in cases.iter().zip([2.0, 3.0, 2.0, 0.5, 0.0]) {
            assert_eq!(median_width(w), want, "{w:?}");
            let w32: Vec<f32> = w.iter().map(|&x| x as f32).collect();
            assert_eq!(crate::cpu::spear_model::median(&w32) as f64, want, "{w:?}");
        }
        for n in 1..=16u64 {
            let w32: Vec<f32> = (0..n)
                .map(|k| (crate::rng::uniform(n, k) * 8.0).floor() as f32 * 0.002)
                .collect();
            let w: Vec<f64> = w32.iter().map(|&x| x as f64).collect();
            assert_eq!(median_width(&w), crate::cpu::spear_model::median(&w32) as f64, "{w:?}");
        }
    }

    /// The lean prior's ridge, in the f64 model and the kernel's CPU twin
    /// alike. A far upright spear (2.5 m, 4 points a band) whose two lowest
    /// centroids read 15 and 8 mm nearer the camera (range noise): the plain
    /// least-squares line leans towards the camera and puts the base more
    /// than 10 mm off (14 mm); the prior takes a quarter or more off that
    /// (9 mm: the ridge halves the slope here). A near,
    /// well-seen spear (0.8 m, 40 points a band) leaning 20° keeps its lean:
    /// the prior moves its base by less than 0.5 mm.
    #[test]
    fn the_lean_prior_steadies_a_far_spear_and_leaves_a_near_lean_alone() {
        let plane = [0.0, -1.0, 0.0, 0.3];
        let column = |z0: f64, per_band: usize, lean: f64, nearer: &[f64]| {
            let mut pts = Vec::new();
            for k in 0..7 {
                let h = 0.01 + 0.02 * k as f64;
                let dz = nearer.get(k).copied().unwrap_or(0.0);
                for a in 0..per_band {
                    let x = 0.004 * (a as f64 - (per_band - 1) as f64 / 2.0) / per_band as f64 * 4.0;
                    pts.push(Vec4::new(
                        (x + h * lean.tan()) as f32,
                        (0.3 - h) as f32,
                        (z0 - dz) as f32,
                        1.0,
                    ));
                }
            }
            pts
        };
        let free = SpearModelConfig {
            surface_correction: false,
            lean_prior_deg: 90.0,
            ..Default::default()
        };
        let prior = SpearModelConfig {
            lean_prior_deg: 7.0,
            ..free.clone()
        };
        let want = 0.004f64.powi(2) / 7f64.to_radians().tan().powi(2);
        assert!(
            (prior.lean_lambda_1m() / want - 1.0).abs() < 1e-6,
            "{}",
            prior.lean_lambda_1m()
        );
        assert_eq!(free.lean_lambda_1m(), 0.0);
        let base_of = |cfg: &SpearModelConfig, pts: &[Vec4]| {
            let idx: Vec<u32> = (0..pts.len() as u32).collect();
            let m = spear_model(cfg, plane, pts, &idx, 0).unwrap();
            // The kernel's CPU twin on the same points.
            let labels = vec![0u32; pts.len()];
            let mut out = [crate::layout::SpearOut::default()];
            crate::cpu::spear_model::spear_model(&cfg.params(plane, pts.len(), 1), pts, &labels, &mut out);
            for i in 0..3 {
                assert!(
                    (out[0].base[i] as f64 - m.base[i]).abs() < 1e-4,
                    "twin {:?} / {:?}",
                    out[0].base,
                    m.base
                );
            }
            DVec3::from_array(m.base)
        };
        let far = column(2.5, 4, 0.0, &[0.015, 0.008]);
        let truth = DVec3::new(0.0, 0.3, 2.5);
        let (e_free, e_prior) = (
            (base_of(&free, &far) - truth).length(),
            (base_of(&prior, &far) - truth).length(),
        );
        assert!(e_free > 0.010, "plain line: {e_free}");
        assert!(e_prior < 0.75 * e_free, "prior {e_prior} / plain {e_free}");
        let near = column(0.8, 40, 20f64.to_radians(), &[]);
        let moved = (base_of(&free, &near) - base_of(&prior, &near)).length();
        assert!(moved < 5e-4, "near leaning spear moved {moved}");
    }

    /// A top seen against the soil behind counts; a nearer return just above
    /// it, or the image's edge, hides it; `rows` 0 turns the test off.
    #[test]
    fn a_top_is_hidden_by_something_nearer_just_above_it() {
        let mut calib = crate::sim::kinect_v2();
        calib.distortion = Default::default();
        let (w, h) = (calib.width as usize, calib.height as usize);
        // Everything 2.0 m away (z), a spear top at pixel (300, 200), 1.5 m.
        let mut depth = vec![2000u16; w * h];
        let top = [
            (300.0 - calib.cx) * 1.5 / calib.fx,
            (200.0 - calib.cy) * 1.5 / calib.fy,
            1.5,
        ];
        depth[200 * w + 300] = 1500;
        let frame = |d: &Vec<u16>| crate::frame::DepthFrame::new(w as u32, h as u32, d.clone()).unwrap();
        let view = TopView::new(&calib, TopViewConfig { rows: 3, closer: 0.03 });
        assert!(!view.hidden(&frame(&depth), top), "seen against the soil");
        // A leaf 40 mm nearer, three rows up and one column over: hidden.
        let mut leaf = depth.clone();
        leaf[197 * w + 301] = 1460;
        assert!(view.hidden(&frame(&leaf), top));
        // 20 mm nearer is within `closer` (noise, the tip itself): seen.
        let mut tip = depth.clone();
        tip[199 * w + 300] = 1480;
        assert!(!view.hidden(&frame(&tip), top));
        // Four rows up is beyond `rows`: seen; an invalid pixel (0) hides nothing.
        let mut far = depth.clone();
        far[196 * w + 300] = 1000;
        far[199 * w + 299] = 0;
        assert!(!view.hidden(&frame(&far), top));
        // At the top edge of the image, or behind the camera: hidden.
        let edge = [top[0], (1.0 - calib.cy) * 1.5 / calib.fy, 1.5];
        assert!(view.hidden(&frame(&depth), edge));
        assert!(view.hidden(&frame(&depth), [0.0, 0.0, -1.0]));
        // A frame of another size: hidden (no pixel to trust).
        let small = crate::frame::DepthFrame::new(4, 4, vec![0; 16]).unwrap();
        assert!(view.hidden(&small, top));
        // Off.
        let off = TopView::new(&calib, TopViewConfig::default());
        assert!(!off.hidden(&frame(&leaf), top));
    }

    /// Front half of a vertical cylinder of radius 10 mm (axis at x = 0, z = 0.9 in the camera frame; the
    /// soil plane y = 0.3 with the camera above it: plane (0, -1, 0, 0.3)),
    /// plus flying pixels smeared behind it along the optical axis.
    fn spear(flying: bool) -> (Vec<Vec4>, [f64; 4]) {
        let r = 0.01f32;
        let mut pts = Vec::new();
        for k in 0..40 {
            let y = 0.3 - 0.005 * k as f32; // up from the soil (y down in the camera frame)
                                            // Pixels sample the silhouette evenly across it (uniform in x).
            for a in 0..9 {
                let x = r * (-1.0 + a as f32 / 4.0);
                pts.push(Vec4::new(x, y, 0.9 - (r * r - x * x).max(0.0).sqrt(), 1.0));
            }
            if flying {
                pts.push(Vec4::new(r, y, 0.95 + 0.001 * k as f32, 1.0));
            }
        }
        (pts, [0.0, -1.0, 0.0, 0.3])
    }

    /// A short noisy foot whose centroids lean 60° from the normal: with the
    /// lean limit the base drops straight down from q0; without it and without
    /// the lean prior, the line is extended (the thesis).
    #[test]
    fn implausible_lean_drops_the_base_straight_down() {
        let plane = [0.0, -1.0, 0.0, 0.3];
        let mut pts = Vec::new();
        for k in 0..8 {
            let h = 0.002 + 0.004 * k as f32;
            let x = h * 3f32.sqrt(); // tan 60°
            for a in 0..5 {
                pts.push(Vec4::new(x + 0.001 * a as f32, 0.3 - h, 0.9, 1.0));
            }
        }
        let idx: Vec<u32> = (0..pts.len() as u32).collect();
        let cfg = SpearModelConfig {
            surface_correction: false,
            ..Default::default()
        };
        let m = spear_model(&cfg, plane, &pts, &idx, 0).unwrap();
        let q0x = 0.002 * 3f64.sqrt() + 0.002;
        assert!((m.base[0] - q0x).abs() < 0.003, "{m:?}");
        let free = SpearModelConfig {
            max_lean_deg: 90.0,
            lean_prior_deg: 90.0,
            ..cfg
        };
        let e = spear_model(&free, plane, &pts, &idx, 0).unwrap();
        assert!(e.base[0] < q0x - 0.001, "extended line {e:?}");
        assert!((e.base[1] - 0.3).abs() < 1e-9 && (m.base[1] - 0.3).abs() < 1e-9);
    }

    #[test]
    fn cp_filter_removes_points_smeared_behind() {
        let (pts, plane) = spear(true);
        let idx: Vec<u32> = (0..pts.len() as u32).collect();
        let kept = cp_filter(&CpFilterConfig::default(), plane, &pts, &idx);
        assert!(kept.iter().all(|&i| pts[i as usize].z < 0.92), "flying pixels kept");
        assert_eq!(kept.len(), 40 * 9, "every surface point kept");
    }

    #[test]
    fn spear_model_finds_base_top_and_length() {
        let (pts, plane) = spear(false);
        let idx: Vec<u32> = (0..pts.len() as u32).collect();
        let m = spear_model(&SpearModelConfig::default(), plane, &pts, &idx, 0).unwrap();
        assert!(
            (m.base[0]).abs() < 0.002 && (m.base[1] - 0.3).abs() < 1e-6 && (m.base[2] - 0.9).abs() < 0.002,
            "{m:?}"
        );
        assert!((m.z_height - 0.195).abs() < 1e-6, "{m:?}");
        assert!((m.length - 0.195).abs() < 0.005, "{m:?}");
        assert!(m.widths.iter().all(|w| (w - 0.02).abs() < 1e-3), "{m:?}");
        // The thesis' line q1 → q0 finds the same upright base.
        let thesis = SpearModelConfig {
            base_fit_bands: 2,
            max_lean_deg: 90.0,
            ..Default::default()
        };
        let t = spear_model(&thesis, plane, &pts, &idx, 0).unwrap();
        assert!((t.base[0]).abs() < 0.002 && (t.base[2] - 0.9).abs() < 0.002, "{t:?}");
        // A fragment floating above the soil is rejected.
        let high: Vec<u32> = idx.iter().copied().filter(|&i| pts[i as usize].y < 0.2).collect();
        assert!(spear_model(&SpearModelConfig::default(), plane, &pts, &high, 0).is_none());
    }
}

/// Everything the per-frame geometry needs, CPU backend: soil plane, band
/// removal, clusters, CP filter, spear models.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpearPipelineConfig {
    pub soil: crate::soil::SoilConfig,
    pub cluster: crate::cluster::ClusterConfig,
    pub cp_filter: CpFilterConfig,
    pub model: SpearModelConfig,
    /// Skip the CP filter (for comparisons).
    pub no_cp_filter: bool,
}

impl SpearPipelineConfig {
    /// For field frames: far spears show few points (30-60 at 2-3 m), so
    /// clusters of 15 points are kept; the thesis' 100 is for near clouds.
    pub fn for_field(mut self) -> Self {
        self.cluster.min_size = self.cluster.min_size.min(15);
        self
    }
}

/// One frame's spears (camera frame) and the soil plane: the plane is fitted
/// on `cloud`, the spears are modelled from `masked` (the cloud after the
/// detector's box mask; pass `cloud` again when there is none).
///
/// The soil plane and the clusters run on `backend` (GPU kernels or their
/// CPU twins, identical results), each stage with its own submission; the
/// CP filter and the models run on the CPU here. The frame pipelines
/// (`pipeline::FramePipeline`, `gpu::frame::GpuFramePipeline`) are the fast
/// paths; this is their reference and MHM's GPU path.
pub fn observe(
    cfg: &SpearPipelineConfig,
    backend: &crate::pipeline::Backend,
    cloud: &crate::frame::OrganisedCloud,
    masked: &crate::frame::OrganisedCloud,
) -> crate::Result<(Option<[f64; 4]>, Vec<SpearObservation>)> {
    let fit = crate::soil::fit_plane(backend, cfg.soil.method, &cfg.soil, cloud)?;
    let Some(plane) = fit.plane else {
        return Ok((None, Vec::new()));
    };
    let (rest, _) = crate::soil::remove_plane_cpu(plane, cfg.soil.band_below, cfg.soil.band_above, &masked.points);
    // Points below the soil band are not spears.
    let rest: Vec<Vec4> = rest.into_iter().filter(|p| height_above(&plane, *p) > 0.0).collect();
    let clusters = crate::cluster::extract(backend, &cfg.cluster, &rest)?;
    let mut out = Vec::new();
    for (id, c) in clusters.iter().enumerate() {
        let kept = if cfg.no_cp_filter {
            c.clone()
        } else {
            cp_filter(&cfg.cp_filter, plane, &rest, c)
        };
        if let Some(m) = spear_model(&cfg.model, plane, &rest, &kept, id) {
            out.push(m);
        }
    }
    Ok((Some(plane), out))
}
