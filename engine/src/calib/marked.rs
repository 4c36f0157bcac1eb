//! The chessboard with identification marks (Arch3D §4.4, Fig. 15): a chessboard whose white
//! squares carry, or do not carry, a black dot at their centre, the dots laid out at random so
//! that any patch of a few dozen squares is found in one place of the board only. A camera
//! that sees part of the board then knows which corner is which, which the slider-stage
//! calibration needs: the head moves over a board much larger than one view.
//!
//! Squares are indexed (sx, sy) with sx in 0..=cols and sy in 0..=rows; square (sx, sy) spans
//! x in [(sx − 1)·square, sx·square] and y likewise, so the inner corner (c, r) at (c, r)·square
//! is the common corner of squares (c..=c + 1, r..=r + 1), and corner indices are row-major as
//! [`Board::point`] has them. A square is black when sx + sy is even.

use nalgebra::{Matrix2, Point2, Vector2};
use serde::{Deserialize, Serialize};

use crate::calib::corners::Board;
use crate::calib::detect::{board_corner_candidates, corner_subpix, grow, sample, Gray};

/// Radius of a mark as a share of the square's side: small enough to stay clear of the
/// corners' refinement windows, large enough to read through a couple of pixels of blur.
pub const MARK_RADIUS: f64 = 0.22;

/// Fewest white squares whose marks must be read before a view is identified.
pub const MIN_READ_SQUARES: usize = 12;

/// How many more disagreeing squares the second-best placement must have than the best.
const MIN_MARGIN: usize = 4;

/// A chessboard with identification marks.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkedBoard {
    /// Inner corners per row.
    pub cols: u32,
    /// Inner corners per column.
    pub rows: u32,
    /// Square side, mm.
    pub square_mm: f64,
    /// Per square, row-major over (cols + 1) × (rows + 1): whether it carries a mark (only
    /// white squares do).
    marks: Vec<bool>,
}

/// The board as JSON: the layout is a picture, one string per row of squares, `#` black,
/// `o` white with a mark, `-` white without.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkedBoardRecord {
    /// Inner corners per row.
    pub cols: u32,
    /// Inner corners per column.
    pub rows: u32,
    /// Square side, mm.
    pub square_mm: f64,
    /// Mark radius as a share of the square's side.
    pub mark_radius: f64,
    /// Rows of squares, y = 0 first.
    pub layout: Vec<String>,
}

impl MarkedBoard {
    /// A board of `cols` × `rows` inner corners whose marks are drawn from `seed` (a fair coin
    /// per white square).
    pub fn generate(cols: u32, rows: u32, square_mm: f64, seed: u64) -> Self {
        let (w, h) = (cols as usize + 1, rows as usize + 1);
        let mut state = seed ^ 0x9E37_79B9_7F4A_7C15;
        let mut marks = vec![false; w * h];
        for sy in 0..h {
            for sx in 0..w {
                // splitmix64: a fixed, documented stream, so a printed board can be remade.
                state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut z = state;
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                z ^= z >> 31;
                marks[sy * w + sx] = (sx + sy) % 2 == 1 && z & 1 == 1;
            }
        }
        Self {
            cols,
            rows,
            square_mm,
            marks,
        }
    }

    /// The plain chessboard of the same corners.
    pub fn board(&self) -> Board {
        Board {
            cols: self.cols,
            rows: self.rows,
            square: self.square_mm,
        }
    }

    fn squares(&self) -> (i64, i64) {
        (i64::from(self.cols) + 1, i64::from(self.rows) + 1)
    }

    /// Whether square (sx, sy) is black (`None` off the board).
    pub fn is_black(&self, sx: i64, sy: i64) -> Option<bool> {
        let (w, h) = self.squares();
        ((0..w).contains(&sx) && (0..h).contains(&sy)).then_some((sx + sy) % 2 == 0)
    }

    /// Whether square (sx, sy) carries a mark (`None` off the board).
    pub fn has_mark(&self, sx: i64, sy: i64) -> Option<bool> {
        let (w, h) = self.squares();
        ((0..w).contains(&sx) && (0..h).contains(&sy)).then(|| self.marks[(sy * w + sx) as usize])
    }

    /// Whether the printed board is dark at (x, y) mm on its plane (off the board: no).
    pub fn is_dark(&self, x_mm: f64, y_mm: f64) -> bool {
        let (u, v) = (x_mm / self.square_mm + 1.0, y_mm / self.square_mm + 1.0);
        let (sx, sy) = (u.floor() as i64, v.floor() as i64);
        match self.is_black(sx, sy) {
            None => false,
            Some(true) => true,
            Some(false) => {
                let (du, dv) = (u - sx as f64 - 0.5, v - sy as f64 - 0.5);
                self.has_mark(sx, sy) == Some(true) && du * du + dv * dv < MARK_RADIUS * MARK_RADIUS
            }
        }
    }

