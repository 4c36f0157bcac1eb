//! The mirror of the shader's Gray passes (`classify` for Gray axes, `crossings`, `refine`):
//! stripe codes, the crossings where they change, and the subpixel fit through them.

use super::{any, Level, Mirror, CLASSIFY_BLOCK};
use crate::contract::decode as shader;
use crate::decode::INVALID;
use crate::math::det3;

impl<T: Level> Mirror<'_, T> {
    /// `gray_stripe` for the first `codes.len()` pixels of the tile, in blocks of
    /// [`CLASSIFY_BLOCK`] pixels: the references first, and the Gray planes only of a block
    /// with a lit pixel (an unlit pixel's planes say nothing, and most of an image is unlit);
    /// within a block plane by plane, so that the inner loops run over contiguous samples (and
    /// vectorise).
    ///
    /// Codes of up to 16 bits ([`FrameView::check`]) are built in u16 lanes. The bits are
    /// compared on the stored integers, which gives the shader's f32 signs
    /// exactly: pattern − inverse keeps its sign under any positive scale (distinct products
    /// of integers below 2^16 by one f32 never round together), and without a scale
    /// pattern − (white + black)/2 > 0 is 2·pattern > white + black.
    pub(super) fn classify(&self, codes: &mut [u32]) {
        for (b, codes) in codes.chunks_mut(CLASSIFY_BLOCK).enumerate() {
            let p0 = b * CLASSIFY_BLOCK;
            let lit = self.lit_block(p0, codes.len());
            if any(&lit) {
                self.block_codes(p0, &lit, codes);
            } else {
                codes.fill(INVALID);
            }
        }
    }

    /// `gray_stripe` of the `codes.len()` ≤ [`CLASSIFY_BLOCK`] pixels from `p0`, whose lit
    /// tests are `lit`: plane by plane, so that the inner loops run over contiguous samples
    /// (and vectorise).
    pub(super) fn block_codes(&self, p0: usize, lit: &[bool; CLASSIFY_BLOCK], codes: &mut [u32]) {
        let (plan, s, n) = (&self.plan, self.scale, codes.len());
        let (white, black) = (
            self.frame_from(plan.white, p0, n),
            self.frame_from(plan.black, p0, n),
        );
        let mut g = [0u16; CLASSIFY_BLOCK];
        let g = &mut g[..n];
        for i in 0..plan.gray_bits {
            if plan.gray_inverse == 1 {
                let pat = self.frame_from(plan.gray_first + 2 * i, p0, n);
                let inv = self.frame_from(plan.gray_first + 2 * i + 1, p0, n);
                for ((g, p), q) in g.iter_mut().zip(pat).zip(inv) {
                    *g = (*g << 1) | u16::from(p > q);
                }
            } else if s == 1.0 {
                let pat = self.frame_from(plan.gray_first + i, p0, n);
                for (((g, p), w), b) in g.iter_mut().zip(pat).zip(white).zip(black) {
                    *g = (*g << 1) | u16::from(T::above_mid(*p, *w, *b));
                }
            } else {
                let pat = self.frame_from(plan.gray_first + i, p0, n);
                for (((g, p), w), b) in g.iter_mut().zip(pat).zip(white).zip(black) {
                    let mid = 0.5 * (w.level() * s + b.level() * s);
                    *g = (*g << 1) | u16::from(p.level() * s - mid > 0.0);
                }
            }
        }
        for ((c, g), lit) in codes.iter_mut().zip(g.iter()).zip(lit) {
            let k = gray_to_binary(u32::from(*g));
            *c = if *lit && k < plan.stripe_count {
                k
            } else {
                INVALID
            };
        }
    }

    /// Whether each of the `n` ≤ [`CLASSIFY_BLOCK`] pixels from `p0` is lit: white − black
    /// above the shadow threshold (the shader's test, in the same f32 arithmetic); false
    /// beyond `n`.
    pub(super) fn lit_block(&self, p0: usize, n: usize) -> [bool; CLASSIFY_BLOCK] {
        let (plan, s) = (&self.plan, self.scale);
        let (white, black) = (
            self.frame_from(plan.white, p0, n),
            self.frame_from(plan.black, p0, n),
        );
        let mut lit = [false; CLASSIFY_BLOCK];
        for ((l, w), b) in lit.iter_mut().zip(white).zip(black) {
            *l = w.level() * s - b.level() * s > plan.shadow_threshold;
        }
        lit
    }

    fn bit_signal(&self, i: u32, p: usize) -> f32 {
        let w = self.level(self.plan.white, p);
        let b = self.level(self.plan.black, p);
        let s = if self.plan.gray_inverse == 1 {
            self.level(self.plan.gray_first + 2 * i, p)
                - self.level(self.plan.gray_first + 2 * i + 1, p)
        } else {
            self.level(self.plan.gray_first + i, p) - 0.5 * (w + b)
        };
        s / (w - b).max(1.0)
    }

    /// See `crossings` in the shader: the crossing between pixel `p` and the next pixel `q`
    /// of its scan line, whose codes differ.
    fn crossing(&self, p: usize, q: usize, cp: u32, cq: u32) -> [f32; 2] {
        let plan = &self.plan;
        if cp == INVALID || cq == INVALID {
            return [-1.0, 0.0];
        }
        let jump = cp.max(cq) - cp.min(cq);
        if jump > MAX_JUMP {
            return [-1.0, 0.0];
        }
        if jump > 1 {
            return [0.5, JUMP_WEIGHT];
        }
        let plane = plan.gray_bits - 1 - (binary_to_gray(cp) ^ binary_to_gray(cq)).trailing_zeros();
        let (a, b) = (self.bit_signal(plane, p), self.bit_signal(plane, q));
        let t = if (a > 0.0) != (b > 0.0) {
            (a / (a - b)).clamp(0.0, 1.0)
        } else {
            0.5
        };
        [t, (a - b).abs().max(JUMP_WEIGHT)]
    }

    /// Every valid pixel's own-line scans (see `scan` in the shader), line by line: the places
    /// where the code changes along a line are listed once, with their crossings, and each
    /// pixel's scans walk that list from its position outwards. The list holds exactly the
    /// pixels at which the shader's step-by-step scan meets a new code, in the same order, so
    /// every scan takes the shader's steps. `positions` and `changes` are scratch space.
    pub(super) fn all_line_scans(
        &self,
        codes: &[u32],
        fits: &mut [LineFit],
        positions: &mut Vec<u32>,
        changes: &mut Vec<Change>,
    ) {
        let (lines, len, stride, line_step) = if self.plan.scan_axis == 1 {
            (self.width, self.height, self.width, 1)
        } else {
            (self.height, self.width, 1, self.width)
        };
        for line in 0..lines {
            let at = |a: usize| line * line_step + a * stride;
            // The positions first (without a branch per pixel), then their crossings.
            positions.resize(len, 0);
            let mut n = 0;
            let last = len.saturating_sub(1);
            let mut a = 0;
            while a < last {
                // Along a row, blocks without a change (unlit ones, mostly) are passed whole.
                let block = (last - a).min(CHANGE_BLOCK);
                if stride == 1 {
                    let here = &codes[at(a)..at(a) + block];
                    let next = &codes[at(a) + 1..at(a) + block + 1];
                    if here
                        .iter()
                        .zip(next)
                        .fold(true, |same, (x, y)| same & (x == y))
                    {
                        a += block;
                        continue;
                    }
                    for (b, (x, y)) in (a..).zip(here.iter().zip(next)) {
                        positions[n] = b as u32;
                        n += usize::from(x != y);
                    }
                } else {
                    for b in a..a + block {
                        positions[n] = b as u32;
                        n += usize::from(codes[at(b)] != codes[at(b + 1)]);
                    }
                }
                a += block;
            }
            changes.clear();
            changes.extend(positions[..n].iter().map(|&a| {
                let (p, q) = (at(a as usize), at(a as usize + 1));
                let (before, after) = (codes[p], codes[q]);
                let lit = before != INVALID && after != INVALID;
                let (lo, hi) = (before.min(after), before.max(after));
                Change {
                    at: a as usize,
                    before,
                    after,
                    crossing: self.crossing(p, q, before, after),
                    back_sign: if before > after { 1 } else { -1 },
                    continues: lit && hi - lo <= MAX_JUMP,
                    // Between stripes lo and hi: the middle of the edges the step crosses.
                    edge: if lit {
                        0.5 * (lo + 1 + hi) as f32 * self.plan.stripe_width - 0.5
                    } else {
                        0.0
                    },
                }
            }));
            // Stripe by stripe: the pixels after change k − 1 up to change k share a code and
            // have changes[..k] before them; unlit stripes are skipped whole.
            let mut start = 0;
            for k in 0..changes.len() + 1 {
                let end = changes.get(k).map_or(len.saturating_sub(1), |e| e.at);
                let c = codes[at(start)];
                if c != INVALID {
                    for a in start..end + 1 {
                        fits[at(a)] = LineFit::of(
                            &self.scan_back(&changes[..k], a),
                            &self.scan_ahead(&changes[k..], a),
                        );
                    }
                }
                start = end + 1;
            }
        }
    }

    /// The scan from the pixel at line position `a` towards the line's start, over the
    /// changes before it (nearest last). The code on a change's near side is the one the scan
    /// holds there (the pixel's own, then each change's far side), as in the shader.
    fn scan_back(&self, changes: &[Change], a: usize) -> Scan {
        let mut out = Scan::default();
        for e in changes.iter().rev() {
            // The change is first seen at the pixel e.at, d steps from the scanned pixel.
            let d = a - e.at;
            if d > self.plan.search_radius as usize || e.before == INVALID {
                break;
            }
            if !take(&mut out, e, e.back_sign, -(d as f32)) {
                break;
            }
        }
        out
    }

    /// The scan from the pixel at line position `a` towards the line's end, over the changes
    /// at and after it (nearest first).
    fn scan_ahead(&self, changes: &[Change], a: usize) -> Scan {
        let mut out = Scan::default();
        for e in changes {
            // The change is first seen at the pixel e.at + 1, d steps from the scanned pixel.
            let d = e.at + 1 - a;
            if d > self.plan.search_radius as usize || e.after == INVALID {
                break;
            }
            if !take(&mut out, e, -e.back_sign, (d - 1) as f32) {
                break;
            }
        }
        out
    }

    /// See `refine` in the shader. `fits` holds every valid pixel's [`LineFit`]: the
    /// neighbouring lines' fits at the same position are those pixels' own, so each is
    /// computed once.
    pub(super) fn refine(&self, codes: &[u32], fits: &[LineFit], p: usize) -> (f32, f32) {
        let plan = &self.plan;
        let c = codes[p];
        if c == INVALID {
            return (f32::NAN, 0.0);
        }
        // Lines beside this one: the next rows (column codes) or columns (row codes).
        let (across, across_limit, across_step) = if plan.scan_axis == 1 {
            (p % self.width, self.width, 1)
        } else {
            (p / self.width, self.height, self.width)
        };
        let own = &fits[p];
        let contrast = ((self.level(plan.white, p) - self.level(plan.black, p)) / 255.0).min(1.0);
        if own.state == FitState::Usable {
            let mut sums = FitSums {
                m: own.moments,
                ..FitSums::default()
            };
            let mut lines = 0;
            for k in 1..=(plan.fit_lines / 2) as usize {
                for side in 0..2 {
                    let (q, off) = if side == 0 {
                        if k > across {
                            continue;
                        }
                        (p - k * across_step, -(k as f32))
                    } else {
                        if across + k >= across_limit {
                            continue;
                        }
                        (p + k * across_step, k as f32)
                    };
                    let cq = codes[q];
                    if cq == INVALID || cq.max(c) - cq.min(c) > MAX_JUMP {
                        continue;
                    }
                    // The same run of stripes: a usable fit whose steps go the same ways.
                    let line = &fits[q];
                    if line.state != FitState::Usable || line.back_sign != own.back_sign {
                        continue;
                    }
                    sums.add(&line.moments, off);
                    lines += 1;
                }
            }
            if let Some(coord) = sums.solve(lines > 0) {
                return (coord, contrast);
            }
        }
        if own.state == FitState::Broken {
            return (f32::NAN, 0.0);
        }
        (
            c as f32 * plan.stripe_width + 0.5 * (plan.stripe_width - 1.0),
            0.5 * contrast,
        )
    }
}

