// TSDF integration of one camera's range image into sparse blocks of 8×8×8 voxels: each voxel
// centre is carried into the camera, projected through its OpenCV model, and compared with
// the depth seen there (bilinear among the four pixels around it, when all four saw the
// surface and no two differ by more than a continuous surface allows: a hole's or an edge's
// rim is left to other views, since the nearest pixel there would be off by up to half a
// footprint times the slope); the
// truncated projective distance, weighted by the pixel's weight (decoding quality and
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

// Invocations per workgroup; the host dispatches up to 65,535 groups along x, then along y.
const WORKGROUP_SIZE: u32 = 64u;
// Voxels along a block's edge, and in a block.
const BLOCK_EDGE: u32 = 8u;
const BLOCK_VOXELS: u32 = 512u;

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
    let u0 = floor(u);
    let v0 = floor(v);
    if (u0 >= 0.0 && v0 >= 0.0 && u0 + 1.0 < w && v0 + 1.0 < h) {
        let k = u32(v0) * tp.sizes.x + u32(u0);
        let d00 = depth[k];
        let d10 = depth[k + 1u];
        let d01 = depth[k + tp.sizes.x];
        let d11 = depth[k + tp.sizes.x + 1u];
        let lo = min(min(d00, d10), min(d01, d11));
        let hi = max(max(d00, d10), max(d01, d11));
        // A footprint is depth / fx: the step limit scales with the distance.
        if (lo > 0.0 && hi - lo <= tp.limits.w * lo / tp.intrinsics.x) {
            let fu = u - u0;
            let fv = v - v0;
            d = mix(mix(d00, d10, fu), mix(d01, d11, fu), fv);
            wt = mix(
                mix(pixel_weight[k], pixel_weight[k + 1u], fu),
                mix(pixel_weight[k + tp.sizes.x], pixel_weight[k + tp.sizes.x + 1u], fu),
                fv,
            );
        }
    }
    if (d <= 0.0 || wt <= 0.0) { return; }
    let mu = tp.limits.x;
    let sdf = d - pc.z;
    if (sdf < -mu) { return; }
    let t = min(sdf / mu, 1.0);
    let old = voxels[i];
    let total = old.y + wt;
    voxels[i] = vec2<f32>((old.x * old.y + t * wt) / total, min(total, tp.limits.y));
}
