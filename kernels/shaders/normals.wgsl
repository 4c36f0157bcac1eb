// Range-image normals: the normal of each point from its 4-neighbourhood, oriented towards the
// camera. CPU mirror: kernels/src/normals/cpu.rs.

struct NormalParams {
    info: vec4<u32>,      // width, tile rows, first output row in tile, output rows
    limits: vec4<f32>,    // max neighbour step in camera-pixel footprints, mean camera focal
}

@group(0) @binding(0) var<uniform> np: NormalParams;
@group(0) @binding(1) var<storage, read> range_points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> normals_out: array<vec4<f32>>;

// The range-image tangent from the neighbours below and above `p`, each used when it is a
// point nearer than max_step (squared distances against the squared step: no roots).
fn tangent(p: vec4<f32>, lo: vec4<f32>, hi: vec4<f32>, max_step: f32) -> vec3<f32> {
    let dl = lo.xyz - p.xyz;
    let dh = hi.xyz - p.xyz;
    let limit = max_step * max_step;
    let lo_ok = lo.w > 0.0 && dot(dl, dl) < limit;
    let hi_ok = hi.w > 0.0 && dot(dh, dh) < limit;
    if (lo_ok && hi_ok) { return hi.xyz - lo.xyz; }
    if (hi_ok) { return hi.xyz - p.xyz; }
    if (lo_ok) { return p.xyz - lo.xyz; }
    return vec3<f32>(0.0);
}

// Invocations per workgroup; the host dispatches up to 65,535 groups along x, then along y.
const WORKGROUP_SIZE: u32 = 64u;

@compute @workgroup_size(WORKGROUP_SIZE)
fn normals(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) n: vec3<u32>) {
    let o = id.x + id.y * n.x * WORKGROUP_SIZE;
    let width = np.info.x;
    if (o >= width * np.info.w) { return; }
    let p_index = o + np.info.z * width;
    let x = p_index % width;
    let y = p_index / width;
    let p = range_points[p_index];
    var out = vec4<f32>(0.0);
    if (p.w > 0.0) {
        let max_step = np.limits.x * p.z / np.limits.y;
        var l = vec4<f32>(0.0);
        var r = vec4<f32>(0.0);
        var up = vec4<f32>(0.0);
        var dn = vec4<f32>(0.0);
        if (x > 0u) { l = range_points[p_index - 1u]; }
        if (x + 1u < width) { r = range_points[p_index + 1u]; }
        if (y > 0u) { up = range_points[p_index - width]; }
        if (y + 1u < np.info.y) { dn = range_points[p_index + width]; }
        let tx = tangent(p, l, r, max_step);
        let ty = tangent(p, up, dn, max_step);
        let c = cross(ty, tx);
        let len = length(c);
        if (len > 0.0) {
            var nrm = c / len;
            if (dot(nrm, p.xyz) > 0.0) { nrm = -nrm; }
            out = vec4<f32>(nrm, 1.0);
        }
    }
    normals_out[o] = out;
}