/// The normal equations of coord = c0 + c1·along + c2·across over the lines of a fit, by
/// their distinct entries: every boundary has the regressors (1, pos, across), so a line at
/// offset a across adds its moments, a·(w, wp, we) and a²·w. These are the sums `accumulate`
/// in the shader forms (its matrix holds each off-diagonal sum twice), term for term in the
/// same order, so the two solve the same system.
#[derive(Default)]
struct FitSums {
    m: Moments,
    a_w: f32,
    a_wp: f32,
    a_we: f32,
    aa_w: f32,
}

impl FitSums {
    /// Adds the line with moments `sc` at offset `a` across (the own line, at 0, starts the
    /// sums: its a-terms are zeros).
    fn add(&mut self, sc: &Moments, a: f32) {
        let m = &mut self.m;
        m.w += sc.w;
        m.wp += sc.wp;
        m.wpp += sc.wpp;
        m.we += sc.we;
        m.wpe += sc.wpe;
        self.a_w += a * sc.w;
        self.a_wp += a * sc.wp;
        self.a_we += a * sc.we;
        self.aa_w += a * a * sc.w;
    }

    /// c0 by Cramer's rule, or `None` for a singular system. Without `across` lines (one
    /// line only) the across term is undetermined and fixed at zero, as in the shader.
    fn solve(&self, across: bool) -> Option<f32> {
        let m = &self.m;
        let (a_w, a_wp, aa_w) = if across {
            (self.a_w, self.a_wp, self.aa_w)
        } else {
            (0.0, 0.0, 1.0)
        };
        let (m0, m1, m2) = ([m.w, m.wp, a_w], [m.wp, m.wpp, a_wp], [a_w, a_wp, aa_w]);
        let det = det3(m0, m1, m2);
        (det.abs() > 1e-9).then(|| det3([m.we, m.wpe, self.a_we], m1, m2) / det)
    }
}

