//! Capture sets: a directory (or any place) with an `arch3d-capture/1` JSON manifest naming the
//! codec, the projector size, and each camera's frame files in order (see docs/formats.md).

use std::path::{Path, PathBuf};

use arch3d_kernels::decode::{FrameView, Samples};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{Error, Result};
use crate::image::{read_png, Pixels};
use crate::json_fields::{self, Fields};
use crate::patterns::{Codec, DecodeParams};

/// The format tag of a capture manifest.
pub const CAPTURE_FORMAT: &str = "arch3d-capture/1";

/// Environment variable naming the shared data root that `shared:` frame roots resolve against.
pub const SHARED_ENV: &str = "ARCH3D_SHARED";

/// Where `shared:` paths point: `ARCH3D_SHARED`, else `../shared` (beside the repository when
/// run from its root; [`CaptureManifest::load`] also looks beside the manifest's ancestors).
pub fn shared_root() -> PathBuf {
    std::env::var_os(SHARED_ENV)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../shared"))
}

/// The folder a `shared:REL` frame root of the manifest at `manifest` names: under `shared`
/// when that holds it, else under the first `shared/` folder beside one of the manifest's
/// ancestors (a repository's manifests, run from any directory), else an error that says what
/// to set.
fn resolve_shared(manifest: &Path, shared: &Path, rel: &str) -> Result<PathBuf> {
    if shared.join(rel).is_dir() {
        return Ok(shared.join(rel));
    }
    let dir = std::fs::canonicalize(manifest)
        .ok()
        .and_then(|m| m.parent().map(Path::to_path_buf));
    if let Some(dir) = dir {
        for ancestor in dir.ancestors() {
            let candidate = ancestor.join("shared").join(rel);
            if candidate.is_dir() {
                return Ok(candidate);
            }
        }
    }
    Err(Error::invalid(
        manifest,
        "frames_root",
        format!(
            "'shared:{rel}' is neither under {} nor beside the manifest's folders: set {SHARED_ENV} to the shared data folder",
            shared.display()
        ),
    ))
}

/// One camera's frames in a capture.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrames {
    /// The rig camera these frames come from.
    pub name: String,
    /// Frame files in pattern order, resolved.
    pub files: Vec<PathBuf>,
}

/// Where the scanner was when a view was captured.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ViewPose {
    /// Slider-stage position in motor steps, one per axis.
    pub stage_steps: Option<Vec<i64>>,
    /// `T_arch_scanner` when known (maps scanner coordinates into the model frame).
    pub t_arch_scanner: Option<Isometry3<f64>>,
}

/// A parsed capture manifest.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureManifest {
    /// The manifest file.
    pub path: PathBuf,
    /// The pattern codec.
    pub codec: Codec,
    /// Projector width and height in pixels.
    pub projector_size: (u32, u32),
    /// Bits per sample of the frames (8, 10, 12 or 16).
    pub bit_depth: u32,
    /// Frames per camera.
    pub cameras: Vec<CameraFrames>,
    /// Decoder thresholds.
    pub decode: DecodeParams,
    /// Optional pose of this view.
    pub view_pose: Option<ViewPose>,
    /// The reconstruction filters the scanner's working volume calls for (none by default).
    pub filters: Filters,
}

/// The filters a reconstruction of a capture should apply, as the scanner that made it knows
/// them (the manifest's optional `reconstruct` object; each field optional).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Filters {
    /// Least cosine between a point's normal and its viewing ray (grazing points are noise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_incidence_cosine: Option<f32>,
    /// The working volume as camera-frame depths [near, far], mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_range_mm: Option<[f32; 2]>,
    /// Least range-image neighbours (of 8) a point needs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_support: Option<u32>,
}

impl Filters {
    /// Whether no filter is set.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }

    /// The first value outside its range, as (field, why).
    fn out_of_range(&self) -> Option<(&'static str, String)> {
        if let Some(c) = self
            .min_incidence_cosine
            .filter(|c| !(0.0..=1.0).contains(c))
        {
            return Some(("min_incidence_cosine", format!("{c} is not in 0..=1")));
        }
        if let Some([n, f]) = self.depth_range_mm.filter(|[n, f]| !(*n >= 0.0 && n < f)) {
            return Some((
                "depth_range_mm",
                format!("[{n}, {f}] is not 0 <= near < far"),
            ));
        }
        if let Some(k) = self.min_support.filter(|k| *k > 8) {
            return Some((
                "min_support",
                format!("{k} is more than the 8 neighbours a pixel has"),
            ));
        }
        None
    }
}

