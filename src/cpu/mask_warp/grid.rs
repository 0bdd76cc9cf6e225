//! [`super::tag`] through a coarse grid over the boxes' extent: each cell
//! lists the boxes (grown by the margin) that reach into it, in index
//! order, so a pixel is tested against those boxes only. The same tag as
//! the loop over every box: a box that holds a pixel is listed in the
//! pixel's cell, because the cell of a coordinate never decreases with it
//! and both are computed by one function.

use glam::{Vec2, Vec4};

/// Cells along the extent's longer side.
const SIDE: f32 = 32.0;

/// Boxes up to which the plain loop is as cheap as the grid.
const FEW: usize = 4;

/// Box entries the grid holds (its buffers are allocated once, so a frame
/// allocates nothing); boxes that need more are tested by the plain loop.
const ENTRIES: usize = 16_384;

/// The grid, rebuilt per frame into buffers that are kept
/// ([`BoxGrid::with_capacity`]; a default grid has no room and always
/// takes the plain loop).
#[derive(Default)]
pub struct BoxGrid {
    /// The extent's low corner, cells per pixel and the grid's size.
    lo: Vec2,
    hi: Vec2,
    inv: f32,
    cols: usize,
    rows: usize,
    /// Per cell: the first entry in `ids` (one more at the end).
    starts: Vec<u32>,
    ids: Vec<u32>,
    cursor: Vec<u32>,
    margin: f32,
    /// Whether the grid is used (more than [`FEW`] boxes, some valid).
    on: bool,
}

impl BoxGrid {
    /// A grid whose buffers are all allocated.
    pub fn with_capacity() -> Self {
        let cells = (SIDE as usize + 3).pow(2) + 1;
        BoxGrid {
            starts: Vec::with_capacity(cells),
            cursor: Vec::with_capacity(cells),
            ids: Vec::with_capacity(ENTRIES),
            ..Default::default()
        }
    }

    /// Build the grid of `boxes` grown by `margin`.
    pub fn build(&mut self, boxes: &[Vec4], margin: f32) {
        self.margin = margin;
        self.starts.clear();
        self.ids.clear();
        let valid = |r: &Vec4| r.z >= r.x && r.w >= r.y;
        // The grown boxes' extent, in the expressions `box_distance` tests.
        let (mut lo, mut hi) = (Vec2::INFINITY, Vec2::NEG_INFINITY);
        for r in boxes.iter().filter(|r| valid(r)) {
            lo = lo.min(Vec2::new(r.x - margin, r.y - margin));
            hi = hi.max(Vec2::new(r.z + margin, r.w + margin));
        }
        let size = hi - lo;
        self.on = boxes.len() > FEW && size.is_finite() && size.x >= 0.0 && size.y >= 0.0;
        if !self.on {
            return;
        }
        (self.lo, self.hi) = (lo, hi);
        self.inv = SIDE / size.max_element().max(1.0);
        self.cols = self.cell(hi.x, lo.x) + 1;
        self.rows = self.cell(hi.y, lo.y) + 1;
        // Count, then place, each box in every cell of its range.
        let cells = self.cols * self.rows;
        if cells + 1 > self.starts.capacity().min(self.cursor.capacity()) {
            self.on = false;
            return;
        }
        self.starts.resize(cells + 1, 0);
        for pass in 0..2 {
            for (b, r) in boxes.iter().enumerate().filter(|(_, r)| valid(r)) {
                let (x0, x1) = (self.cell(r.x - margin, lo.x), self.cell(r.z + margin, lo.x));
                let (y0, y1) = (self.cell(r.y - margin, lo.y), self.cell(r.w + margin, lo.y));
                for y in y0..=y1 {
                    for x in x0..=x1 {
                        let c = y * self.cols + x;
                        if pass == 0 {
                            self.starts[c + 1] += 1;
                        } else {
                            self.ids[self.cursor[c] as usize] = b as u32;
                            self.cursor[c] += 1;
                        }
                    }
                }
            }
            if pass == 0 {
                for c in 0..cells {
                    self.starts[c + 1] += self.starts[c];
                }
                if self.starts[cells] as usize > self.ids.capacity() {
                    self.on = false;
                    return;
                }
                self.ids.resize(self.starts[cells] as usize, 0);
                self.cursor.clear();
                self.cursor.extend_from_slice(&self.starts[..cells]);
            }
        }
    }

