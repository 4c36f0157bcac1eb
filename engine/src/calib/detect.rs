//! Chessboard inner-corner detection in pure Rust: saddle points of the smoothed image, refined
//! to subpixel by OpenCV's `cornerSubPix` iteration, then the board grown as a lattice from a
//! seed corner. Corners come out row-major (rows along the board's `cols` axis), rows and
//! columns turning clockwise in the image as OpenCV's do; a board of this kind looks the same
//! after a half turn, and of the two orders the one starting nearer the image's top-left corner
//! is taken (OpenCV's own choice between them follows its quad-graph search, not the image).

use std::collections::{HashMap, VecDeque};

use nalgebra::{Point2, Vector2};

use crate::calib::corners::Board;

/// A grey image as f32 samples.
pub struct Gray<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Samples, row-major.
    pub pixels: &'a [u8],
}

fn gaussian_blur(src: &[f32], w: usize, h: usize, sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil() as usize;
    let kernel: Vec<f32> = (0..=2 * r)
        .map(|i| (-((i as f32 - r as f32).powi(2)) / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / sum).collect();
    // Rows padded by replicating their ends, so that the inner loops need no bounds logic.
    let mut tmp = vec![0.0f32; w * h];
    let mut padded = vec![0.0f32; w + 2 * r];
    for y in 0..h {
        let row = &src[y * w..(y + 1) * w];
        padded[..r].fill(row[0]);
        padded[r..r + w].copy_from_slice(row);
        padded[r + w..].fill(row[w - 1]);
        let out = &mut tmp[y * w..(y + 1) * w];
        for (k, c) in kernel.iter().enumerate() {
            for (o, v) in out.iter_mut().zip(&padded[k..k + w]) {
                *o += c * v;
            }
        }
    }
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        let dst = &mut out[y * w..(y + 1) * w];
        for (k, c) in kernel.iter().enumerate() {
            let yy = (y + k).saturating_sub(r).min(h - 1);
            for (o, v) in dst.iter_mut().zip(&tmp[yy * w..(yy + 1) * w]) {
                *o += c * v;
            }
        }
    }
    out
}

/// Saddle-point candidates: local maxima of −det(Hessian) of the smoothed image.
fn saddle_candidates(img: &Gray, max_count: usize) -> Vec<(Point2<f64>, f32)> {
    let (w, h) = (img.width, img.height);
    let src: Vec<f32> = img.pixels.iter().map(|&v| f32::from(v)).collect();
    let s = gaussian_blur(&src, w, h, 1.5);
    let d = 2usize;
    let mut resp = vec![0.0f32; w * h];
    for y in d..h.saturating_sub(d) {
        for x in d..w.saturating_sub(d) {
            let at = |xx: usize, yy: usize| s[yy * w + xx];
            let ixx = at(x + d, y) - 2.0 * at(x, y) + at(x - d, y);
            let iyy = at(x, y + d) - 2.0 * at(x, y) + at(x, y - d);
            let ixy =
                (at(x + d, y + d) - at(x + d, y - d) - at(x - d, y + d) + at(x - d, y - d)) / 4.0;
            resp[y * w + x] = (ixy * ixy - ixx * iyy).max(0.0);
        }
    }
    let max = resp.iter().copied().fold(0.0f32, f32::max);
    let nms = 4isize;
    let mut out = Vec::new();
    for y in nms as usize..h.saturating_sub(nms as usize) {
        for x in nms as usize..w.saturating_sub(nms as usize) {
            let v = resp[y * w + x];
            if v <= 0.01 * max {
                continue;
            }
            // Cheap 3x3 test first: most pixels fail it.
            let local = [
                (-1isize, -1isize),
                (0, -1),
                (1, -1),
                (-1, 0),
                (1, 0),
                (-1, 1),
                (0, 1),
                (1, 1),
            ];
            // Ties go to the pixel first in raster order, so that a flat maximum keeps one.
            let beats = |dx: isize, dy: isize| {
                let q = resp[(y as isize + dy) as usize * w + (x as isize + dx) as usize];
                q > v || (q == v && (dy < 0 || (dy == 0 && dx < 0)))
            };
            if local.iter().any(|&(dx, dy)| beats(dx, dy)) {
                continue;
            }
            let is_max = (-nms..=nms)
                .all(|dy| (-nms..=nms).all(|dx| (dx == 0 && dy == 0) || !beats(dx, dy)));
            if is_max {
                out.push((Point2::new(x as f64, y as f64), v));
            }
        }
    }
    out.sort_by(|a, b| b.1.total_cmp(&a.1));
    out.truncate(max_count);
    out
}

