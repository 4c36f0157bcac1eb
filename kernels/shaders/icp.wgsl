// ICP's normal equations: for every source point matched by nn.wgsl, its residuals and their
// Jacobian in the increment (ω, v) — a rotation ω about a centre c, then a translation v —
// weighted by Tukey's biweight, summed per workgroup into JᵀWJ (upper triangle, 21), JᵀWr (6),
// ΣWr², Σr², ΣW and the match count; the host adds the workgroups' sums in f64 and solves.
// Point to plane: r = n·(p′ − q), J = [(p′ − c) × n, n]. Point to point: the same three times,
// with n the axes, weighted by the distance |p′ − q|. CPU mirror: kernels/src/icp/cpu.rs.

struct IcpParams {
    rot0: vec4<f32>,    // the source's transform into the target frame: rotation rows,
    rot1: vec4<f32>,    // translation in w (mm)
    rot2: vec4<f32>,
    centre: vec4<f32>,  // xyz: the rotation centre c (mm); w: Tukey's scale (mm)
    info: vec4<u32>,    // source count, metric (METRIC_*), unused ×2
}

@group(0) @binding(0) var<uniform> ip: IcpParams;
@group(0) @binding(1) var<storage, read> source_points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> target_points: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> target_normals: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> matches: array<vec2<u32>>;
@group(0) @binding(5) var<storage, read_write> partial_sums: array<f32>;

// Invocations per workgroup; the host dispatches up to 65,535 groups along x, then along y.
const WORKGROUP_SIZE: u32 = 64u;
// Sums per workgroup in partial_sums (SUMS used, padded).
const SUMS_STRIDE: u32 = 32u;
const SUMS: u32 = 31u;
const METRIC_PLANE: u32 = 0u;
const METRIC_POINT: u32 = 1u;
const NO_MATCH: u32 = 0xffffffffu;

var<workgroup> acc: array<array<f32, SUMS>, WORKGROUP_SIZE>;

// Tukey's biweight of a residual r at scale k: (1 − (r/k)²)² inside, 0 outside.
fn tukey(r: f32, k: f32) -> f32 {
    let u = r / k;
    if (abs(u) >= 1.0) { return 0.0; }
    let s = 1.0 - u * u;
    return s * s;
}

// Adds one residual row (Jacobian j0 = rotation part, j1 = translation part) with weight w.
fn add_row(lid: u32, j0: vec3<f32>, j1: vec3<f32>, r: f32, w: f32) {
    let j = array<f32, 6>(j0.x, j0.y, j0.z, j1.x, j1.y, j1.z);
    var k = 0u;
    for (var a = 0u; a < 6u; a++) {
        for (var b = a; b < 6u; b++) {
            acc[lid][k] += w * j[a] * j[b];
            k++;
        }
    }
    for (var a = 0u; a < 6u; a++) {
        acc[lid][21u + a] += w * j[a] * r;
    }
    acc[lid][27u] += w * r * r;
    acc[lid][28u] += r * r;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn icp_reduce(
    @builtin(global_invocation_id) id: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) n: vec3<u32>,
) {
    let l = lid.x;
    for (var k = 0u; k < SUMS; k++) { acc[l][k] = 0.0; }
    let i = id.x + id.y * n.x * WORKGROUP_SIZE;
    if (i < ip.info.x) {
        let m = matches[i];
        if (m.x != NO_MATCH) {
            let s = source_points[i].xyz;
            let p = vec3<f32>(
                dot(ip.rot0.xyz, s) + ip.rot0.w,
                dot(ip.rot1.xyz, s) + ip.rot1.w,
                dot(ip.rot2.xyz, s) + ip.rot2.w,
            );
            let q = target_points[m.x].xyz;
            let a = p - ip.centre.xyz;
            let k = ip.centre.w;
            if (ip.info.y == METRIC_PLANE) {
                let nrm = target_normals[m.x];
                if (nrm.w > 0.0) {
                    let r = dot(nrm.xyz, p - q);
                    let w = tukey(r, k);
                    add_row(l, cross(a, nrm.xyz), nrm.xyz, r, w);
                    acc[l][29u] += w;
                    acc[l][30u] += 1.0;
                }
            } else {
                let d = p - q;
                let w = tukey(length(d), k);
                add_row(l, cross(a, vec3<f32>(1.0, 0.0, 0.0)), vec3<f32>(1.0, 0.0, 0.0), d.x, w);
                add_row(l, cross(a, vec3<f32>(0.0, 1.0, 0.0)), vec3<f32>(0.0, 1.0, 0.0), d.y, w);
                add_row(l, cross(a, vec3<f32>(0.0, 0.0, 1.0)), vec3<f32>(0.0, 0.0, 1.0), d.z, w);
                acc[l][29u] += w;
                acc[l][30u] += 1.0;
            }
        }
    }
    workgroupBarrier();
    for (var stride = WORKGROUP_SIZE / 2u; stride > 0u; stride = stride / 2u) {
        if (l < stride) {
            for (var k = 0u; k < SUMS; k++) { acc[l][k] += acc[l + stride][k]; }
        }
        workgroupBarrier();
    }
    if (l == 0u) {
        let g = wid.x + wid.y * n.x;
        for (var k = 0u; k < SUMS; k++) { partial_sums[g * SUMS_STRIDE + k] = acc[0][k]; }
    }
}
