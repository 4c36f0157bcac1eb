// Laser-line extraction (Tele-3D: the laser plane's stripe in the camera image): per scan line
// (an image column for a stripe running across the image, a row for one running down it) the
// stripe's subpixel centre by a Gaussian fit (a parabola through the logarithm of the samples
// above the floor, weighted by their square, over the half-maximum run and one sample either
// side) about the brightest sample, with its
// contrast as the quality; a scan line whose peak is saturated, doubled (a reflection: a second
// peak outside the first's half-maximum width) or too wide is refused (centre -1).
// CPU mirror: kernels/src/laser_line/cpu.rs.

struct LineParams {
    size: vec4<u32>,      // width, height, scan along (0: down each column, 1: along each row), scan lines
    limits: vec4<f32>,    // least peak contrast, saturation level, widest half-maximum width (px), second-peak share
}

@group(0) @binding(0) var<uniform> lp: LineParams;
@group(0) @binding(1) var<storage, read> image: array<f32>;
@group(0) @binding(2) var<storage, read_write> centres: array<vec2<f32>>;

// Invocations per workgroup; the host dispatches up to 65,535 groups along x, then along y.
const WORKGROUP_SIZE: u32 = 64u;

// Sample k of scan line i.
fn sample(i: u32, k: u32) -> f32 {
    if (lp.size.z == 0u) { return image[k * lp.size.x + i]; }
    return image[i * lp.size.x + k];
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn laser_line(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) n: vec3<u32>) {
    let i = id.x + id.y * n.x * WORKGROUP_SIZE;
    if (i >= lp.size.w) { return; }
    var len = lp.size.y;
    if (lp.size.z == 1u) { len = lp.size.x; }
    // The brightest sample (the first of equals) and the line's floor.
    var best = 0u;
    var peak = sample(i, 0u);
    var floor = peak;
    for (var k = 1u; k < len; k = k + 1u) {
        let v = sample(i, k);
        if (v > peak) { peak = v; best = k; }
        floor = min(floor, v);
    }
    let contrast = peak - floor;
    var out = vec2<f32>(-1.0, 0.0);
    if (contrast >= lp.limits.x && peak < lp.limits.y && best > 0u && best + 1u < len) {
        // The half-maximum run about the peak.
        let half = floor + 0.5 * contrast;
        var lo = best;
        while (lo > 0u && sample(i, lo - 1u) > half) { lo = lo - 1u; }
        var hi = best;
        while (hi + 1u < len && sample(i, hi + 1u) > half) { hi = hi + 1u; }
        let width = f32(hi - lo + 1u);
        // A second peak outside that run.
        var second = floor;
        for (var k = 0u; k < len; k = k + 1u) {
            if (k + 1u < lo || k > hi + 1u) { second = max(second, sample(i, k)); }
        }
        let doubled = second - floor > lp.limits.w * contrast;
        if (width <= lp.limits.z && !doubled) {
            // Weighted least squares of ln(v - floor) = a + b d + c d², d = k - best.
            let k0 = max(lo, 1u) - 1u;
            let k1 = min(hi + 1u, len - 1u);
            var s0 = 0.0; var s1 = 0.0; var s2 = 0.0; var s3 = 0.0; var s4 = 0.0;
            var t0 = 0.0; var t1 = 0.0; var t2 = 0.0;
            for (var k = k0; k <= k1; k = k + 1u) {
                let v = max(sample(i, k) - floor, 1e-6);
                let wt = v * v;
                let d = f32(i32(k) - i32(best));
                let y = log(v);
                s0 = s0 + wt; s1 = s1 + wt * d; s2 = s2 + wt * d * d;
                s3 = s3 + wt * d * d * d; s4 = s4 + wt * d * d * d * d;
                t0 = t0 + wt * y; t1 = t1 + wt * d * y; t2 = t2 + wt * d * d * y;
            }
            // Cramer's rule for b and c.
            let det = s0 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2);
            let db = s0 * (t1 * s4 - s3 * t2) - t0 * (s1 * s4 - s3 * s2) + s2 * (s1 * t2 - t1 * s2);
            let dc = s0 * (s2 * t2 - t1 * s3) - s1 * (s1 * t2 - t1 * s2) + t0 * (s1 * s3 - s2 * s2);
            var d = 0.0;
            if (det != 0.0 && dc * det < 0.0) { d = -0.5 * db / dc; }
            out = vec2<f32>(f32(best) + clamp(d, -1.0, 1.0), contrast);
        }
    }
    centres[i] = out;
}