/// Samples on the ring of radius `r` around `p`.
const RING: usize = 32;

/// The ring of [`RING`] samples around `p`, with its least and greatest value.
fn ring(img: &Gray, p: Point2<f64>, r: f64) -> ([f64; RING], f64, f64) {
    let mut ring = [0.0; RING];
    for (k, v) in ring.iter_mut().enumerate() {
        let a = std::f64::consts::TAU * k as f64 / RING as f64;
        *v = sample(img, p.x + r * a.cos(), p.y + r * a.sin());
    }
    let (lo, hi) = ring
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    (ring, lo, hi)
}

/// True when the ring of radius `r` around `p` crosses its mean exactly four times with at
/// least `contrast` levels between its extremes: the dark–light–dark–light of a chessboard
/// corner, which edges, blobs and texture do not have.
fn is_board_corner(img: &Gray, p: Point2<f64>, r: f64, contrast: f64) -> bool {
    let (ring, lo, hi) = ring(img, p, r);
    let mean = ring.iter().sum::<f64>() / RING as f64;
    let crossings = (0..RING)
        .filter(|&k| (ring[k] > mean) != (ring[(k + 1) % RING] > mean))
        .count();
    crossings == 4 && hi - lo >= contrast
}

/// How far the ring around `p` is from point symmetry (a chessboard corner looks the same
/// rotated by 180°; a corner where a square meets the paper's edge does not): mean
/// |I(a) − I(a + π)| over the ring's range.
fn asymmetry(img: &Gray, p: Point2<f64>, r: f64) -> f64 {
    let (ring, lo, hi) = ring(img, p, r);
    (0..RING / 2)
        .map(|k| (ring[k] - ring[k + RING / 2]).abs())
        .sum::<f64>()
        / (RING / 2) as f64
        / (hi - lo).max(1.0)
}

/// Bilinear sample with replicated borders (OpenCV's `getRectSubPix`).
pub(crate) fn sample(img: &Gray, x: f64, y: f64) -> f64 {
    let (w, h) = (img.width as isize, img.height as isize);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let at = |xx: isize, yy: isize| {
        f64::from(img.pixels[yy.clamp(0, h - 1) as usize * img.width + xx.clamp(0, w - 1) as usize])
    };
    let (xi, yi) = (x0 as isize, y0 as isize);
    (1.0 - fy) * ((1.0 - fx) * at(xi, yi) + fx * at(xi + 1, yi))
        + fy * ((1.0 - fx) * at(xi, yi + 1) + fx * at(xi + 1, yi + 1))
}