    /// The board as its JSON record.
    pub fn to_record(&self) -> MarkedBoardRecord {
        let (w, h) = self.squares();
        let layout = (0..h)
            .map(|sy| {
                (0..w)
                    .map(|sx| match (self.is_black(sx, sy), self.has_mark(sx, sy)) {
                        (Some(true), _) => '#',
                        (_, Some(true)) => 'o',
                        _ => '-',
                    })
                    .collect()
            })
            .collect();
        MarkedBoardRecord {
            cols: self.cols,
            rows: self.rows,
            square_mm: self.square_mm,
            mark_radius: MARK_RADIUS,
            layout,
        }
    }

    /// The board of a JSON record; the message names what is wrong.
    pub fn from_record(r: &MarkedBoardRecord) -> Result<Self, String> {
        if r.cols < 2 || r.rows < 2 {
            return Err(format!("{}x{} inner corners: at least 2x2", r.cols, r.rows));
        }
        if !(r.square_mm > 0.0 && r.square_mm.is_finite()) {
            return Err(format!("square_mm {} must be positive", r.square_mm));
        }
        if (r.mark_radius - MARK_RADIUS).abs() > 1e-9 {
            return Err(format!(
                "mark_radius {} (this detector reads marks of {MARK_RADIUS})",
                r.mark_radius
            ));
        }
        let (w, h) = (r.cols as usize + 1, r.rows as usize + 1);
        if r.layout.len() != h {
            return Err(format!(
                "layout has {} rows for {h} rows of squares",
                r.layout.len()
            ));
        }
        let mut marks = vec![false; w * h];
        for (sy, row) in r.layout.iter().enumerate() {
            let cells: Vec<char> = row.chars().collect();
            if cells.len() != w {
                return Err(format!(
                    "layout row {sy} has {} squares, not {w}",
                    cells.len()
                ));
            }
            for (sx, c) in cells.into_iter().enumerate() {
                let black = (sx + sy) % 2 == 0;
                marks[sy * w + sx] = match (c, black) {
                    ('#', true) => false,
                    ('o', false) => true,
                    ('-', false) => false,
                    _ => {
                        return Err(format!(
                            "layout row {sy} square {sx} is '{c}': a {} square is {}",
                            if black { "black" } else { "white" },
                            if black { "'#'" } else { "'o' or '-'" }
                        ))
                    }
                };
            }
        }
        Ok(Self {
            cols: r.cols,
            rows: r.rows,
            square_mm: r.square_mm,
            marks,
        })
    }
}

/// Corners of a marked board found in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkedView {
    /// Board corner index (row-major) and its pixel position, subpixel.
    pub corners: Vec<(usize, Point2<f64>)>,
    /// White squares whose mark was read.
    pub squares_read: usize,
    /// Of those, how many disagree with the board at the identified place.
    pub disagreeing: usize,
}

/// Why no marked board was identified in an image.
#[derive(Debug, Clone, PartialEq)]
pub enum MarkedFailure {
    /// No lattice of corners was found.
    NoLattice,
    /// Too few white squares were read to identify the view.
    TooFewSquares(usize),
    /// No place on the board agrees with the marks read.
    NoMatch {
        /// White squares read.
        read: usize,
        /// Disagreements at the best place.
        disagreeing: usize,
    },
    /// Two places on the board agree about as well.
    Ambiguous {
        /// Disagreements at the best place.
        best: usize,
        /// Disagreements at the second best.
        second: usize,
    },
}

impl std::fmt::Display for MarkedFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NoLattice => write!(f, "no chessboard corners form a lattice"),
            Self::TooFewSquares(n) => write!(
                f,
                "no mark identified: {n} white squares read, {MIN_READ_SQUARES} needed"
            ),
            Self::NoMatch { read, disagreeing } => write!(
                f,
                "no mark identified: of {read} marks read, {disagreeing} disagree with the board at its best place"
            ),
            Self::Ambiguous { best, second } => write!(
                f,
                "no mark identified: two places on the board fit ({best} and {second} marks disagree)"
            ),
        }
    }
}

/// One square of the lattice read from the image: its lattice index and whether it is white
/// and marked.
struct ReadSquare {
    i: i32,
    j: i32,
    white: bool,
    marked: bool,
}

