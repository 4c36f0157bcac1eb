// Structured-light decoding: per camera pixel, the projector coordinate along one axis and a
// quality. The CPU mirror is kernels/src/decode/cpu/
// (gray.rs: classify, crossings, refine of Gray axes; phase.rs: phase axes); keep them in step,
// operation by operation. Constants here are the mirror's too (build.rs exports them).
//
// Entry points:
//   classify: every pixel of the tile. Gray axes write the stripe index into `codes`; phase axes
//             (Gray + phase, two-frequency phase) write the final coordinate and quality.
//   crossings: every pixel of a Gray axis. Where the stripe changes towards the next pixel along
//             the scan axis, the subpixel position of the change (zero crossing of the one bit
//             that changes) and its weight.
//   refine:   every output pixel of a Gray axis. Subpixel coordinate from a fit through the
//             stripe boundaries around the pixel.

struct Geometry {
    width: u32,         // image width in pixels
    tile_rows: u32,     // rows held in `frames` (output rows plus halo)
    out_row0: u32,      // first output row, counted from the first row of the tile
    out_rows: u32,      // number of output rows
    frame_stride: u32,  // samples between the starts of two frames in `frames`
    sample_bits: u32,   // 8 or 16 bits per stored sample
    level_scale: f32,   // stored sample -> 8-bit levels
    _pad: u32,
}

struct Plan {
    kind: u32,
    white: u32,
    black: u32,
    gray_first: u32,
    gray_bits: u32,
    gray_inverse: u32,
    phase_first: u32,
    phase_steps: u32,
    cue_first: u32,
    cue_steps: u32,
    scan_axis: u32,
    search_radius: u32,
    stripe_width: f32,
    stripe_count: u32,
    phase_period: f32,
    cue_period: f32,
    extent: f32,
    shadow_threshold: f32,
    min_modulation: f32,
    fit_lines: u32,
    min_modulation_ratio: f32,
    max_stripe_offset: f32,
    coord_scale: f32,   // pattern coordinate -> projector coordinate (the Gray-code step)
    pad: u32,
}

const KIND_GRAY: u32 = 0u;
const KIND_GRAY_PHASE: u32 = 1u;
const KIND_TWO_FREQUENCY: u32 = 2u;
const INVALID: u32 = 0xffffffffu;
const TAU: f32 = 6.283185307179586;

@group(0) @binding(0) var<uniform> geo: Geometry;
@group(0) @binding(1) var<uniform> plan: Plan;
@group(0) @binding(2) var<storage, read> frames: array<u32>;
@group(0) @binding(3) var<storage, read_write> codes: array<u32>;
@group(0) @binding(4) var<storage, read_write> coord: array<f32>;
@group(0) @binding(5) var<storage, read_write> quality: array<f32>;
// Per pixel p, the crossing between p and its successor along the scan axis: (t, weight), or
// t < 0 when the two are not neighbouring stripes of one run.
@group(0) @binding(6) var<storage, read_write> crossing: array<vec2<f32>>;

fn level(f: u32, p: u32) -> f32 {
    let i = f * geo.frame_stride + p;
    if (geo.sample_bits == 8u) {
        let w = frames[i >> 2u];
        return f32((w >> ((i & 3u) * 8u)) & 0xffu) * geo.level_scale;
    }
    let w = frames[i >> 1u];
    return f32((w >> ((i & 1u) * 16u)) & 0xffffu) * geo.level_scale;
}

fn gray_to_binary(g: u32) -> u32 {
    var b = g;
    var s = g >> 1u;
    loop {
        if (s == 0u) { break; }
        b = b ^ s;
        s = s >> 1u;
    }
    return b;
}

fn binary_to_gray(b: u32) -> u32 {
    return b ^ (b >> 1u);
}

// Signed signal of Gray plane `i` at pixel p, in units of the local white-black contrast.
fn bit_signal(i: u32, p: u32) -> f32 {
    let w = level(plan.white, p);
    let b = level(plan.black, p);
    var s: f32;
    if (plan.gray_inverse == 1u) {
        s = level(plan.gray_first + 2u * i, p) - level(plan.gray_first + 2u * i + 1u, p);
    } else {
        s = level(plan.gray_first + i, p) - 0.5 * (w + b);
    }
    return s / max(w - b, 1.0);
}