/// OpenCV's `cornerSubPix`: the point where the Gaussian-weighted image gradients of a
/// (2·half+1)² window are orthogonal to the offsets, iterated until it moves less than `eps`.
pub fn corner_subpix(
    img: &Gray,
    start: Point2<f64>,
    half: usize,
    max_iter: usize,
    eps: f64,
) -> Point2<f64> {
    let win = 2 * half + 1;
    let mask: Vec<f64> = (0..win * win)
        .map(|k| {
            let (i, j) = (k / win, k % win);
            let y = (i as f64 - half as f64) / half as f64;
            let x = (j as f64 - half as f64) / half as f64;
            (-y * y).exp() * (-x * x).exp()
        })
        .collect();
    let mut c = start;
    let mut patch = vec![0.0f64; (win + 2) * (win + 2)];
    for _ in 0..max_iter {
        // Every patch sample shares one fractional offset: weights once, then integer reads
        // (bounds-checked only when the patch touches the image border).
        let off = (win + 1) as f64 / 2.0;
        let (x0, y0) = ((c.x - off).floor(), (c.y - off).floor());
        let (fx, fy) = (c.x - off - x0, c.y - off - y0);
        let (w00, w01, w10, w11) = (
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        );
        let (xi, yi) = (x0 as isize, y0 as isize);
        let n = (win + 2) as isize;
        let inside =
            xi >= 0 && yi >= 0 && xi + n < img.width as isize && yi + n < img.height as isize;
        for i in 0..win + 2 {
            for j in 0..win + 2 {
                patch[i * (win + 2) + j] = if inside {
                    let at = |dx: usize, dy: usize| {
                        f64::from(
                            img.pixels[(yi as usize + i + dy) * img.width + xi as usize + j + dx],
                        )
                    };
                    w00 * at(0, 0) + w01 * at(1, 0) + w10 * at(0, 1) + w11 * at(1, 1)
                } else {
                    sample(img, c.x - off + j as f64, c.y - off + i as f64)
                };
            }
        }
        let (mut a, mut b, mut cc, mut bb1, mut bb2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..win {
            let py = i as f64 - half as f64;
            for j in 0..win {
                let m = mask[i * win + j];
                let p = |ii: usize, jj: usize| patch[ii * (win + 2) + jj];
                let tgx = p(i + 1, j + 2) - p(i + 1, j);
                let tgy = p(i + 2, j + 1) - p(i, j + 1);
                let (gxx, gxy, gyy) = (tgx * tgx * m, tgx * tgy * m, tgy * tgy * m);
                let px = j as f64 - half as f64;
                a += gxx;
                b += gxy;
                cc += gyy;
                bb1 += gxx * px + gxy * py;
                bb2 += gxy * px + gyy * py;
            }
        }
        let det = a * cc - b * b;
        if det.abs() <= f64::EPSILON * f64::EPSILON {
            break;
        }
        let next = Point2::new(
            c.x + (cc * bb1 - b * bb2) / det,
            c.y + (-b * bb1 + a * bb2) / det,
        );
        let moved = (next - c).norm();
        c = next;
        if c.x < 0.0
            || c.y < 0.0
            || c.x >= img.width as f64
            || c.y >= img.height as f64
            || moved <= eps
        {
            break;
        }
    }
    if (c - start).norm() > half as f64 {
        start
    } else {
        c
    }
}

/// Chessboard-corner candidates: the strongest `max_count` saddle points, refined to subpixel,
/// that look like a corner where four squares meet, at least 3 px apart.
pub(crate) fn board_corner_candidates(img: &Gray, max_count: usize) -> Vec<Point2<f64>> {
    let mut pts: Vec<Point2<f64>> = Vec::new();
    for (p, _) in &saddle_candidates(img, max_count) {
        let q = corner_subpix(img, *p, 3, 20, 0.01);
        if pts.iter().all(|o| (o - q).norm() > 3.0)
            && [3.0, 5.0].iter().all(|&r| is_board_corner(img, q, r, 30.0))
        {
            pts.push(q);
        }
    }
    pts
}

/// Grows a lattice of candidates from `seed`; returns grid index → candidate index.
pub(crate) fn grow(points: &[Point2<f64>], seed: usize) -> Option<HashMap<(i32, i32), usize>> {
    let p0 = points[seed];
    let mut near: Vec<(f64, usize)> = points
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != seed)
        .map(|(i, p)| ((p - p0).norm(), i))
        .collect();
    near.sort_by(|a, b| a.0.total_cmp(&b.0));
    let u = points[near.first()?.1] - p0;
    let v = near
        .iter()
        .map(|&(_, i)| points[i] - p0)
        .find(|d| (d.normalize().dot(&u.normalize())).abs() < 0.5)?;
    let mut grid: HashMap<(i32, i32), usize> = HashMap::new();
    let mut used = vec![false; points.len()];
    grid.insert((0, 0), seed);
    used[seed] = true;
    let mut queue = VecDeque::from([(0i32, 0i32)]);
    while let Some((i, j)) = queue.pop_front() {
        let p = points[grid[&(i, j)]];
        // Local lattice vectors from known neighbours (perspective changes them across the board).
        let step = |di: i32, dj: i32, fallback: Vector2<f64>| {
            if let Some(&n) = grid.get(&(i + di, j + dj)) {
                return points[n] - p;
            }
            if let Some(&n) = grid.get(&(i - di, j - dj)) {
                return p - points[n];
            }
            fallback
        };
        let (lu, lv) = (step(1, 0, u), step(0, 1, v));
        for (di, dj, d) in [(1, 0, lu), (-1, 0, -lu), (0, 1, lv), (0, -1, -lv)] {
            let key = (i + di, j + dj);
            if grid.contains_key(&key) {
                continue;
            }
            let guess = p + d;
            let tol = 0.3 * d.norm();
            let best = points
                .iter()
                .enumerate()
                .filter(|(k, _)| !used[*k])
                .map(|(k, q)| ((q - guess).norm(), k))
                .filter(|(dist, _)| *dist < tol)
                .min_by(|a, b| a.0.total_cmp(&b.0));
            if let Some((_, k)) = best {
                grid.insert(key, k);
                used[k] = true;
                queue.push_back(key);
            }
        }
    }
    Some(grid)
}