/// Finds a marked board in `img`, part of it or all: the corners in view, each identified by
/// the marks around it.
pub fn find_marked_board(img: &Gray, board: &MarkedBoard) -> Result<MarkedView, MarkedFailure> {
    let pts = board_corner_candidates(img, 4000);
    // The largest lattice grown from any of the strongest seeds.
    let lattice = (0..pts.len().min(30))
        .filter_map(|seed| grow(&pts, seed))
        .max_by_key(|g| g.len())
        .filter(|g| g.len() >= 9)
        .ok_or(MarkedFailure::NoLattice)?;
    let squares = read_squares(img, &pts, &lattice);
    let read = squares.iter().filter(|s| s.white).count();
    if read < MIN_READ_SQUARES {
        return Err(MarkedFailure::TooFewSquares(read));
    }
    let (transform, offset, disagreeing) = identify(&squares, board)?;
    // The refinement window grows with the squares (a fifth of a side, 5 to 15 px): more
    // gradient pixels average more noise away, and stay clear of the marks.
    let side_px = median_side(&pts, &lattice);
    let half = ((side_px / 5.0).round() as usize).clamp(5, 15);
    let mut corners: Vec<(usize, Point2<f64>)> = lattice
        .iter()
        .filter_map(|(&(i, j), &k)| {
            let q = transform * Vector2::new(i, j) + offset;
            let inside =
                (0..board.cols as i32).contains(&q.x) && (0..board.rows as i32).contains(&q.y);
            inside.then(|| {
                (
                    q.y as usize * board.cols as usize + q.x as usize,
                    corner_subpix(img, pts[k], half, 30, 0.001),
                )
            })
        })
        .collect();
    corners.sort_by_key(|c| c.0);
    Ok(MarkedView {
        corners,
        squares_read: read,
        disagreeing,
    })
}

/// The median distance between lattice neighbours, pixels.
fn median_side(pts: &[Point2<f64>], lattice: &std::collections::HashMap<(i32, i32), usize>) -> f64 {
    let mut sides: Vec<f64> = lattice
        .iter()
        .filter_map(|(&(i, j), &k)| lattice.get(&(i + 1, j)).map(|&n| (pts[n] - pts[k]).norm()))
        .collect();
    sides.sort_by(f64::total_cmp);
    sides.get(sides.len() / 2).copied().unwrap_or(0.0)
}

/// Reads every lattice square whose four corners were found: white or black from the ring
/// between its centre and its corners, marked or not from its centre.
fn read_squares(
    img: &Gray,
    pts: &[Point2<f64>],
    lattice: &std::collections::HashMap<(i32, i32), usize>,
) -> Vec<ReadSquare> {
    struct Probe {
        i: i32,
        j: i32,
        ring: f64,
        centre: f64,
    }
    let mut probes = Vec::new();
    for &(i, j) in lattice.keys() {
        let corner = |di: i32, dj: i32| lattice.get(&(i + di, j + dj)).map(|&k| pts[k]);
        let (Some(a), Some(b), Some(c), Some(d)) =
            (corner(0, 0), corner(1, 0), corner(0, 1), corner(1, 1))
        else {
            continue;
        };
        let centre = Point2::from((a.coords + b.coords + c.coords + d.coords) / 4.0);
        let mean_at = |share: f64| {
            [a, b, c, d]
                .iter()
                .map(|p| {
                    sample(
                        img,
                        centre.x + share * (p.x - centre.x),
                        centre.y + share * (p.y - centre.y),
                    )
                })
                .sum::<f64>()
                / 4.0
        };
        // 0.55 of the way to a corner is 0.39 of a side from the centre: outside the mark,
        // inside the square; 0.08 of the way is well inside the mark.
        probes.push(Probe {
            i,
            j,
            ring: mean_at(0.55),
            centre: (mean_at(0.08) + sample(img, centre.x, centre.y)) / 2.0,
        });
    }
    // The two colours are the two parities of the lattice; the brighter parity is white.
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let level = |parity: i32| {
        median(
            probes
                .iter()
                .filter(|p| (p.i + p.j).rem_euclid(2) == parity)
                .map(|p| p.ring)
                .collect(),
        )
    };
    let (even, odd) = (level(0), level(1));
    let (white_parity, white, black) = if even > odd {
        (0, even, odd)
    } else {
        (1, odd, even)
    };
    let mid = (white + black) / 2.0;
    probes
        .into_iter()
        // A square whose ring disagrees with its parity's colour is not read at all.
        .filter(|p| ((p.i + p.j).rem_euclid(2) == white_parity) == (p.ring > mid))
        .map(|p| ReadSquare {
            i: p.i,
            j: p.j,
            white: p.ring > mid,
            marked: p.ring > mid && p.centre < (p.ring + black) / 2.0,
        })
        .collect()
}