    /// The cell of coordinate `c` along an axis whose extent starts at `lo`
    /// (clamped to the grid by the callers' bounds).
    #[inline]
    fn cell(&self, c: f32, lo: f32) -> usize {
        ((c - lo) * self.inv) as usize
    }

    /// [`super::tag`] of RGB pixel `q` among `boxes` (those the grid was
    /// built from, with the same margin).
    #[inline]
    pub fn tag(&self, boxes: &[Vec4], q: Vec2) -> u32 {
        if !self.on {
            return super::tag(boxes, q, self.margin);
        }
        // Outside the extent (or NaN) no box holds q.
        if !(q.x >= self.lo.x && q.x <= self.hi.x && q.y >= self.lo.y && q.y <= self.hi.y) {
            return 0;
        }
        let (x, y) = (self.cell(q.x, self.lo.x), self.cell(q.y, self.lo.y));
        let c = y.min(self.rows - 1) * self.cols + x.min(self.cols - 1);
        let ids = &self.ids[self.starts[c] as usize..self.starts[c + 1] as usize];
        let mut best = (0u32, f32::INFINITY);
        for &b in ids {
            if let Some(d) = super::box_distance(boxes[b as usize], q, self.margin) {
                if d < best.1 {
                    best = (b + 1, d);
                }
            }
        }
        best.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::uniform;

    /// Pixels inside, outside, on every grown edge and NaN, against boxes
    /// that overlap, nest, degenerate and share centres: the grid's tag is
    /// the loop's, with few boxes and with many.
    #[test]
    fn the_grid_tags_every_pixel_as_the_loop_does() {
        let mut grid = BoxGrid::with_capacity();
        let mut k = 0u64;
        let mut u = |lo: f64, hi: f64| {
            k += 1;
            (lo + (hi - lo) * uniform(7, k)) as f32
        };
        for (trial, n) in [0, 1, 3, 5, 12, 40, 60].into_iter().cycle().take(35).enumerate() {
            let margin = [0.0, 4.0, 2.5, -1.0][trial % 4];
            let mut boxes: Vec<Vec4> = (0..n)
                .map(|_| {
                    let (x, y) = (u(0.0, 1900.0), u(0.0, 1060.0));
                    Vec4::new(x, y, x + u(0.0, 300.0), y + u(0.0, 500.0))
                })
                .collect();
            if n == 60 {
                // Boxes over the whole image: more entries than the grid
                // holds, so the loop tags them.
                boxes
                    .iter_mut()
                    .for_each(|b| *b = Vec4::new(u(0.0, 10.0), 0.0, 1910.0, 1070.0));
            }
            if n > 3 {
                boxes[1] = Vec4::new(500.0, 500.0, 400.0, 600.0); // degenerate
                boxes[2] = boxes[0]; // a twin: the first index wins
                boxes[3] = Vec4::new(f32::NAN, 0.0, 10.0, 10.0);
            }
            grid.build(&boxes, margin);
            assert_eq!(grid.on, n > FEW && n != 60, "{n} boxes");
            let mut queries: Vec<Vec2> = (0..2000)
                .map(|_| Vec2::new(u(-50.0, 2000.0), u(-50.0, 1200.0)))
                .collect();
            for r in &boxes {
                for (x, y) in [
                    (r.x - margin, r.y),
                    (r.z + margin, r.w + margin),
                    (r.x, r.y - margin),
                    (r.z, r.w),
                ] {
                    queries.extend([Vec2::new(x, y), Vec2::new(x.next_down(), y), Vec2::new(x, y.next_up())]);
                }
            }
            queries.extend([
                Vec2::NAN,
                Vec2::new(f32::NAN, 10.0),
                Vec2::splat(-1e30),
                Vec2::splat(f32::INFINITY),
            ]);
            for q in queries {
                assert_eq!(
                    grid.tag(&boxes, q),
                    crate::cpu::mask_warp::tag(&boxes, q, margin),
                    "{q} among {n} boxes, margin {margin}"
                );
            }
        }
    }
}
