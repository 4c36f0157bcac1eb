// Triangulation of decoded pixels. CPU mirror: kernels/src/triangulate/cpu.rs.
//
// triangulate: camera ray of pixel (u, v) against the projector column surface (Arch3D Eq. 12,
//              iterated so the projector's lens distortion is honoured), or, when rows are
//              decoded too, the two-view point of least reprojection error in both devices.

struct TriParams {
    cam_k: vec4<f32>,     // fx fy cx cy of the camera
    cam_d: vec4<f32>,     // k1 k2 p1 p2
    cam_d2: vec4<f32>,    // k3 - - -
    proj_k: vec4<f32>,    // fx fy cx cy of the projector
    proj_d: vec4<f32>,    // k1 k2 p1 p2
    proj_d2: vec4<f32>,   // k3 - - -
    rt0: vec4<f32>,       // rows of R_proj_cam with t_proj_cam in w
    rt1: vec4<f32>,
    rt2: vec4<f32>,
    info: vec4<u32>,      // width, first pixel index of this tile, pixel count, use rows
}

@group(0) @binding(0) var<uniform> tp: TriParams;
// The decoded axes of the tile's pixels, as the decode kernel writes them (so that a decode on
// the device feeds this kernel without a trip to the host); the rows are read only with
// info.w = 1.
@group(0) @binding(1) var<storage, read> col_coord: array<f32>;
@group(0) @binding(2) var<storage, read> col_quality: array<f32>;
@group(0) @binding(3) var<storage, read> row_coord: array<f32>;
@group(0) @binding(4) var<storage, read> row_quality: array<f32>;
@group(0) @binding(5) var<storage, read_write> points: array<vec4<f32>>;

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

// Normalised undistorted coordinates of a distorted normalised point (Newton, at most 8 steps,
// stopping once the residual is below 1e-7, about 3e-4 px at a 3000 px focal length).
fn undistort(goal: vec2<f32>, d: vec4<f32>, k3: f32) -> vec2<f32> {
    var p = goal;
    for (var i = 0; i < 8; i = i + 1) {
        let x = p.x;
        let y = p.y;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (d.x + r2 * (d.y + r2 * k3));
        let dr = d.x + r2 * (2.0 * d.y + 3.0 * k3 * r2);
        let e = distort(p, d, k3) - goal;
        if (max(abs(e.x), abs(e.y)) < 1e-7) { break; }
        let a = radial + 2.0 * x * x * dr + 2.0 * d.z * y + 6.0 * d.w * x;
        let b = 2.0 * x * y * dr + 2.0 * d.z * x + 2.0 * d.w * y;
        let c = 2.0 * x * y * dr + 2.0 * d.z * x + 2.0 * d.w * y;
        let dd = radial + 2.0 * y * y * dr + 6.0 * d.z * y + 2.0 * d.w * x;
        let det = a * dd - b * c;
        if (abs(det) < 1e-12) { break; }
        p = p - vec2<f32>(dd * e.x - b * e.y, -c * e.x + a * e.y) / det;
    }
    return p;
}

fn rot(v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(tp.rt0.xyz, v), dot(tp.rt1.xyz, v), dot(tp.rt2.xyz, v));
}

fn rot_t(v: vec3<f32>) -> vec3<f32> {
    return tp.rt0.xyz * v.x + tp.rt1.xyz * v.y + tp.rt2.xyz * v.z;
}

fn trans() -> vec3<f32> {
    return vec3<f32>(tp.rt0.w, tp.rt1.w, tp.rt2.w);
}

fn proj_normalised(pixel: vec2<f32>) -> vec2<f32> {
    let n = (pixel - tp.proj_k.zw) / tp.proj_k.xy;
    return undistort(n, tp.proj_d, tp.proj_d2.x);
}

// Depth along the camera ray d where the ray meets the projector plane x_p = xu * z_p.
fn plane_depth(rd: vec3<f32>, t: vec3<f32>, xu: f32) -> f32 {
    return -(t.x - xu * t.z) / (rd.x - xu * rd.z);
}

// The distorted normalised x of (x, y) and its partial derivatives along x and y.
fn distort_x_grad(x: f32, y: f32, d: vec4<f32>, k3: f32) -> vec3<f32> {
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (d.x + r2 * (d.y + r2 * k3));
    let dr = d.x + r2 * (2.0 * d.y + 3.0 * k3 * r2);
    return vec3<f32>(
        x * radial + 2.0 * d.z * x * y + d.w * (r2 + 2.0 * x * x),
        radial + 2.0 * x * x * dr + 2.0 * d.z * y + 6.0 * d.w * x,
        2.0 * x * y * dr + 2.0 * d.z * x + 2.0 * d.w * y,
    );
}