/// A place along a scan line where the code changes, between the pixel at line position `at`
/// and the next: the codes on either side (either may be [`INVALID`]), the crossing there,
/// the sign of the stripe step read towards the line's start (ahead it is the opposite),
/// whether the step continues a run (both sides lit, at most [`MAX_JUMP`] stripes) and the
/// boundary's projector coordinate.
#[derive(Clone, Copy)]
pub(super) struct Change {
    at: usize,
    before: u32,
    after: u32,
    crossing: [f32; 2],
    back_sign: i8,
    continues: bool,
    edge: f32,
}

/// One step of `scan` in the shader, at change `e` met with step sign `sign`: adds the
/// boundary at `pos_a` + its crossing, or ends the scan (`false`).
#[inline(always)]
fn take(out: &mut Scan, e: &Change, sign: i8, pos_a: f32) -> bool {
    if !e.continues || (out.n > 0 && sign != out.step_sign) {
        if out.n == 0 {
            out.first = 2;
        }
        return false;
    }
    // Positions are relative to the scanned pixel, as in the shader.
    let [t, weight] = e.crossing;
    let pos = pos_a + t;
    if out.n > 0 && pos.abs() > FIT_SPAN {
        return false;
    }
    out.m.w += weight;
    out.m.wp += weight * pos;
    out.m.wpp += weight * pos * pos;
    out.m.we += weight * e.edge;
    out.m.wpe += weight * pos * e.edge;
    if out.n == 0 {
        out.first = 1;
        out.step_sign = sign;
    }
    out.n += 1;
    usize::from(out.n) < FIT_EDGES
}