// Stripe index from the Gray planes, or INVALID.
fn gray_stripe(p: u32) -> u32 {
    let w = level(plan.white, p);
    let b = level(plan.black, p);
    if (!(w - b > plan.shadow_threshold)) { return INVALID; }
    let mid = 0.5 * (w + b);
    var g = 0u;
    for (var i = 0u; i < plan.gray_bits; i = i + 1u) {
        var s: f32;
        if (plan.gray_inverse == 1u) {
            s = level(plan.gray_first + 2u * i, p) - level(plan.gray_first + 2u * i + 1u, p);
        } else {
            s = level(plan.gray_first + i, p) - mid;
        }
        g = (g << 1u) | select(0u, 1u, s > 0.0);
    }
    let k = gray_to_binary(g);
    if (k >= plan.stripe_count) { return INVALID; }
    return k;
}

// Wrapped phase in [0, TAU) and amplitude (8-bit levels) of an N-step sequence.
fn phase_of(first: u32, steps: u32, p: u32) -> vec2<f32> {
    var s = 0.0;
    var c = 0.0;
    for (var j = 0u; j < steps; j = j + 1u) {
        let d = TAU * f32(j) / f32(steps);
        let v = level(first + j, p);
        s = s + v * sin(d);
        c = c + v * cos(d);
    }
    var phi = atan2(s, c);
    if (phi < 0.0) { phi = phi + TAU; }
    let amp = 2.0 / f32(steps) * sqrt(s * s + c * c);
    return vec2<f32>(phi, amp);
}

// Unwraps a fine phase (in projector pixels within one period) against a coarse estimate.
fn unwrap_px(fine_px: f32, coarse_px: f32, period: f32) -> f32 {
    let n = floor((coarse_px - fine_px) / period + 0.5);
    return fine_px + n * period;
}

fn out_index(p: u32) -> i32 {
    let row = p / geo.width;
    if (row < geo.out_row0 || row >= geo.out_row0 + geo.out_rows) { return -1; }
    return i32(p - geo.out_row0 * geo.width);
}

fn phase_pixel(p: u32) -> vec2<f32> {
    let fine = phase_of(plan.phase_first, plan.phase_steps, p);
    if (!(fine.y >= plan.min_modulation)) { return vec2<f32>(0.0, 0.0); }
    let fine_px = fine.x / TAU * plan.phase_period;
    var coarse_px: f32;
    if (plan.kind == KIND_GRAY_PHASE) {
        let w = level(plan.white, p);
        let b = level(plan.black, p);
        if (!(w - b > plan.shadow_threshold)) { return vec2<f32>(0.0, 0.0); }
        if (!(fine.y >= plan.min_modulation_ratio * 0.5 * (w - b))) { return vec2<f32>(0.0, 0.0); }
        let k = gray_stripe(p);
        if (k == INVALID) { return vec2<f32>(0.0, 0.0); }
        coarse_px = f32(k) * plan.stripe_width + 0.5 * (plan.stripe_width - 1.0);
    } else {
        let cue = phase_of(plan.cue_first, plan.cue_steps, p);
        coarse_px = cue.x / TAU * plan.cue_period;
    }
    let u = unwrap_px(fine_px, coarse_px, plan.phase_period);
    if (u < -0.5 || u > plan.extent - 0.5) { return vec2<f32>(0.0, 0.0); }
    if (plan.kind == KIND_GRAY_PHASE && plan.max_stripe_offset > 0.0
        && !(abs(u - coarse_px) <= plan.max_stripe_offset)) {
        return vec2<f32>(0.0, 0.0);
    }
    return vec2<f32>(u, min(2.0 * fine.y / 255.0, 1.0));
}

// Invocations per workgroup; the host dispatches up to 65,535 groups along x, then along y.
const WORKGROUP_SIZE: u32 = 64u;

fn flat_index(id: vec3<u32>, n: vec3<u32>) -> u32 {
    return id.x + id.y * n.x * WORKGROUP_SIZE;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn classify(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) n: vec3<u32>) {
    let p = flat_index(id, n);
    if (p >= geo.width * geo.tile_rows) { return; }
    if (plan.kind == KIND_GRAY) {
        codes[p] = gray_stripe(p);
        return;
    }
    let o = out_index(p);
    if (o < 0) { return; }
    let r = phase_pixel(p);
    if (r.y > 0.0) {
        coord[o] = r.x * plan.coord_scale;
        quality[o] = r.y;
    } else {
        coord[o] = bitcast<f32>(0x7fc00000u);
        quality[o] = 0.0;
    }
}