// The point on camera ray `ray` whose distorted projection has projector column `col`: Newton
// on the depth, from the distortion-free plane of Arch3D Eq. 12, at most 6 steps, stopping
// once a step moves the depth by less than 1e-6 of itself.
fn column_point(ray: vec3<f32>, col: f32) -> vec4<f32> {
    let rd = rot(ray);
    let t = trans();
    let goal = (col - tp.proj_k.z) / tp.proj_k.x;
    var z = plane_depth(rd, t, goal);
    for (var i = 0; i < 6; i = i + 1) {
        let xp = rd * z + t;
        let iz = 1.0 / xp.z;
        let a = xp.x * iz;
        let b = xp.y * iz;
        let f = distort_x_grad(a, b, tp.proj_d, tp.proj_d2.x);
        let slope = f.y * (rd.x - a * rd.z) * iz + f.z * (rd.y - b * rd.z) * iz;
        if (slope == 0.0) { break; }
        let step = (f.x - goal) / slope;
        z = z - step;
        if (abs(step) <= 1e-6 * abs(z)) { break; }
    }
    let xp = rd * z + t;
    let ok = z > 0.0 && xp.z > 0.0 && abs(z) < 1e30;
    return vec4<f32>(ray * z, select(0.0, 1.0, ok));
}

fn two_view_point(ray: vec3<f32>, proj_pixel: vec2<f32>) -> vec4<f32> {
    let pn = proj_normalised(proj_pixel);
    let t = trans();
    let origin = -rot_t(t);
    let e = rot_t(vec3<f32>(pn, 1.0));
    // Midpoint of the common perpendicular as the start.
    let a = dot(ray, ray);
    let b = dot(ray, e);
    let c = dot(e, e);
    let det = a * c - b * b;
    if (abs(det) < 1e-12) { return vec4<f32>(0.0); }
    let r1 = dot(ray, origin);
    let r2 = dot(e, origin);
    let s = (r1 * c - b * r2) / det;
    let u = (b * r1 - a * r2) / det;
    var x = 0.5 * (ray * s + origin + e * u);
    let fc = 0.5 * (tp.cam_k.x + tp.cam_k.y);
    let fp = 0.5 * (tp.proj_k.x + tp.proj_k.y);
    // Gauss-Newton on the reprojection error in both devices, in pixels.
    for (var i = 0; i < 3; i = i + 1) {
        let xp = rot(x) + t;
        let ic = 1.0 / x.z;
        let ip = 1.0 / xp.z;
        let res = vec4<f32>(
            fc * (x.x * ic - ray.x), fc * (x.y * ic - ray.y),
            fp * (xp.x * ip - pn.x), fp * (xp.y * ip - pn.y));
        let j0 = fc * vec3<f32>(ic, 0.0, -x.x * ic * ic);
        let j1 = fc * vec3<f32>(0.0, ic, -x.y * ic * ic);
        let j2 = fp * rot_t(vec3<f32>(ip, 0.0, -xp.x * ip * ip));
        let j3 = fp * rot_t(vec3<f32>(0.0, ip, -xp.y * ip * ip));
        let h = mat3x3<f32>(
            j0 * j0.x + j1 * j1.x + j2 * j2.x + j3 * j3.x,
            j0 * j0.y + j1 * j1.y + j2 * j2.y + j3 * j3.y,
            j0 * j0.z + j1 * j1.z + j2 * j2.z + j3 * j3.z);
        let g = j0 * res.x + j1 * res.y + j2 * res.z + j3 * res.w;
        let dh = determinant(h);
        if (abs(dh) < 1e-20) { break; }
        // Cramer's rule keeps the CPU mirror's arithmetic simple to match.
        let dx = vec3<f32>(
            determinant(mat3x3<f32>(g, h[1], h[2])),
            determinant(mat3x3<f32>(h[0], g, h[2])),
            determinant(mat3x3<f32>(h[0], h[1], g))) / dh;
        x = x - dx;
    }
    let xp = rot(x) + t;
    let ok = x.z > 0.0 && xp.z > 0.0;
    return vec4<f32>(x, select(0.0, 1.0, ok));
}

// Invocations per workgroup; the host dispatches up to 65,535 groups along x, then along y.
const WORKGROUP_SIZE: u32 = 64u;

@compute @workgroup_size(WORKGROUP_SIZE)
fn triangulate(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) n: vec3<u32>) {
    let i = id.x + id.y * n.x * WORKGROUP_SIZE;
    if (i >= tp.info.z) { return; }
    let pixel_index = tp.info.y + i;
    let u = f32(pixel_index % tp.info.x);
    let v = f32(pixel_index / tp.info.x);
    var out = vec4<f32>(0.0);
    let use_rows = tp.info.w == 1u;
    if (col_quality[i] > 0.0 && (!use_rows || row_quality[i] > 0.0)) {
        let cn = (vec2<f32>(u, v) - tp.cam_k.zw) / tp.cam_k.xy;
        let ray = vec3<f32>(undistort(cn, tp.cam_d, tp.cam_d2.x), 1.0);
        if (use_rows) {
            out = two_view_point(ray, vec2<f32>(col_coord[i], row_coord[i]));
        } else {
            out = column_point(ray, col_coord[i]);
        }
    }
    points[i] = out;
}