/// Pixels per block of the change search along a row.
const CHANGE_BLOCK: usize = 16;

/// Boundaries used for one side of a subpixel fit (see `scan` in the shader).
const FIT_EDGES: usize = shader::FIT_EDGES as usize;
/// Farthest boundary used in a fit, in camera pixels.
const FIT_SPAN: f32 = shader::FIT_SPAN;
/// Largest stripe step between neighbouring pixels that continues a run (stripes finer than a
/// camera pixel); such steps cross at mid-pixel with weight [`JUMP_WEIGHT`].
const MAX_JUMP: u32 = shader::MAX_JUMP;
/// Fit weight of a multi-stripe step.
const JUMP_WEIGHT: f32 = shader::JUMP_WEIGHT;

/// Boundaries as the weighted moments of the fit: with pos the camera position along the scan
/// axis relative to the pixel, edge the boundary's projector coordinate and w its weight, the
/// sums of w, w·pos, w·pos², w·edge and w·pos·edge (the shader's `Scan` fields).
#[derive(Default, Clone, Copy)]
struct Moments {
    w: f32,
    wp: f32,
    wpp: f32,
    we: f32,
    wpe: f32,
}

/// The boundaries one scan found (the shader's `Scan`). `first`: 0 = no boundary, 1 = a
/// boundary, 2 = the first step broke the run.
#[derive(Default, Clone, Copy)]
struct Scan {
    m: Moments,
    n: u8,
    first: u8,
    step_sign: i8,
}

