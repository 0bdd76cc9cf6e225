//! A small PNG line-plot writer for the eval commands' figures (no plotting
//! dependency): panels with axes, ticks, labels in a 3x5 pixel font, and
//! legends.

use std::path::Path;

use crate::error::{Error, Result};

/// One line of a panel.
pub struct Series {
    pub label: String,
    pub color: [u8; 3],
    pub dashed: bool,
    /// Drawn at each point.
    pub marker: Marker,
    /// Without a line between the points (markers only).
    pub no_line: bool,
    pub points: Vec<(f64, f64)>,
}

/// A point marker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Marker {
    None,
    /// A filled 7x7 square.
    Square,
    /// A 9x9 diagonal cross.
    Cross,
}

/// One panel: title, axis labels, series.
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// The y axis' top (from 0); `None`: from the data.
    pub y_max: Option<f64>,
    pub series: Vec<Series>,
}

const GLYPHS: &[(char, [u8; 5])] = &[
    ('0', [7, 5, 5, 5, 7]),
    ('1', [2, 6, 2, 2, 7]),
    ('2', [7, 1, 7, 4, 7]),
    ('3', [7, 1, 7, 1, 7]),
    ('4', [5, 5, 7, 1, 1]),
    ('5', [7, 4, 7, 1, 7]),
    ('6', [7, 4, 7, 5, 7]),
    ('7', [7, 1, 1, 2, 2]),
    ('8', [7, 5, 7, 5, 7]),
    ('9', [7, 5, 7, 1, 7]),
    ('.', [0, 0, 0, 0, 2]),
    ('-', [0, 0, 7, 0, 0]),
    ('=', [0, 7, 0, 7, 0]),
    ('(', [1, 2, 2, 2, 1]),
    (')', [4, 2, 2, 2, 4]),
    (':', [0, 2, 0, 2, 0]),
    ('/', [1, 1, 2, 4, 4]),
    (',', [0, 0, 0, 2, 4]),
    (' ', [0, 0, 0, 0, 0]),
    ('%', [5, 1, 2, 4, 5]),
    ('A', [2, 5, 7, 5, 5]),
    ('B', [6, 5, 6, 5, 6]),
    ('C', [7, 4, 4, 4, 7]),
    ('D', [6, 5, 5, 5, 6]),
    ('E', [7, 4, 6, 4, 7]),
    ('F', [7, 4, 6, 4, 4]),
    ('G', [7, 4, 5, 5, 7]),
    ('H', [5, 5, 7, 5, 5]),
    ('I', [7, 2, 2, 2, 7]),
    ('J', [1, 1, 1, 5, 7]),
    ('K', [5, 5, 6, 5, 5]),
    ('L', [4, 4, 4, 4, 7]),
    ('M', [5, 7, 7, 5, 5]),
    ('N', [6, 5, 5, 5, 5]),
    ('O', [7, 5, 5, 5, 7]),
    ('P', [7, 5, 7, 4, 4]),
    ('Q', [7, 5, 5, 7, 1]),
    ('R', [7, 5, 6, 5, 5]),
    ('S', [7, 4, 7, 1, 7]),
    ('T', [7, 2, 2, 2, 2]),
    ('U', [5, 5, 5, 5, 7]),
    ('V', [5, 5, 5, 5, 2]),
    ('W', [5, 5, 7, 7, 5]),
    ('X', [5, 5, 2, 5, 5]),
    ('Y', [5, 5, 2, 2, 2]),
    ('Z', [7, 1, 2, 4, 7]),
];

struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let o = (y as usize * self.w + x as usize) * 3;
            self.px[o..o + 3].copy_from_slice(&c);
        }
    }

    fn line(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: [u8; 3], dashed: bool) {
        let n = (x1 - x0).abs().max((y1 - y0).abs()).max(1);
        for i in 0..=n {
            if dashed && (i / 4) % 2 == 1 {
                continue;
            }
            let x = x0 + (x1 - x0) * i / n;
            let y = y0 + (y1 - y0) * i / n;
            self.put(x, y, c);
            self.put(x, y + 1, c);
        }
    }

    fn marker(&mut self, (x, y): (i64, i64), m: Marker, c: [u8; 3]) {
        match m {
            Marker::None => {}
            Marker::Square => {
                for dy in -3..=3 {
                    for dx in -3..=3 {
                        self.put(x + dx, y + dy, c);
                    }
                }
            }
            Marker::Cross => {
                for d in -4..=4 {
                    for w in 0..2 {
                        self.put(x + d + w, y + d, c);
                        self.put(x + d + w, y - d, c);
                    }
                }
            }
        }
    }

    /// Text at (x, y), scale 2 (6x10 pixel glyphs).
    fn text(&mut self, x: i64, y: i64, s: &str, c: [u8; 3]) {
        for (k, ch) in s.to_ascii_uppercase().chars().enumerate() {
            let rows = GLYPHS.iter().find(|(g, _)| *g == ch).map_or([0; 5], |(_, r)| *r);
            for (r, bits) in rows.iter().enumerate() {
                for b in 0..3 {
                    if bits & (4 >> b) != 0 {
                        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            self.put(x + k as i64 * 8 + b * 2 + dx, y + r as i64 * 2 + dy, c);
                        }
                    }
                }
            }
        }
    }
}

/// Write panels side by side into one PNG.
/// The smallest of 1, 2, 2.5, 5 x 10^k at least `raw` (k integer), and the
/// decimals that print it exactly.
fn nice_step(raw: f64) -> (f64, usize) {
    let raw = if raw.is_finite() && raw > 0.0 { raw } else { 1.0 };
    let k = raw.log10().floor();
    let base = 10f64.powf(k);
    let m = [1.0, 2.0, 2.5, 5.0, 10.0]
        .into_iter()
        .find(|m| m * base >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0);
    let step = m * base;
    let mut dec = 0usize;
    while dec < 6 && ((step * 10f64.powi(dec as i32)).round() - step * 10f64.powi(dec as i32)).abs() > 1e-6 {
        dec += 1;
    }
    (step, dec)
}