impl CaptureManifest {
    /// Reads a manifest; frame paths resolve against `frames_root` (a path relative to the
    /// manifest, or `shared:REL` relative to `shared`), default the manifest's directory.
    pub fn load(path: &Path, shared: &Path) -> Result<Self> {
        let text =
            crate::fsutil::read_to_string_limited(path, crate::fsutil::limits::DESCRIPTION_BYTES)?;
        let doc = json_fields::parse(path, &text)?;
        let root = Fields::root(path, &doc)?;
        root.expect_format(CAPTURE_FORMAT)?;
        let codec: Codec = serde_json::from_value(root.get("codec")?.clone())
            .map_err(|e| root.error("codec", e.to_string()))?;
        codec.validate().map_err(|m| root.error("codec", m))?;
        let proj = root.object("projector", "projector")?;
        let projector_size = (proj.u32("width")?, proj.u32("height")?);
        if projector_size.0 == 0 || projector_size.1 == 0 {
            return Err(proj.error("width", "projector size must be positive"));
        }
        let bit_depth = root.u32("bit_depth")?;
        if !matches!(bit_depth, 8 | 10 | 12 | 16) {
            return Err(root.error("bit_depth", format!("{bit_depth} is not 8, 10, 12 or 16")));
        }
        let decode = match root.map.get("decode") {
            None => DecodeParams::default(),
            Some(v) => serde_json::from_value(v.clone())
                .map_err(|e| root.error("decode", e.to_string()))?,
        };
        if let Some((field, why)) = decode.out_of_range() {
            return Err(root.error(&format!("decode.{field}"), why));
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let frames_root = match root.map.get("frames_root").and_then(Value::as_str) {
            None => base.to_path_buf(),
            Some(r) => match r.strip_prefix("shared:") {
                Some(rel) => resolve_shared(path, shared, rel)?,
                None => base.join(r),
            },
        };
        let cams = root
            .get("cameras")?
            .as_array()
            .ok_or_else(|| root.error("cameras", "expected an array"))?;
        if cams.is_empty() {
            return Err(root.error("cameras", "at least one camera is needed"));
        }
        let expected = codec.frame_count(projector_size.0, projector_size.1);
        let mut cameras = Vec::new();
        for (i, c) in cams.iter().enumerate() {
            let at = format!("cameras[{i}]");
            let Value::Object(map) = c else {
                return Err(Error::invalid(path, at, "expected an object"));
            };
            let f = Fields { path, at: &at, map };
            let list = f
                .get("frames")?
                .as_array()
                .ok_or_else(|| f.error("frames", "expected an array of file names"))?;
            if list.len() != expected as usize {
                return Err(f.error(
                    "frames",
                    format!(
                        "{} frames, but codec {} on a {}x{} projector needs {expected}",
                        list.len(),
                        codec.name(),
                        projector_size.0,
                        projector_size.1
                    ),
                ));
            }
            let files = list
                .iter()
                .enumerate()
                .map(|(k, v)| {
                    v.as_str()
                        .map(|s| frames_root.join(s))
                        .ok_or_else(|| f.error(&format!("frames[{k}]"), "expected a file name"))
                })
                .collect::<Result<Vec<_>>>()?;
            let name = f.str("name")?.to_string();
            // Two cameras of one name would be triangulated with the one model.
            if let Some(j) = cameras.iter().position(|c: &CameraFrames| c.name == name) {
                return Err(f.error("name", format!("'{name}' is also the name of cameras[{j}]")));
            }
            cameras.push(CameraFrames { name, files });
        }
        let view_pose = match root.map.get("view_pose") {
            None | Some(Value::Null) => None,
            Some(_) => Some(read_view_pose(root.object("view_pose", "view_pose")?)?),
        };
        let filters: Filters = match root.map.get("reconstruct") {
            None | Some(Value::Null) => Filters::default(),
            Some(v) => serde_json::from_value(v.clone())
                .map_err(|e| root.error("reconstruct", e.to_string()))?,
        };
        if let Some((field, why)) = filters.out_of_range() {
            return Err(root.error(&format!("reconstruct.{field}"), why));
        }
        Ok(Self {
            path: path.to_path_buf(),
            codec,
            projector_size,
            bit_depth,
            cameras,
            decode,
            view_pose,
            filters,
        })
    }
}

fn read_view_pose(f: Fields) -> Result<ViewPose> {
    let stage_steps = match f.map.get("stage_steps") {
        None => None,
        Some(v) => Some(
            v.as_array()
                .and_then(|a| a.iter().map(Value::as_i64).collect::<Option<Vec<_>>>())
                .ok_or_else(|| f.error("stage_steps", "expected an array of integers"))?,
        ),
    };
    let t_arch_scanner = match f.map.get("T_arch_scanner") {
        None => None,
        Some(_) => Some(crate::stage::read_pose(&f, "T_arch_scanner")?),
    };
    Ok(ViewPose {
        stage_steps,
        t_arch_scanner,
    })
}

/// An `arch3d-capture/1` manifest for frames that lie beside it: `cameras` pairs each rig
/// camera's name with its frame files (relative to the manifest) in pattern order.
pub fn manifest_json(
    codec: &Codec,
    projector_size: (u32, u32),
    bit_depth: u32,
    cameras: &[(String, Vec<String>)],
    decode: &DecodeParams,
    (view_pose, filters): (Option<&ViewPose>, &Filters),
) -> Value {
    let mut doc = serde_json::json!({
        "format": CAPTURE_FORMAT,
        "codec": serde_json::to_value(codec).unwrap_or(Value::Null),
        "projector": {"width": projector_size.0, "height": projector_size.1},
        "bit_depth": bit_depth,
        "decode": serde_json::to_value(decode).unwrap_or(Value::Null),
        "cameras": cameras
            .iter()
            .map(|(name, frames)| serde_json::json!({"name": name, "frames": frames}))
            .collect::<Vec<_>>(),
    });
    if let Some(pose) = view_pose {
        let mut p = serde_json::Map::new();
        if let Some(steps) = &pose.stage_steps {
            p.insert("stage_steps".into(), serde_json::json!(steps));
        }
        if let Some(t) = &pose.t_arch_scanner {
            p.insert("T_arch_scanner".into(), crate::stage::pose_json(t));
        }
        doc["view_pose"] = Value::Object(p);
    }
    if !filters.is_empty() {
        doc["reconstruct"] = serde_json::to_value(filters).unwrap_or(Value::Null);
    }
    doc
}

/// All frames of one camera in memory, frame-major.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameStack {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Number of frames.
    pub frames: u32,
    /// Bits per sample that carry signal (8, 10, 12, 16).
    pub bit_depth: u32,
    /// The samples: frame f, row y, column x at `f * width * height + y * width + x`.
    pub samples: Pixels,
}