/// The placement of the lattice on the board that the marks agree with: board corner =
/// `transform` · lattice corner + `offset`, and the number of squares that disagree.
fn identify(
    squares: &[ReadSquare],
    board: &MarkedBoard,
) -> Result<(Matrix2<i32>, Vector2<i32>, usize), MarkedFailure> {
    let whites: Vec<&ReadSquare> = squares.iter().filter(|s| s.white).collect();
    let mut scored: Vec<(usize, Matrix2<i32>, Vector2<i32>)> = Vec::new();
    for transform in dihedral() {
        // A square's centre (i + ½, j + ½) lands on square (sx, sy) at corner coordinates
        // (sx − ½, sy − ½): sx = T·(2i + 1, 2j + 1)/2 + offset + ½.
        let centre = |s: &ReadSquare| {
            let c = transform * Vector2::new(2 * s.i + 1, 2 * s.j + 1);
            Vector2::new((c.x + 1) / 2, (c.y + 1) / 2)
        };
        let at: Vec<Vector2<i32>> = whites.iter().map(|s| centre(s)).collect();
        let (min_x, max_x) = (at.iter().map(|v| v.x).min(), at.iter().map(|v| v.x).max());
        let (min_y, max_y) = (at.iter().map(|v| v.y).min(), at.iter().map(|v| v.y).max());
        let (Some(min_x), Some(max_x), Some(min_y), Some(max_y)) = (min_x, max_x, min_y, max_y)
        else {
            continue;
        };
        for ox in -max_x..=board.cols as i32 + 1 - min_x {
            for oy in -max_y..=board.rows as i32 + 1 - min_y {
                let disagreeing = whites
                    .iter()
                    .zip(&at)
                    .filter(|(s, a)| {
                        let (sx, sy) = (i64::from(a.x + ox), i64::from(a.y + oy));
                        board.is_black(sx, sy) != Some(false)
                            || board.has_mark(sx, sy) != Some(s.marked)
                    })
                    .count();
                scored.push((disagreeing, transform, Vector2::new(ox, oy)));
            }
        }
    }
    scored.sort_by_key(|s| s.0);
    let (best, transform, offset) = *scored.first().ok_or(MarkedFailure::NoLattice)?;
    let second = scored.get(1).map_or(usize::MAX, |s| s.0);
    let allowed = (whites.len() / 20).max(1);
    if best > allowed {
        return Err(MarkedFailure::NoMatch {
            read: whites.len(),
            disagreeing: best,
        });
    }
    if second < best + MIN_MARGIN {
        return Err(MarkedFailure::Ambiguous { best, second });
    }
    Ok((transform, offset, best))
}

/// The eight rotations and reflections of the square lattice.
fn dihedral() -> [Matrix2<i32>; 8] {
    [
        Matrix2::new(1, 0, 0, 1),
        Matrix2::new(0, -1, 1, 0),
        Matrix2::new(-1, 0, 0, -1),
        Matrix2::new(0, 1, -1, 0),
        Matrix2::new(-1, 0, 0, 1),
        Matrix2::new(1, 0, 0, -1),
        Matrix2::new(0, 1, 1, 0),
        Matrix2::new(0, -1, -1, 0),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layout_round_trips_and_names_a_bad_square() {
        let b = MarkedBoard::generate(9, 6, 1.5, 7);
        let r = b.to_record();
        assert_eq!(r.layout.len(), 7);
        assert_eq!(MarkedBoard::from_record(&r), Ok(b.clone()));
        let marks = r
            .layout
            .iter()
            .map(|l| l.matches('o').count())
            .sum::<usize>();
        // About half of the 35 white squares are marked.
        assert!((8..=27).contains(&marks), "{marks}");
        let mut bad = r.clone();
        bad.layout[0].replace_range(0..1, "o");
        let e = MarkedBoard::from_record(&bad).unwrap_err();
        assert!(e.contains("row 0 square 0"), "{e}");
        // Dark at a black square's centre and at a mark's, light elsewhere.
        assert!(b.is_dark(-0.75, -0.75));
        let (sx, sy) = (0..10)
            .flat_map(|x| (0..7).map(move |y| (x, y)))
            .find(|&(x, y)| b.has_mark(x, y) == Some(true))
            .unwrap();
        let centre = |s: i64| (s as f64 - 0.5) * 1.5;
        assert!(b.is_dark(centre(sx), centre(sy)));
        assert!(!b.is_dark(centre(sx) + 0.5, centre(sy)));
    }
}