pub fn write_panels(path: &Path, panels: &[Panel]) -> Result<()> {
    let (pw, ph) = (560usize, 420usize);
    let mut cv = Canvas {
        w: pw * panels.len().max(1),
        h: ph,
        px: vec![255; pw * panels.len().max(1) * ph * 3],
    };
    let black = [0, 0, 0];
    for (k, p) in panels.iter().enumerate() {
        let ox = (k * pw) as i64;
        let (l, r, t, b) = (ox + 70, ox + pw as i64 - 170, 40i64, ph as i64 - 50);
        let pts = p.series.iter().flat_map(|s| s.points.iter());
        let (mut x0, mut x1, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, 0f64);
        for &(x, y) in pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            if y.is_finite() {
                y1 = y1.max(y);
            }
        }
        if !x0.is_finite() {
            (x0, x1) = (0.0, 1.0);
        }
        if x1 <= x0 {
            x1 = x0 + 1.0;
        }
        // Four y ticks at a round step (of the fixed top, or over the data);
        // x ticks at a round step over the data's range.
        let y1 = match p.y_max {
            Some(m) if m > 0.0 && m.is_finite() => m,
            _ => y1 * 1.05,
        };
        let (ystep, ydec) = nice_step(if y1 > 0.0 { y1 / 4.0 } else { 0.25 });
        let y1 = 4.0 * ystep;
        let map = |x: f64, y: f64| {
            (
                l + ((x - x0) / (x1 - x0) * (r - l) as f64) as i64,
                b - ((y / y1).clamp(0.0, 1.2) * (b - t) as f64) as i64,
            )
        };
        cv.line((l, b), (r, b), black, false);
        cv.line((l, b), (l, t), black, false);
        for i in 0..=4 {
            let yv = y1 * i as f64 / 4.0;
            let (_, yy) = map(x0, yv);
            cv.line((l - 4, yy), (l, yy), black, false);
            cv.text(ox + 4, yy - 4, &format!("{yv:.ydec$}"), black);
        }
        let (xstep, xdec) = nice_step((x1 - x0) / 8.0);
        let first = (x0 / xstep - 1e-9).ceil() as i64;
        let last = (x1 / xstep + 1e-9).floor() as i64;
        for i in first..=last {
            let xv = i as f64 * xstep;
            let (xx, _) = map(xv, 0.0);
            cv.line((xx, b), (xx, b + 4), black, false);
            cv.text(xx - 4, b + 8, &format!("{xv:.xdec$}"), black);
        }
        cv.text(l, 12, &p.title, black);
        cv.text((l + r) / 2 - 20, b + 28, &p.x_label, black);
        cv.text(ox + 4, t - 22, &p.y_label, black);
        for (si, s) in p.series.iter().enumerate() {
            for w in s.points.windows(2) {
                if !s.no_line && w[0].1.is_finite() && w[1].1.is_finite() {
                    cv.line(map(w[0].0, w[0].1), map(w[1].0, w[1].1), s.color, s.dashed);
                }
            }
            for &(x, y) in s.points.iter().filter(|p| p.1.is_finite()) {
                cv.marker(map(x, y), s.marker, s.color);
            }
            let ly = t + 14 * si as i64;
            if !s.no_line {
                cv.line((r + 10, ly + 4), (r + 30, ly + 4), s.color, s.dashed);
            }
            cv.marker((r + 20, ly + 4), s.marker, s.color);
            cv.text(r + 36, ly, &s.label, black);
        }
    }
    let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), cv.w as u32, cv.h as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut wr = enc
        .write_header()
        .map_err(|e| Error::format(path, format!("PNG: {e}")))?;
    wr.write_image_data(&cv.px)
        .map_err(|e| Error::format(path, format!("PNG: {e}")))
}

#[cfg(test)]
mod y_axis_tests {
    use super::*;

    fn pixel(path: &Path, x: usize, y: usize) -> [u8; 3] {
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        let o = (y * info.width as usize + x) * 3;
        [buf[o], buf[o + 1], buf[o + 2]]
    }

    #[test]
    fn a_fixed_top_places_points_against_it() {
        let dir = tempfile::tempdir().unwrap();
        let red = [200, 0, 0];
        for (y_max, y_px) in [(Some(1.0), 304), (None, 205)] {
            let p = dir.path().join("p.png");
            let panel = Panel {
                title: String::new(),
                x_label: String::new(),
                y_label: String::new(),
                y_max,
                series: vec![Series {
                    label: String::new(),
                    color: red,
                    dashed: false,
                    marker: Marker::Square,
                    no_line: true,
                    points: vec![(0.0, 0.2), (1.0, 0.2)],
                }],
            };
            write_panels(&p, &[panel]).unwrap();
            // The axes run from (70, 370) to (390, 40); y = 0.2 of a top of 1.0, or of 0.4 (the data's).
            assert_eq!(pixel(&p, 72, y_px), red, "{y_max:?}");
            assert_eq!(pixel(&p, 230, y_px), [255; 3], "no line between the markers");
        }
    }
}

#[cfg(test)]
mod tick_tests {
    #[test]
    fn round_steps() {
        assert_eq!(super::nice_step(0.26), (0.5, 1));
        assert_eq!(super::nice_step(0.25), (0.25, 2));
        assert_eq!(super::nice_step(0.05), (0.05, 2));
        assert_eq!(super::nice_step(0.75), (1.0, 0));
        assert_eq!(super::nice_step(3.0), (5.0, 0));
    }
}