/// The board's inner corners, row-major (see the module doc), or `None` when no complete board
/// of `board.cols` × `board.rows` is found.
pub fn find_chessboard(img: &Gray, board: &Board) -> Option<Vec<Point2<f64>>> {
    let (cols, rows) = (board.cols as i32, board.rows as i32);
    let pts = board_corner_candidates(img, 8 * board.corner_count() + 50);
    for seed in 0..pts.len().min(30) {
        let Some(grid) = grow(&pts, seed) else {
            continue;
        };
        let (imin, imax) = (
            grid.keys().map(|k| k.0).min()?,
            grid.keys().map(|k| k.0).max()?,
        );
        let (jmin, jmax) = (
            grid.keys().map(|k| k.1).min()?,
            grid.keys().map(|k| k.1).max()?,
        );
        let (ni, nj) = (imax - imin + 1, jmax - jmin + 1);
        // The lattice may run one line past the board where squares meet the paper's edge: of
        // the complete windows of the board's size, keep the most point-symmetric one.
        let mut best: Option<(f64, i32, i32, bool)> = None;
        for transposed in [false, true] {
            let (wi, wj) = if transposed {
                (rows, cols)
            } else {
                (cols, rows)
            };
            for i0 in imin..=imax - wi + 1 {
                for j0 in jmin..=jmax - wj + 1 {
                    let keys: Vec<(i32, i32)> = (0..wi)
                        .flat_map(|a| (0..wj).map(move |b| (i0 + a, j0 + b)))
                        .collect();
                    if !keys.iter().all(|k| grid.contains_key(k)) {
                        continue;
                    }
                    let score: f64 = keys.iter().map(|k| asymmetry(img, pts[grid[k]], 5.0)).sum();
                    if best.is_none_or(|b| score < b.0) {
                        best = Some((score, i0, j0, transposed));
                    }
                }
            }
        }
        let Some((_, imin, jmin, transposed)) = best else {
            continue;
        };
        // Corners outside the window that look as point-symmetric as those inside are inner
        // corners too: the board is larger than the one asked for, which is no match.
        let (wi, wj) = if transposed {
            (rows, cols)
        } else {
            (cols, rows)
        };
        let in_window =
            |k: &(i32, i32)| k.0 >= imin && k.0 < imin + wi && k.1 >= jmin && k.1 < jmin + wj;
        let mut inner: Vec<f64> = grid
            .iter()
            .filter(|(k, _)| in_window(k))
            .map(|(_, &i)| asymmetry(img, pts[i], 5.0))
            .collect();
        inner.sort_by(f64::total_cmp);
        let typical = inner[inner.len() / 2];
        let look_inner = grid
            .iter()
            .filter(|(k, _)| !in_window(k))
            .filter(|(_, &i)| asymmetry(img, pts[i], 5.0) <= 2.0 * typical)
            .count();
        if look_inner > (cols.min(rows) / 2) as usize {
            return None;
        }
        let _ = (ni, nj);
        // Index (c, r) on the board: c along the `cols` axis, r along the `rows` axis.
        let at = |c: i32, r: i32| {
            let key = if transposed {
                (imin + r, jmin + c)
            } else {
                (imin + c, jmin + r)
            };
            pts[grid[&key]]
        };
        // Orientation: rows and columns turn clockwise in the image (row direction × column
        // direction > 0 with y down, as OpenCV's detector has them), and of the two such
        // orderings, a half turn apart (the board looks the same either way), the one whose
        // first corner is nearer the image's top-left corner.
        let row_dir = at(cols - 1, 0) - at(0, 0);
        let col_dir = at(0, rows - 1) - at(0, 0);
        let flip_r = row_dir.x * col_dir.y - row_dir.y * col_dir.x < 0.0;
        let first = |half_turn: bool| {
            let (c, r) = if half_turn {
                (cols - 1, if flip_r { 0 } else { rows - 1 })
            } else {
                (0, if flip_r { rows - 1 } else { 0 })
            };
            at(c, r)
        };
        let half_turn = first(true).x + first(true).y < first(false).x + first(false).y;
        let flip_c = half_turn;
        let flip_r = flip_r != half_turn;
        let mut out = Vec::with_capacity(board.corner_count());
        for r in 0..rows {
            for c in 0..cols {
                let cc = if flip_c { cols - 1 - c } else { c };
                let rr = if flip_r { rows - 1 - r } else { r };
                out.push(corner_subpix(img, at(cc, rr), 5, 30, 0.001));
            }
        }
        return Some(out);
    }
    None
}

