//! mhm_select: MHM's decision on the device, so that the GPU frame fits the
//! soil plane by MHM in its one submission (thesis section 3.3.4: l_max, the
//! candidate with the largest group, eq. 3.8, and the least-squares plane of
//! its members). Entry points, in order within one submission:
//!   select  — one workgroup: l_max = the largest group of at least 3
//!             samples, the first index on a tie (src/cpu/mhm_group.rs::select);
//!             arms plane_solve (state) with plane[0].p0 = l_max's sample
//!   moments — one invocation per sample: the members' offsets from l_max's
//!             sample summed per workgroup of 256 (plane_fit's `Moments`), which
//!             plane_solve's `solve` turns into the plane
//! CPU twin: src/cpu/mhm_select.rs.
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform MhmParams
//!   @binding(1) normals: array<vec4<f32>> (mhm_normals)
//!   @binding(2) samples: array<vec4<f32>> (mhm_normals)
//!   @binding(3) counts: array<u32> (mhm_group)
//!   @binding(4) best: array<u32> (written: l_max or 0xffffffff, its group size)
//!   @binding(5) plane: array<Hypothesis> (written: plane[0], the solve's origin)
//!   @binding(6) state: PlaneState (written: plane_solve's start)
//!   @binding(7) partials: array<Moments> (written, one per workgroup)
#import common
#import ransac_common
#import plane_state
#import mhm_common
#import moments_reduce

@group(0) @binding(0) var<uniform> params: MhmParams;
@group(0) @binding(1) var<storage, read> normals: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> samples: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> counts: array<u32>;
@group(0) @binding(4) var<storage, read_write> best: array<u32>;
@group(0) @binding(5) var<storage, read_write> plane: array<Hypothesis>;
@group(0) @binding(6) var<storage, read_write> state: PlaneState;
@group(0) @binding(7) var<storage, read_write> partials: array<Moments>;

const NONE: u32 = 0xffffffffu;

var<workgroup> top_count: array<u32, 256>;
var<workgroup> top_index: array<u32, 256>;

@compute @workgroup_size(WG_SIZE)
fn select_main(@builtin(local_invocation_id) lid: vec3<u32>) {
    let n = params.n_cols * params.n_rows;
    let l = lid.x;
    // Thread l: samples l, l + 256, … (at most 65,536 of them: mhm_group's
    // dispatch bounds the samples), the first of its largest.
    var bc = 0u;
    var bi = NONE;
    for (var i = l; i < n; i = i + WG_SIZE) {
        let c = counts[i];
        if c >= 3u && c > bc {
            bc = c;
            bi = i;
        }
    }
    top_count[l] = bc;
    top_index[l] = bi;
    for (var off = WG_SIZE / 2u; off > 0u; off = off / 2u) {
        workgroupBarrier();
        if l < off {
            let oc = top_count[l + off];
            let oi = top_index[l + off];
            if oc > top_count[l] || (oc == top_count[l] && oi < top_index[l]) {
                top_count[l] = oc;
                top_index[l] = oi;
            }
        }
    }
    workgroupBarrier();
    if l != 0u {
        return;
    }
    let b = top_index[0];
    best[0] = b;
    best[1] = top_count[0];
    state.plane = vec4<f32>(0.0, 0.0, 0.0, -1.0);
    state.has_plane = 0u;
    state.running = select(0u, 1u, b != NONE);
    state.inliers = 0u;
    state.hypothesis_inliers = top_count[0];
    if b != NONE {
        var h: Hypothesis;
        h.n = normals[b].xyz;
        h.valid = 1u;
        h.p0 = samples[b].xyz;
        h.t2nn = 0.0;
        h.cost_scale = 0.0;
        h._pad0 = 0u;
        h._pad1 = 0u;
        h._pad2 = 0u;
        plane[0] = h;
    }
}

@compute @workgroup_size(WG_SIZE)
fn moments(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
           @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    let n = params.n_cols * params.n_rows;
    let b = best[0];
    var keep = false;
    var d = vec3<f32>(0.0);
    if i < n && b != NONE {
        let sc = samples[b];
        let sm = samples[i];
        keep = mhm_is_member(params, normals[b], sc, normals[i], sm);
        d = vec3<f32>(sm.x - sc.x, sm.y - sc.y, sm.z - sc.z);
    }
    let m = reduce_moments(lid.x, moment_terms(d, keep));
    if lid.x == 0u {
        partials[wid.x + wid.y * nwg.x] = m;
    }
}