/// What a pixel's own line gives the fits (its own and its neighbours'), from its two scans:
/// their moments together (the shader's `both`), whether they make a fit, and the stripe
/// step's direction towards the line's start. Small, so that a band's fits stay in cache.
#[derive(Default, Clone, Copy)]
pub(super) struct LineFit {
    moments: Moments,
    state: FitState,
    back_sign: i8,
}

/// How a pixel's two scans end.
#[derive(Default, Clone, Copy, PartialEq, Eq)]
enum FitState {
    /// A boundary on each side, the stripes running one way through the pixel.
    Usable,
    /// Both first steps broke the run: a wrong code.
    Broken,
    /// Otherwise: the stripe centre.
    #[default]
    Centre,
}

impl LineFit {
    fn of(lo: &Scan, hi: &Scan) -> Self {
        let state = if lo.first == 1 && hi.first == 1 && lo.step_sign == -hi.step_sign {
            FitState::Usable
        } else if lo.first == 2 && hi.first == 2 {
            FitState::Broken
        } else {
            FitState::Centre
        };
        let (a, b) = (&lo.m, &hi.m);
        LineFit {
            moments: Moments {
                w: a.w + b.w,
                wp: a.wp + b.wp,
                wpp: a.wpp + b.wpp,
                we: a.we + b.we,
                wpe: a.wpe + b.wpe,
            },
            state,
            back_sign: lo.step_sign,
        }
    }
}

/// The prefix XOR of the bits from the top, in five shifts (no data-dependent loop, so that
/// `classify` vectorises).
fn gray_to_binary(g: u32) -> u32 {
    let mut b = g ^ (g >> 16);
    b ^= b >> 8;
    b ^= b >> 4;
    b ^= b >> 2;
    b ^ (b >> 1)
}

/// The Gray code of `b`.
pub(crate) fn binary_to_gray(b: u32) -> u32 {
    b ^ (b >> 1)
}
