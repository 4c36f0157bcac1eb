//! Chessboard boards and the corners detected in views of them, including the JSON layout of
//! `opencv-corners/*.json` (`pattern_inner_corners`, `image_size`, `images`: name → [[x, y], …]).

use std::path::Path;

use nalgebra::{Point2, Point3};

use crate::error::{Error, Result};
use crate::json_fields::{self, Fields};

/// A planar chessboard: inner corners `cols` × `rows`, squares `square` long (rig length unit).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Board {
    /// Inner corners per row.
    pub cols: u32,
    /// Inner corners per column.
    pub rows: u32,
    /// Square side.
    pub square: f64,
}

impl Board {
    /// Corner k in the board frame, row-major: ((k % cols), (k / cols), 0) · square.
    pub fn point(&self, k: usize) -> Point3<f64> {
        let c = self.cols as usize;
        Point3::new(
            (k % c) as f64 * self.square,
            (k / c) as f64 * self.square,
            0.0,
        )
    }

    /// Number of inner corners.
    pub fn corner_count(&self) -> usize {
        self.cols as usize * self.rows as usize
    }
}

/// The corners found in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct CornerView {
    /// Image name.
    pub name: String,
    /// Pixel of every inner corner, in [`Board::point`] order.
    pub corners: Vec<Point2<f64>>,
}

/// Corners of one camera's views of one board.
#[derive(Debug, Clone, PartialEq)]
pub struct CornerSet {
    /// Image width and height in pixels.
    pub image_size: (u32, u32),
    /// The views, by image name.
    pub views: Vec<CornerView>,
}

impl CornerSet {
    /// Reads a corners JSON file and checks it against `board`.
    pub fn load(path: &Path, board: &Board) -> Result<Self> {
        let text =
            crate::fsutil::read_to_string_limited(path, crate::fsutil::limits::CALIBRATION_BYTES)?;
        let doc = json_fields::parse(path, &text)?;
        let root = Fields::root(path, &doc)?;
        let pattern = root.f64_array::<2>("pattern_inner_corners")?;
        if pattern != [f64::from(board.cols), f64::from(board.rows)] {
            return Err(root.error(
                "pattern_inner_corners",
                format!(
                    "{}x{}, but the board is {}x{}",
                    pattern[0], pattern[1], board.cols, board.rows
                ),
            ));
        }
        let size = root.f64_array::<2>("image_size")?;
        if size.iter().any(|v| *v < 1.0 || v.fract() != 0.0) {
            return Err(root.error("image_size", "expected two positive integers"));
        }
        let images = root
            .get("images")?
            .as_object()
            .ok_or_else(|| root.error("images", "expected an object of image name → corners"))?;
        let mut views = Vec::new();
        for (name, list) in images {
            let field = format!("images.{name}");
            let pts = list
                .as_array()
                .ok_or_else(|| Error::invalid(path, &field, "expected an array of [x, y]"))?;
            if pts.len() != board.corner_count() {
                return Err(Error::invalid(
                    path,
                    &field,
                    format!(
                        "{} corners, the board has {}",
                        pts.len(),
                        board.corner_count()
                    ),
                ));
            }
            let mut corners = Vec::with_capacity(pts.len());
            for (k, p) in pts.iter().enumerate() {
                let xy = match p.as_array().map(Vec::as_slice) {
                    Some([x, y]) => (
                        json_fields::number(path, &format!("{field}[{k}][0]"), x)?,
                        json_fields::number(path, &format!("{field}[{k}][1]"), y)?,
                    ),
                    _ => {
                        return Err(Error::invalid(
                            path,
                            format!("{field}[{k}]"),
                            "expected [x, y]",
                        ))
                    }
                };
                corners.push(Point2::new(xy.0, xy.1));
            }
            views.push(CornerView {
                name: name.clone(),
                corners,
            });
        }
        Ok(Self {
            image_size: (size[0] as u32, size[1] as u32),
            views,
        })
    }

    /// The set in the layout it is read from.
    pub fn to_file(&self, board: &Board) -> CornersFile {
        CornersFile {
            pattern_inner_corners: [board.cols, board.rows],
            image_size: [self.image_size.0, self.image_size.1],
            object_points: format!(
                "row-major: point k = (k % {0}, k // {0}, 0) * square",
                board.cols
            ),
            images: self
                .views
                .iter()
                .map(|v| {
                    (
                        v.name.clone(),
                        v.corners.iter().map(|p| [p.x, p.y]).collect(),
                    )
                })
                .collect(),
        }
    }
}

/// The chessboard-corners layout (unversioned: it is also what other tools' corner files look
/// like): the board, the image size, and per image its inner corners in pixels, row-major.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CornersFile {
    /// Inner corners per row and per column.
    pub pattern_inner_corners: [u32; 2],
    /// Image width and height, pixels.
    pub image_size: [u32; 2],
    /// How corner k maps to the board.
    pub object_points: String,
    /// Per image file name, its corners (x, y) in pixels.
    pub images: std::collections::BTreeMap<String, Vec<[f64; 2]>>,
}
