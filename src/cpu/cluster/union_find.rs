//! Lock-free union-find over atomics, the CPU twin of `shaders/cluster.wgsl`'s:
//! roots at the smallest index, so labels are the same on both backends.

use std::sync::atomic::{AtomicU32, Ordering};

/// Root of `x`, halving the path on the way. A plain store suffices for
/// the halving: `x` is no root, so no `union` writes `parent[x]`, and any
/// ancestor is a valid parent whichever of two racing finds writes last.
pub(crate) fn find(parent: &[AtomicU32], mut x: u32) -> u32 {
    loop {
        let p = parent[x as usize].load(Ordering::Relaxed);
        if p == x {
            return x;
        }
        let g = parent[p as usize].load(Ordering::Relaxed);
        if g != p {
            parent[x as usize].store(g, Ordering::Relaxed);
        }
        x = g;
    }
}

/// Lock-free union by smallest root (the shader's `union`).
pub(crate) fn union(parent: &[AtomicU32], a: u32, b: u32) {
    let (mut ra, mut rb) = (find(parent, a), find(parent, b));
    while ra != rb {
        let (hi, lo) = (ra.max(rb), ra.min(rb));
        match parent[hi as usize].compare_exchange_weak(hi, lo, Ordering::AcqRel, Ordering::Relaxed) {
            Ok(_) => return,
            Err(_) => {
                ra = find(parent, hi);
                rb = find(parent, lo);
            }
        }
    }
}
