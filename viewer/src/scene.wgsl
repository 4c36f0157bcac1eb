// The 3D view: points or triangles with a per-vertex colour, lit by a headlight when they have
// normals. `camera.eye.w` is 1 to light, 0 to show the colours as they are (the renderer's
// test compares those with a CPU projection).

struct Camera {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
};

@group(0) @binding(0) var<uniform> camera: Camera;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) colour: vec4<f32>,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) colour: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) to_eye: vec3<f32>,
};

// How far a highlighted view's points are moved towards the eye, mm: twice the default 50 µm
// voxel, more than a view's noise about the surface fused from it.
const HIGHLIGHT_LIFT_MM: f32 = 0.1;

fn project(position: vec3<f32>, v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = camera.view_proj * vec4<f32>(position, 1.0);
    out.colour = v.colour.rgb;
    out.normal = v.normal;
    out.to_eye = camera.eye.xyz - position;
    return out;
}

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    return project(v.position, v);
}

@vertex
fn vs_lifted(v: VertexIn) -> VertexOut {
    return project(v.position + HIGHLIGHT_LIFT_MM * normalize(camera.eye.xyz - v.position), v);
}

@fragment
fn fs_main(f: VertexOut) -> @location(0) vec4<f32> {
    var shade = 1.0;
    let n_len = length(f.normal);
    if (camera.eye.w > 0.5 && n_len > 0.5) {
        // Two-sided: a scan's normals may face either way where it is thin.
        shade = 0.3 + 0.7 * abs(dot(f.normal / n_len, normalize(f.to_eye)));
    }
    return vec4<f32>(f.colour * shade, 1.0);
}
