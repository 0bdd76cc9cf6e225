//! ransac_score: every hypothesis scored on the same points — all of them,
//! or a seeded subsample — counting inliers (thesis eq. 3.33) and the
//! quantised MSAC cost with integer atomics (so the totals do not depend on
//! the order the GPU runs in); then `select` picks the best hypothesis (most
//! inliers, then lowest cost, then lowest index) and copies it to `plane`.
//! CPU twin: src/cpu/ransac_score.rs.
//!
//! Grid of `score`: x over the scored points (256 per workgroup), y over hypotheses.
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform RansacParams
//!   @binding(1) points: array<vec4<f32>>
//!   @binding(2) hypotheses: array<Hypothesis>
//!   @binding(3) counts: array<atomic<u32>> (zeroed by the host)
//!   @binding(4) costs: array<atomic<u32>> (zeroed by the host)
//!   @binding(5) best: array<u32> (select: index or 0xffffffff, count, cost)
//!   @binding(6) plane: array<Hypothesis> (select: the winner, for plane_fit)
#import common
#import ransac_common

@group(0) @binding(0) var<uniform> params: RansacParams;
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> hypotheses: array<Hypothesis>;
@group(0) @binding(3) var<storage, read_write> counts: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> costs: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read_write> best: array<u32>;
@group(0) @binding(6) var<storage, read_write> plane: array<Hypothesis>;

var<workgroup> wg_count: atomic<u32>;
var<workgroup> wg_cost: atomic<u32>;

fn scored_points() -> u32 {
    if params.n_samples == 0u || params.n_samples >= params.n_points {
        return params.n_points;
    }
    return params.n_samples;
}

fn sample_index(j: u32) -> u32 {
    if scored_points() == params.n_points {
        return j;
    }
    return hash3(params.seed ^ 0x5ca1ab1eu, j, 7u) % params.n_points;
}

@compute @workgroup_size(WG_SIZE)
fn score(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let h = wid.y;
    if lid.x == 0u {
        atomicStore(&wg_count, 0u);
        atomicStore(&wg_cost, 0u);
    }
    workgroupBarrier();
    let hyp = hypotheses[h];
    if hyp.valid != 0u {
        // Points base, base + WG_SIZE, ...: SCORE_PER of them, summed here
        // (u32 sums wrap as the atomics do), then one atomic each.
        let m = scored_points();
        let base = wid.x * WG_SIZE * SCORE_PER + lid.x;
        var count = 0u;
        var cost = 0u;
        for (var k = 0u; k < SCORE_PER; k = k + 1u) {
            let j = base + k * WG_SIZE;
            if j < m {
                let r = inlier_test(hyp, points[sample_index(j)].xyz);
                count = count + r.x;
                cost = cost + r.y;
            }
        }
        atomicAdd(&wg_count, count);
        atomicAdd(&wg_cost, cost);
    }
    workgroupBarrier();
    if lid.x == 0u && hyp.valid != 0u {
        atomicAdd(&counts[h], atomicLoad(&wg_count));
        atomicAdd(&costs[h], atomicLoad(&wg_cost));
    }
}

var<workgroup> wg_best: array<u32, 256>;

/// Is hypothesis a better than b?
fn better(a: u32, b: u32) -> bool {
    if b == 0xffffffffu {
        return true;
    }
    let ca = atomicLoad(&counts[a]);
    let cb = atomicLoad(&counts[b]);
    if ca != cb {
        return ca > cb;
    }
    let sa = atomicLoad(&costs[a]);
    let sb = atomicLoad(&costs[b]);
    if sa != sb {
        return sa < sb;
    }
    return a < b;
}

/// One workgroup.
@compute @workgroup_size(WG_SIZE)
fn select_best(@builtin(local_invocation_id) lid: vec3<u32>) {
    var b = 0xffffffffu;
    for (var h = lid.x; h < params.n_hypotheses; h = h + WG_SIZE) {
        if hypotheses[h].valid != 0u && better(h, b) {
            b = h;
        }
    }
    wg_best[lid.x] = b;
    for (var off = WG_SIZE / 2u; off > 0u; off = off / 2u) {
        workgroupBarrier();
        if lid.x < off {
            let o = wg_best[lid.x + off];
            if o != 0xffffffffu && better(o, wg_best[lid.x]) {
                wg_best[lid.x] = o;
            }
        }
    }
    workgroupBarrier();
    if lid.x == 0u {
        let w = wg_best[0];
        best[0] = w;
        if w != 0xffffffffu {
            best[1] = atomicLoad(&counts[w]);
            best[2] = atomicLoad(&costs[w]);
            plane[0] = hypotheses[w];
        } else {
            best[1] = 0u;
            best[2] = 0u;
        }
    }
}