/// `img` as the detectors take it, or an error naming `path` (calibration images are 8-bit).
pub fn gray_u8<'a>(
    img: &'a crate::image::GrayImage,
    path: &std::path::Path,
) -> crate::Result<Gray<'a>> {
    let crate::image::Pixels::U8(pixels) = &img.pixels else {
        return Err(crate::Error::invalid(
            path,
            "bit depth",
            "calibration images must be 8-bit",
        ));
    };
    Ok(Gray {
        width: img.width as usize,
        height: img.height as usize,
        pixels,
    })
}

/// Detects the board in every image file (in parallel over the available cores): the corner
/// set of the images where it was found, and the images where it was not. Unreadable files and
/// images of different sizes are errors.
pub fn detect_in_files(
    files: &[std::path::PathBuf],
    board: &Board,
) -> crate::Result<(crate::calib::CornerSet, Vec<std::path::PathBuf>)> {
    type Found = crate::Result<((u32, u32), Option<Vec<Point2<f64>>>)>;
    let one = |file: &std::path::PathBuf| -> Found {
        let img = crate::image::read_image(file)?;
        let gray = gray_u8(&img, file)?;
        Ok(((img.width, img.height), find_chessboard(&gray, board)))
    };
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .max(1);
    crate::image::common_size(files, threads)?;
    let results = arch3d_kernels::par::map(files, threads, |f| one(f));
    let mut views = Vec::new();
    let mut missing = Vec::new();
    let mut size = None;
    for (file, r) in files.iter().zip(results) {
        let (dims, corners) = r?;
        let first = *size.get_or_insert(dims);
        if first != dims {
            return Err(crate::Error::invalid(
                file,
                "size",
                format!(
                    "{}x{}, but the first image is {}x{}",
                    dims.0, dims.1, first.0, first.1
                ),
            ));
        }
        let name = file
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        match corners {
            Some(corners) => views.push(crate::calib::CornerView { name, corners }),
            None => missing.push(file.clone()),
        }
    }
    Ok((
        crate::calib::CornerSet {
            image_size: size.unwrap_or((0, 0)),
            views,
        },
        missing,
    ))
}
