//! compact.wgsl: the deterministic three-pass stream compaction shared by
//! plane_filter, residual and cluster_select (`#import compact`): per
//! workgroup a Hillis-Steele scan of 0/1 flags in `wg_flags`, then one
//! workgroup turns the per-group counts into exclusive offsets, then each
//! kept item goes to its group's offset plus its rank (so the output keeps
//! input order and equals the CPU twins' lists).
//!
//! The one-workgroup middle pass runs `workgroup_exclusive` over chunks of
//! the importer's per-group counts (see plane_filter's `scan`).
#import common

var<workgroup> wg_flags: array<u32, 256>;

/// A workgroup's index in a 1-D kernel's 2-D grid (`linear_index`'s rows).
fn group_id(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}

/// Inclusive scan of wg_flags across the workgroup (Hillis-Steele).
fn scan_flags(l: u32) {
    for (var off = 1u; off < WG_SIZE; off = off * 2u) {
        workgroupBarrier();
        var v = wg_flags[l];
        if l >= off {
            v = v + wg_flags[l - off];
        }
        workgroupBarrier();
        wg_flags[l] = v;
    }
    workgroupBarrier();
}

/// Exclusive prefix of each invocation's `s` across the workgroup (x) and
/// their total (y, the same in every invocation).
fn workgroup_exclusive(l: u32, s: u32) -> vec2<u32> {
    wg_flags[l] = s;
    scan_flags(l);
    return vec2<u32>(wg_flags[l] - s, wg_flags[WG_SIZE - 1u]);
}