// Stripe boundaries found by scanning from a pixel along the scan axis in one direction: up to
// FIT_EDGES boundaries within FIT_SPAN camera pixels along one monotonic run of stripes. `first`
// is 0 when no boundary was found, 1 when one was, 2 when the first step is too large (a wrong
// code or a discontinuity).
const FIT_EDGES: u32 = 3u;
const FIT_SPAN: f32 = 6.0;
// Steps of up to MAX_JUMP stripes between neighbouring pixels are stripes finer than a camera
// pixel (kept, at weight JUMP_WEIGHT, crossing at mid-pixel); larger steps end a run.
const MAX_JUMP: u32 = 4u;
const JUMP_WEIGHT: f32 = 0.1;

// The boundaries a scan found, as the weighted moments the fit needs: with pos the camera
// position along the scan axis relative to the pixel, edge the boundary's projector coordinate
// and w the |signal slope| across the crossing, the sums of w, w·pos, w·pos², w·edge and
// w·pos·edge.
struct Scan {
    w: f32,
    wp: f32,
    wpp: f32,
    we: f32,
    wpe: f32,
    n: u32,
    first: u32,
    step_sign: i32,         // +1 when the stripe index grows away from the pixel, -1 when it falls
}

fn scan(p: u32, along: u32, limit: u32, dir: i32, c: u32) -> Scan {
    var out: Scan;
    out.w = 0.0;
    out.wp = 0.0;
    out.wpp = 0.0;
    out.we = 0.0;
    out.wpe = 0.0;
    out.n = 0u;
    out.first = 0u;
    out.step_sign = 0;
    let step = select(1u, geo.width, plan.scan_axis == 1u);
    var cur = c;
    for (var d = 1u; d <= plan.search_radius; d = d + 1u) {
        var q: u32;
        if (dir < 0) {
            if (d > along) { break; }
            q = p - d * step;
        } else {
            if (along + d >= limit) { break; }
            q = p + d * step;
        }
        let cq = codes[q];
        if (cq == INVALID) { break; }
        if (cq == cur) { continue; }
        let sign = select(-1, 1, cq > cur);
        let jump = max(cq, cur) - min(cq, cur);
        if (jump > MAX_JUMP || (out.n > 0u && sign != out.step_sign)) {
            if (out.n == 0u) { out.first = 2u; }
            break;
        }
        // q holds stripe cq; its neighbour towards p holds cur.
        // Positions are relative to the scanned pixel, so that they do not depend on the tile.
        var pos_a: f32;
        var lower: u32;
        if (dir < 0) {
            pos_a = -f32(d);
            lower = q;
        } else {
            pos_a = f32(d - 1u);
            lower = q - step;
        }
        let cr = crossing[lower];
        let weight = cr.y;
        let pos = pos_a + cr.x;
        if (out.n > 0u && abs(pos) > FIT_SPAN) { break; }
        // Between stripes lo and hi (hi > lo): the middle of the edges the step crosses.
        let edge = 0.5 * (f32(min(cq, cur) + 1u + max(cq, cur))) * plan.stripe_width - 0.5;
        out.w = out.w + weight;
        out.wp = out.wp + weight * pos;
        out.wpp = out.wpp + weight * pos * pos;
        out.we = out.we + weight * edge;
        out.wpe = out.wpe + weight * pos * edge;
        if (out.n == 0u) {
            out.first = 1u;
            out.step_sign = sign;
        }
        out.n = out.n + 1u;
        cur = cq;
        if (out.n == FIT_EDGES) { break; }
    }
    return out;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn crossings(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) n: vec3<u32>) {
    let p = flat_index(id, n);
    if (p >= geo.width * geo.tile_rows) { return; }
    crossing[p] = vec2<f32>(-1.0, 0.0);
    var q: u32;
    if (plan.scan_axis == 1u) {
        if (p / geo.width + 1u >= geo.tile_rows) { return; }
        q = p + geo.width;
    } else {
        if (p % geo.width + 1u >= geo.width) { return; }
        q = p + 1u;
    }
    let cp = codes[p];
    let cq = codes[q];
    if (cp == INVALID || cq == INVALID || cp == cq) { return; }
    let jump = max(cp, cq) - min(cp, cq);
    if (jump > MAX_JUMP) { return; }
    var t = 0.5;
    var weight = JUMP_WEIGHT;
    if (jump == 1u) {
        // Exactly one Gray bit changes: locate its zero crossing.
        let plane = plan.gray_bits - 1u - firstTrailingBit(binary_to_gray(cp) ^ binary_to_gray(cq));
        let a = bit_signal(plane, p);
        let b = bit_signal(plane, q);
        if ((a > 0.0) != (b > 0.0)) { t = clamp(a / (a - b), 0.0, 1.0); }
        weight = max(abs(a - b), JUMP_WEIGHT);
    }
    crossing[p] = vec2<f32>(t, weight);
}

