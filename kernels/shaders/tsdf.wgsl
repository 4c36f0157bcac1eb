// TSDF integration of one camera's range image into sparse blocks of 8×8×8 voxels: each voxel
// centre is carried into the camera, projected through its OpenCV model, and compared with
// the depth seen there (bilinear among the four pixels around it, when all four saw the
// surface and no two differ by more than a continuous surface allows; beside a hole, the depth
// of the pixel the voxel falls in, which speaks for its own footprint only: at most half a
// footprint off along the normal, nothing extrapolated across a silhouette as a plane through
// three would; across an edge, nothing); the
// projective distance, turned into a distance along the surface normal by the pixel's
// incidence cosine (so that the truncation band is as thick on a steep wall as on a face
// seen head on) and truncated, weighted by the pixel's weight (decoding quality and
// incidence), is averaged into the voxel. Voxels behind the surface by more than the
// truncation are left alone (they are hidden, not empty). CPU mirror: kernels/src/tsdf/cpu.rs.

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
@group(0) @binding(2) var<storage, read> depth: array<f32>;
@group(0) @binding(3) var<storage, read> pixel_weight: array<f32>;
@group(0) @binding(4) var<storage, read_write> voxels: array<vec2<f32>>;
@group(0) @binding(5) var<storage, read> pixel_cosine: array<f32>;

// Invocations per workgroup; the host dispatches up to 65,535 groups along x, then along y.
const WORKGROUP_SIZE: u32 = 64u;
// Voxels along a block's edge, and in a block.
const BLOCK_EDGE: u32 = 8u;
const BLOCK_VOXELS: u32 = 512u;
// Beside a hole, a pixel seen beyond 75.5° does not speak for its footprint alone: at a
// grazing rim the half footprint beyond the silhouette is empty space.
const NEAREST_MIN_COSINE: f32 = 0.25;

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
    let w = f32(tp.sizes.x);
    let h = f32(tp.sizes.y);
    // Pixel centres at integer coordinates: the image spans [-0.5, size - 0.5).
    if (!(u >= -0.5 && v >= -0.5 && u < w - 0.5 && v < h - 0.5)) { return; }
    var d = 0.0;
    var wt = 0.0;
    var cosine = 0.0;
    let u0 = floor(u);
    let v0 = floor(v);
    if (u0 >= 0.0 && v0 >= 0.0 && u0 + 1.0 < w && v0 + 1.0 < h) {
        let k = u32(v0) * tp.sizes.x + u32(u0);
        let dd = array<f32, 4>(depth[k], depth[k + 1u], depth[k + tp.sizes.x], depth[k + tp.sizes.x + 1u]);
        let ww = array<f32, 4>(
            pixel_weight[k], pixel_weight[k + 1u],
            pixel_weight[k + tp.sizes.x], pixel_weight[k + tp.sizes.x + 1u],
        );
        let cc = array<f32, 4>(
            pixel_cosine[k], pixel_cosine[k + 1u],
            pixel_cosine[k + tp.sizes.x], pixel_cosine[k + tp.sizes.x + 1u],
        );
        var holes = 0u;
        var lo = 1e30;
        var hi = 0.0;
        for (var j = 0u; j < 4u; j++) {
            if (dd[j] > 0.0) {
                lo = min(lo, dd[j]);
                hi = max(hi, dd[j]);
            } else {
                holes++;
            }
        }
        // A footprint is depth / fx: the step limit scales with the distance.
        let continuous = hi - lo <= tp.limits.w * lo / tp.intrinsics.x;
        if (holes == 0u && continuous) {
            let fu = u - u0;
            let fv = v - v0;
            d = mix(mix(dd[0], dd[1], fu), mix(dd[2], dd[3], fu), fv);
            wt = mix(mix(ww[0], ww[1], fu), mix(ww[2], ww[3], fu), fv);
            cosine = mix(mix(cc[0], cc[1], fu), mix(cc[2], cc[3], fu), fv);
        } else if (holes < 4u && continuous) {
            // Beside a hole (not across an edge), the pixel the voxel falls in speaks for its own
            // footprint alone: nothing is extrapolated; not at a grazing rim, where the half
            // footprint beyond the silhouette is empty.
            let n = u32(floor(v + 0.5)) * tp.sizes.x + u32(floor(u + 0.5));
            if (pixel_cosine[n] >= NEAREST_MIN_COSINE) {
                d = depth[n];
                wt = pixel_weight[n];
                cosine = pixel_cosine[n];
            }
        }
    }
    if (d <= 0.0 || wt <= 0.0) { return; }
    let mu = tp.limits.x;
    let sdf = (d - pc.z) * cosine;
    if (sdf < -mu) { return; }
    let t = min(sdf / mu, 1.0);
    let old = voxels[i];
    let total = old.y + wt;
    voxels[i] = vec2<f32>((old.x * old.y + t * wt) / total, min(total, tp.limits.y));
}
