//! Each component's root and size from the clustering's voxels, in time
//! proportional to the voxels (plus the points of voxels that are not
//! compact) rather than to the points: a compact voxel's points all carry
//! its root, so it adds its count at once.

use super::voxel_grid::{Buckets, EMPTY};

/// The components of the last run: `(root, size)` in no set order, roots
/// being the smallest point index of each. `size` is a scratch array as
/// long as the points, written only at roots.
#[derive(Default)]
pub(crate) struct Components {
    pub(crate) list: Vec<(u32, u32)>,
    size: Vec<u32>,
}

impl Components {
    pub(crate) fn reserve(&mut self, n: usize) {
        self.list.reserve(n.saturating_sub(self.list.len()));
        if self.size.len() < n {
            self.size.resize(n, 0);
        }
    }

    /// From the voxels `head`, each compact voxel's root `roots` (EMPTY for
    /// one that is not compact) and the points' `labels`.
    pub(crate) fn find(&mut self, head: &Buckets, roots: &[u32], labels: &[u32]) {
        let n = labels.len();
        self.reserve(n);
        let size = &mut self.size;
        // Points of voxels that are not compact, one by one (none in a
        // cloud of narrow voxels).
        let loose = roots.contains(&EMPTY);
        let loose_points = || (0..n).filter(|&i| roots[head.voxel_of[i] as usize] == EMPTY);
        for &r in roots.iter().filter(|&&r| r != EMPTY) {
            size[r as usize] = 0;
        }
        if loose {
            for i in loose_points() {
                size[labels[i] as usize] = 0;
            }
        }
        for (v, &r) in roots.iter().enumerate().filter(|&(_, &r)| r != EMPTY) {
            size[r as usize] += head.count[v];
        }
        if loose {
            for i in loose_points() {
                size[labels[i] as usize] += 1;
            }
        }
        // Each root once: the compact voxel whose first point it is, or a
        // loose point that is its own label.
        self.list.clear();
        for (v, &r) in roots.iter().enumerate() {
            if r != EMPTY && r == head.first[v] {
                self.list.push((r, size[r as usize]));
            }
        }
        if loose {
            for i in loose_points() {
                if labels[i] == i as u32 {
                    self.list.push((i as u32, size[i]));
                }
            }
        }
    }
}