// Adds the boundaries of one scan to the weighted normal equations of
// coord = c0 + c1 * (along offset) + c2 * (across offset).
// The moments of a line's two scans together (a line joins or leaves a fit whole).
fn both(a: Scan, b: Scan) -> Scan {
    var s = a;
    s.w = a.w + b.w;
    s.wp = a.wp + b.wp;
    s.wpp = a.wpp + b.wpp;
    s.we = a.we + b.we;
    s.wpe = a.wpe + b.wpe;
    return s;
}

// Every boundary has the regressors (1, pos, across), so the scan's moments give its share.
fn accumulate(m: ptr<function, mat3x3<f32>>, r: ptr<function, vec3<f32>>, sc: Scan, across: f32) {
    let a = across;
    *m = *m + mat3x3<f32>(
        vec3<f32>(sc.w, sc.wp, a * sc.w),
        vec3<f32>(sc.wp, sc.wpp, a * sc.wp),
        vec3<f32>(a * sc.w, a * sc.wp, a * a * sc.w),
    );
    *r = *r + vec3<f32>(sc.we, sc.wpe, a * sc.we);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn refine(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) n: vec3<u32>) {
    let o = flat_index(id, n);
    if (o >= geo.width * geo.out_rows) { return; }
    let p = o + geo.out_row0 * geo.width;
    let c = codes[p];
    coord[o] = bitcast<f32>(0x7fc00000u);
    quality[o] = 0.0;
    if (c == INVALID) { return; }
    var along: u32;
    var limit: u32;
    var across: u32;
    var across_limit: u32;
    var across_step: u32;
    if (plan.scan_axis == 1u) {
        along = p / geo.width;
        limit = geo.tile_rows;
        across = p % geo.width;
        across_limit = geo.width;
        across_step = 1u;
    } else {
        along = p % geo.width;
        limit = geo.width;
        across = p / geo.width;
        across_limit = geo.tile_rows;
        across_step = geo.width;
    }
    let lo = scan(p, along, limit, -1, c);
    let hi = scan(p, along, limit, 1, c);
    let contrast = min((level(plan.white, p) - level(plan.black, p)) / 255.0, 1.0);
    if (lo.first == 1u && hi.first == 1u && lo.step_sign == -hi.step_sign) {
        var m = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
        var r = vec3<f32>(0.0);
        accumulate(&m, &r, both(lo, hi), 0.0);
        // Neighbouring scan lines of the same run of stripes (the edges continue across them).
        let half = plan.fit_lines / 2u;
        var lines = 0u;
        for (var k = 1u; k <= half; k = k + 1u) {
            for (var side = 0u; side < 2u; side = side + 1u) {
                var q: u32;
                var off: f32;
                if (side == 0u) {
                    if (k > across) { continue; }
                    q = p - k * across_step;
                    off = -f32(k);
                } else {
                    if (across + k >= across_limit) { continue; }
                    q = p + k * across_step;
                    off = f32(k);
                }
                let cq = codes[q];
                if (cq == INVALID || max(cq, c) - min(cq, c) > MAX_JUMP) { continue; }
                let l = scan(q, along, limit, -1, cq);
                let h = scan(q, along, limit, 1, cq);
                if (l.first != 1u || h.first != 1u || l.step_sign != lo.step_sign || h.step_sign != hi.step_sign) { continue; }
                accumulate(&m, &r, both(l, h), off);
                lines = lines + 1u;
            }
        }
        if (lines == 0u) {
            // One line only: the across term is undetermined; fix it at zero.
            m[2] = vec3<f32>(0.0, 0.0, 1.0);
            m[0].z = 0.0;
            m[1].z = 0.0;
        }
        let det = determinant(m);
        if (abs(det) > 1e-9) {
            coord[o] = determinant(mat3x3<f32>(r, m[1], m[2])) / det * plan.coord_scale;
            quality[o] = contrast;
            return;
        }
    }
    if (lo.first == 2u && hi.first == 2u) { return; }
    coord[o] = (f32(c) * plan.stripe_width + 0.5 * (plan.stripe_width - 1.0)) * plan.coord_scale;
    quality[o] = 0.5 * contrast;
}
