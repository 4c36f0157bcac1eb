// TSDF integration of one camera's range image into sparse blocks of 8×8×8 voxels: each voxel
// centre is carried into the camera and projected through its OpenCV model; each of the four
// pixels around its projection holds the point it saw and that point's surface normal, both
// in the camera frame, and says how far the voxel lies from its tangent plane (point to plane:
// exact on a plane however steep, and however far the voxel's ray passes from the pixel's
// centre). The four distances are averaged with bilinear weights over the pixels that saw
// something, when their depths differ by no more than a continuous surface allows; across an
// edge, the pixel the voxel falls in speaks alone. The distance, truncated and weighted by the
// pixels' weights (decoding quality and incidence), is averaged into the voxel. Voxels behind
// the surface by more than the truncation are left alone (they are hidden, not empty). The
// host fills an image's small holes from their nearest neighbours first (engine fuse/range.rs),
// so that a sparse, speckled range image still reaches every voxel near the surface.
// CPU mirror: kernels/src/tsdf/cpu.rs.

struct TsdfParams {
    cam_r0: vec4<f32>,      // T_cam_volume: rotation rows, translation in w (mm)
    cam_r1: vec4<f32>,
    cam_r2: vec4<f32>,
    intrinsics: vec4<f32>,  // fx, fy, cx, cy (px)
    dist: vec4<f32>,        // k1, k2, p1, p2
    grid: vec4<f32>,        // volume origin xyz (mm), voxel side (mm)
    limits: vec4<f32>,      // truncation (mm), largest weight, k3, largest depth step (pixel footprints)
    sizes: vec4<u32>,       // image width, height, voxels in this dispatch, unused
}

@group(0) @binding(0) var<uniform> tp: TsdfParams;
@group(0) @binding(1) var<storage, read> block_coords: array<vec4<i32>>;
// Per pixel: the point seen, camera frame (mm), and its weight in w (0: nothing seen).
@group(0) @binding(2) var<storage, read> pixel_point: array<vec4<f32>>;
// Per pixel: the point's unit surface normal, camera frame, towards the camera, and in w the
// cosine of its incidence (the angle between the normal and the line of sight).
@group(0) @binding(3) var<storage, read> pixel_normal: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> voxels: array<vec2<f32>>;

// Invocations per workgroup; the host dispatches up to 65,535 groups along x, then along y.
const WORKGROUP_SIZE: u32 = 64u;
// Voxels along a block's edge, and in a block.
const BLOCK_EDGE: u32 = 8u;
const BLOCK_VOXELS: u32 = 512u;
// A pixel seen beyond 75.5° speaks for voxels only amid a full four of seen pixels: its tangent
// plane is not carried into a hole, for beyond a grazing rim the surface curves away behind it.
const EXTRAPOLATION_MIN_COSINE: f32 = 0.25;

fn distort(p: vec2<f32>, d: vec4<f32>, k3: f32) -> vec2<f32> {
    let x = p.x;
    let y = p.y;
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (d.x + r2 * (d.y + r2 * k3));
    return vec2<f32>(
        x * radial + 2.0 * d.z * x * y + d.w * (r2 + 2.0 * x * x),
        y * radial + d.z * (r2 + 2.0 * y * y) + 2.0 * d.w * x * y,
    );
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn integrate(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) n: vec3<u32>) {
    let i = id.x + id.y * n.x * WORKGROUP_SIZE;
    if (i >= tp.sizes.z) { return; }
    let block = block_coords[i / BLOCK_VOXELS].xyz;
    let local = i % BLOCK_VOXELS;
    let cell = block * i32(BLOCK_EDGE) + vec3<i32>(
        i32(local % BLOCK_EDGE),
        i32((local / BLOCK_EDGE) % BLOCK_EDGE),
        i32(local / (BLOCK_EDGE * BLOCK_EDGE)),
    );
    let p = tp.grid.xyz + vec3<f32>(cell) * tp.grid.w;
    let pc = vec3<f32>(
        dot(tp.cam_r0.xyz, p) + tp.cam_r0.w,
        dot(tp.cam_r1.xyz, p) + tp.cam_r1.w,
        dot(tp.cam_r2.xyz, p) + tp.cam_r2.w,
    );
    if (pc.z <= 0.0) { return; }
    let xd = distort(pc.xy / pc.z, tp.dist, tp.limits.z);
    let u = tp.intrinsics.x * xd.x + tp.intrinsics.z;
    let v = tp.intrinsics.y * xd.y + tp.intrinsics.w;
    let w = tp.sizes.x;
    let h = tp.sizes.y;
    // Pixel centres at integer coordinates: the image spans [-0.5, size - 0.5).
    if (!(u >= -0.5 && v >= -0.5 && u < f32(w) - 0.5 && v < f32(h) - 0.5)) { return; }
    // The four pixels around (u, v), clamped at the border, and their bilinear weights.
    let u0 = floor(u);
    let v0 = floor(v);
    let fu = u - u0;
    let fv = v - v0;
    let x0 = u32(clamp(u0, 0.0, f32(w - 1u)));
    let y0 = u32(clamp(v0, 0.0, f32(h - 1u)));
    let x1 = u32(clamp(u0 + 1.0, 0.0, f32(w - 1u)));
    let y1 = u32(clamp(v0 + 1.0, 0.0, f32(h - 1u)));
    let at = array<u32, 4>(y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1);
    let bilinear = array<f32, 4>((1.0 - fu) * (1.0 - fv), fu * (1.0 - fv), (1.0 - fu) * fv, fu * fv);
    var lo = 1e30;
    var hi = 0.0;
    var seen = 0u;
    for (var j = 0u; j < 4u; j++) {
        let q = pixel_point[at[j]];
        if (q.w > 0.0) {
            lo = min(lo, q.z);
            hi = max(hi, q.z);
            seen++;
        }
    }
    // A footprint is depth / fx: the step limit scales with the distance.
    let continuous = hi - lo <= tp.limits.w * lo / tp.intrinsics.x;
    var sum = 0.0;
    var sdf = 0.0;
    var wt = 0.0;
    if (continuous) {
        for (var j = 0u; j < 4u; j++) {
            let q = pixel_point[at[j]];
            let nc = pixel_normal[at[j]];
            if (q.w > 0.0 && (seen == 4u || nc.w >= EXTRAPOLATION_MIN_COSINE)) {
                let b = bilinear[j];
                sum += b;
                sdf += b * dot(nc.xyz, pc - q.xyz);
                wt += b * q.w;
            }
        }
    }
    if (sum <= 0.0) {
        // Across an edge (or where the only seen pixels have no bilinear weight), the pixel the
        // voxel falls in speaks alone.
        let k = u32(floor(v + 0.5)) * w + u32(floor(u + 0.5));
        let q = pixel_point[k];
        let nc = pixel_normal[k];
        if (q.w <= 0.0 || nc.w < EXTRAPOLATION_MIN_COSINE) { return; }
        sum = 1.0;
        sdf = dot(nc.xyz, pc - q.xyz);
        wt = q.w;
    }
    sdf /= sum;
    wt /= sum;
    let mu = tp.limits.x;
    if (sdf < -mu) { return; }
    let t = min(sdf / mu, 1.0);
    let old = voxels[i];
    let total = old.y + wt;
    voxels[i] = vec2<f32>((old.x * old.y + t * wt) / total, min(total, tp.limits.y));
}
