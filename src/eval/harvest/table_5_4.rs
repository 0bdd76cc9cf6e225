//! The thesis' Table 5.4 (2020 field trials of AHR-2, thesis lines
//! 7937-7965): entries, precision and recall per ground speed for each
//! perspective, to print and draw beside ours.

/// One row: speed (m/s), entries, precision, recall.
pub type Row = (f64, usize, f64, f64);

/// All Detections (lines 7941-7945).
pub const ALL_DETECTIONS: [Row; 3] = [
    (0.3, 257, 0.830, 0.549),
    (0.5, 252, 0.843, 0.461),
    (0.7, 252, 0.889, 0.471),
];
/// Targets Only (lines 7951-7955).
pub const TARGETS_ONLY: [Row; 3] = [
    (0.3, 96, 0.745, 0.972),
    (0.5, 85, 0.759, 0.969),
    (0.7, 92, 0.872, 0.925),
];
/// Harvests (lines 7961-7965).
pub const HARVESTS: [Row; 3] = [
    (0.3, 79, 0.872, 0.459),
    (0.5, 66, 0.957, 0.338),
    (0.7, 86, 0.905, 0.226),
];

/// The three perspectives, in Table 5.4's order.
pub const PERSPECTIVES: [(&str, [Row; 3]); 3] = [
    ("All Detections", ALL_DETECTIONS),
    ("Targets Only", TARGETS_ONLY),
    ("Harvests", HARVESTS),
];

/// The thesis' row of `table` at `speed`, if it measured that speed.
pub fn at(table: &[Row; 3], speed: f64) -> Option<Row> {
    table.iter().copied().find(|r| (r.0 - speed).abs() < 1e-9)
}