impl FrameStack {
    /// Loads every file (in parallel over `threads`), checking that all have one size and the
    /// manifest's bit depth.
    pub fn load(files: &[PathBuf], bit_depth: u32, threads: usize) -> Result<Self> {
        // Every header first: a frame of another size is refused before any is decoded.
        crate::image::common_size(files, threads)?;
        let images = arch3d_kernels::par::map(files, threads, |f| read_png(f))
            .into_iter()
            .collect::<Result<Vec<_>>>()?;
        let first = images
            .first()
            .ok_or_else(|| Error::Usage("a capture needs at least one frame".into()))?;
        let (width, height) = (first.width, first.height);
        let want_bits = if bit_depth == 8 { 8 } else { 16 };
        let n = width as usize * height as usize;
        let mut u8s = Vec::new();
        let mut u16s = Vec::new();
        for (img, file) in images.iter().zip(files) {
            if (img.width, img.height) != (width, height) {
                return Err(Error::invalid(
                    file,
                    "size",
                    format!(
                        "{}x{}, but the first frame ({}) is {width}x{height}",
                        img.width,
                        img.height,
                        files[0].display()
                    ),
                ));
            }
            if img.sample_bits() != want_bits {
                return Err(Error::invalid(
                    file,
                    "bit depth",
                    format!(
                        "{}-bit PNG, but the manifest says bit_depth {bit_depth}",
                        img.sample_bits()
                    ),
                ));
            }
            match &img.pixels {
                Pixels::U8(p) => u8s.extend_from_slice(p),
                Pixels::U16(p) => u16s.extend_from_slice(p),
            }
        }
        let samples = if want_bits == 8 {
            Pixels::U8(u8s)
        } else {
            Pixels::U16(u16s)
        };
        debug_assert!(
            match &samples {
                Pixels::U8(s) => s.len(),
                Pixels::U16(s) => s.len(),
            } == n * files.len()
        );
        Ok(Self {
            width,
            height,
            frames: files.len() as u32,
            bit_depth,
            samples,
        })
    }

    /// The stack as the kernels see it.
    pub fn view(&self) -> FrameView<'_> {
        let level_scale = 255.0 / ((1u32 << self.bit_depth) - 1) as f32;
        FrameView {
            samples: match &self.samples {
                Pixels::U8(s) => Samples::U8(s),
                Pixels::U16(s) => Samples::U16(s),
            },
            width: self.width,
            height: self.height,
            frames: self.frames,
            level_scale,
        }
    }

    /// Total bytes of sample data.
    pub fn byte_len(&self) -> usize {
        match &self.samples {
            Pixels::U8(s) => s.len(),
            Pixels::U16(s) => s.len() * 2,
        }
    }
}
