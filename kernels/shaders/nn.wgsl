// Nearest neighbours by a spatial hash: target points are counted into hashed grid cells,
// the counts prefix-summed and the point indices scattered cell by cell (a counting sort on
// the device); each query then searches shells of cells around its own (Chebyshev distance
// 0, 1, … up to `shells`, whose reach covers the radius) for the nearest target within the
// radius, and stops after the first shell that leaves no closer target possible. Hashing
// bounds memory by the point count, not by the extent; shells keep a wide radius (ICP's
// coarse levels) from scanning thousands of candidates when the nearest is close.
// CPU mirror: kernels/src/nn/cpu.rs.

struct GridParams {
    origin_cell: vec4<f32>,  // grid origin xyz (mm), cell side (mm)
    sizes: vec4<u32>,        // target count, table size (a power of two), query count, scan chunk
    rot0: vec4<f32>,         // the queries' transform into the targets' frame: rotation rows,
    rot1: vec4<f32>,         // translation in w (mm)
    rot2: vec4<f32>,
    limits: vec4<f32>,       // radius² (mm²), unused ×3
    search: vec4<u32>,       // shells, query stride (only every stride-th query is matched), unused ×2
}

@group(0) @binding(0) var<uniform> gp: GridParams;
@group(0) @binding(1) var<storage, read> grid_points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> cell_counts: array<atomic<u32>>;
@group(0) @binding(3) var<storage, read_write> cell_start: array<u32>;
@group(0) @binding(4) var<storage, read_write> sorted_index: array<u32>;
@group(0) @binding(5) var<storage, read> queries: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> nearest: array<vec2<u32>>;

// Invocations per workgroup; the host dispatches up to 65,535 groups along x, then along y.
const WORKGROUP_SIZE: u32 = 64u;
// The index of "no target within the radius".
const NO_MATCH: u32 = 0xffffffffu;
// A shell's reach is shrunk by this share against f32 rounding at cell boundaries.
const REACH_MARGIN: f32 = 1e-5;
// Hash multipliers of the cell coordinates (Teschner et al. 2003).
const HASH_X: u32 = 73856093u;
const HASH_Y: u32 = 19349663u;
const HASH_Z: u32 = 83492791u;

fn cell_of(p: vec3<f32>) -> vec3<i32> {
    return vec3<i32>(floor((p - gp.origin_cell.xyz) / gp.origin_cell.w));
}

fn bucket(c: vec3<i32>) -> u32 {
    let h = (bitcast<u32>(c.x) * HASH_X) ^ (bitcast<u32>(c.y) * HASH_Y) ^ (bitcast<u32>(c.z) * HASH_Z);
    return h & (gp.sizes.y - 1u);
}

fn invocation(id: vec3<u32>, n: vec3<u32>) -> u32 {
    return id.x + id.y * n.x * WORKGROUP_SIZE;
}

// Zeroes the table's counts (table size + 1 entries).
@compute @workgroup_size(WORKGROUP_SIZE)
fn grid_clear(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) n: vec3<u32>) {
    let i = invocation(id, n);
    if (i <= gp.sizes.y) { atomicStore(&cell_counts[i], 0u); }
}

// Counts every valid target (w > 0) into its cell's bucket.
@compute @workgroup_size(WORKGROUP_SIZE)
fn grid_count(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) n: vec3<u32>) {
    let i = invocation(id, n);
    if (i >= gp.sizes.x) { return; }
    let p = grid_points[i];
    if (p.w > 0.0) { atomicAdd(&cell_counts[bucket(cell_of(p.xyz))], 1u); }
}

var<workgroup> chunk_sums: array<u32, WORKGROUP_SIZE>;

// Exclusive prefix sum of the counts into cell_start (table size + 1 entries, the last the
// total), by one workgroup: each invocation sums a chunk of sizes.w buckets, one invocation
// scans the chunk sums, each then writes its chunk's starts.
@compute @workgroup_size(WORKGROUP_SIZE)
fn grid_scan(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let chunk = gp.sizes.w;
    let table = gp.sizes.y;
    let first = lid.x * chunk;
    var sum = 0u;
    if (wid.x == 0u && wid.y == 0u) {
        for (var k = first; k < min(first + chunk, table); k++) {
            sum += atomicLoad(&cell_counts[k]);
        }
    }
    chunk_sums[lid.x] = sum;
    workgroupBarrier();
    if (lid.x == 0u) {
        var running = 0u;
        for (var t = 0u; t < WORKGROUP_SIZE; t++) {
            let s = chunk_sums[t];
            chunk_sums[t] = running;
            running += s;
        }
    }
    workgroupBarrier();
    if (wid.x == 0u && wid.y == 0u) {
        var start = chunk_sums[lid.x];
        for (var k = first; k < min(first + chunk, table); k++) {
            cell_start[k] = start;
            start += atomicLoad(&cell_counts[k]);
        }
        if (lid.x == WORKGROUP_SIZE - 1u) { cell_start[table] = start; }
    }
}

// Places every valid target's index in its bucket's range (the counts cleared again first:
// they serve as the buckets' fill cursors).
@compute @workgroup_size(WORKGROUP_SIZE)
fn grid_scatter(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) n: vec3<u32>) {
    let i = invocation(id, n);
    if (i >= gp.sizes.x) { return; }
    let p = grid_points[i];
    if (p.w > 0.0) {
        let b = bucket(cell_of(p.xyz));
        sorted_index[cell_start[b] + atomicAdd(&cell_counts[b], 1u)] = i;
    }
}

// For each valid query (w > 0) whose index is a multiple of the stride, moved by the transform:
// the nearest target within the radius (ties to the lower index) and the squared distance's
// bits, or NO_MATCH.
@compute @workgroup_size(WORKGROUP_SIZE)
fn nn_query(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) n: vec3<u32>) {
    let i = invocation(id, n);
    if (i >= gp.sizes.z) { return; }
    let q = queries[i];
    var best = NO_MATCH;
    var best_d2 = gp.limits.x;
    if (q.w > 0.0 && i % gp.search.y == 0u) {
        let p = vec3<f32>(
            dot(gp.rot0.xyz, q.xyz) + gp.rot0.w,
            dot(gp.rot1.xyz, q.xyz) + gp.rot1.w,
            dot(gp.rot2.xyz, q.xyz) + gp.rot2.w,
        );
        let c = cell_of(p);
        let shells = i32(gp.search.x);
        for (var k = 0; k <= shells; k++) {
            // The cells at Chebyshev distance k: whole rows on the two faces in z and y, the
            // two ends of each row elsewhere.
            for (var dz = -k; dz <= k; dz++) {
                for (var dy = -k; dy <= k; dy++) {
                    let face = abs(dz) == k || abs(dy) == k;
                    var dx = -k;
                    loop {
                        let b = bucket(c + vec3<i32>(dx, dy, dz));
                        for (var s = cell_start[b]; s < cell_start[b + 1u]; s++) {
                            let t = sorted_index[s];
                            let d = grid_points[t].xyz - p;
                            let d2 = dot(d, d);
                            if (d2 < best_d2 || (d2 == best_d2 && t < best)) {
                                best = t;
                                best_d2 = d2;
                            }
                        }
                        if (face || k == 0) { dx += 1; } else { dx += 2 * k; }
                        if (dx > k) { break; }
                    }
                }
            }
            // Every target not yet seen is at least k cells away.
            let reach = f32(k) * gp.origin_cell.w * (1.0 - REACH_MARGIN);
            if (best != NO_MATCH && best_d2 < reach * reach) { break; }
        }
    }
    nearest[i] = vec2<u32>(best, bitcast<u32>(best_d2));
}
