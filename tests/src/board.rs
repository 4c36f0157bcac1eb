//! A small chessboard-corner locator for the tests: the inner corners of a clean, fully visible
//! board are the strongest saddle points of the smoothed image (negative Hessian determinant).
//! It only needs to give the board's corner hull; the calibration suite has the real detector.

/// Box-blurs `img` (`w`×`h`, f32) `passes` times with radius `r`.
fn blur(img: &[f32], w: usize, h: usize, r: usize, passes: usize) -> Vec<f32> {
    let mut a = img.to_vec();
    let mut b = vec![0.0f32; a.len()];
    for _ in 0..passes {
        for y in 0..h {
            for x in 0..w {
                let (x0, x1) = (x.saturating_sub(r), (x + r).min(w - 1));
                let s: f32 = a[y * w + x0..=y * w + x1].iter().sum();
                b[y * w + x] = s / (x1 - x0 + 1) as f32;
            }
        }
        for y in 0..h {
            for x in 0..w {
                let (y0, y1) = (y.saturating_sub(r), (y + r).min(h - 1));
                let s: f32 = (y0..=y1).map(|yy| b[yy * w + x]).sum();
                a[y * w + x] = s / (y1 - y0 + 1) as f32;
            }
        }
    }
    a
}

/// The `count` strongest saddle points at least `min_dist` pixels apart, as (x, y).
pub fn saddle_points(
    gray: &[u8],
    w: usize,
    h: usize,
    count: usize,
    min_dist: f64,
) -> Vec<(f64, f64)> {
    let img: Vec<f32> = gray.iter().map(|&v| f32::from(v)).collect();
    let s = blur(&img, w, h, 2, 2);
    let d = 3usize;
    let mut resp = vec![0.0f32; w * h];
    for y in d..h - d {
        for x in d..w - d {
            let at = |xx: usize, yy: usize| s[yy * w + xx];
            let ixx = at(x + d, y) - 2.0 * at(x, y) + at(x - d, y);
            let iyy = at(x, y + d) - 2.0 * at(x, y) + at(x, y - d);
            let ixy =
                (at(x + d, y + d) - at(x + d, y - d) - at(x - d, y + d) + at(x - d, y - d)) / 4.0;
            resp[y * w + x] = (ixy * ixy - ixx * iyy).max(0.0);
        }
    }
    let mut order: Vec<usize> = (0..resp.len()).filter(|&i| resp[i] > 0.0).collect();
    order.sort_by(|&a, &b| resp[b].total_cmp(&resp[a]));
    let mut picked: Vec<(f64, f64)> = Vec::new();
    for i in order {
        let p = ((i % w) as f64, (i / w) as f64);
        if picked
            .iter()
            .all(|q| (q.0 - p.0).hypot(q.1 - p.1) >= min_dist)
        {
            picked.push(p);
            if picked.len() == count {
                break;
            }
        }
    }
    picked
}

/// Convex hull (counter-clockwise in image coordinates) by the monotone chain.
pub fn convex_hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut hull: Vec<(f64, f64)> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// True when `p` lies inside the convex polygon `hull` (from [`convex_hull`]).
pub fn inside(hull: &[(f64, f64)], p: (f64, f64)) -> bool {
    let n = hull.len();
    n >= 3
        && (0..n).all(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % n]);
            (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0) >= 0.0
        })
}
