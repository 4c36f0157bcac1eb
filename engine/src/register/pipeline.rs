//! Registration from files, as the CLI, the viewer and the server call it: clouds read from
//! PLY, normals taken from the file or estimated, ICP or the joint refinement run, and the
//! result as the typed file that records it.

use std::path::{Path, PathBuf};

use arch3d_kernels::Compute;
use nalgebra::Isometry3;

use super::{
    estimate_normals, load_cloud, read_pair_pose, read_view_poses, register_pair, register_views,
    typical_spacing, Cloud, GraphOptions, GraphProgress, IcpOptions, IcpProgress, Metric,
    PairPoseFile, PairRecord, Units, ViewCloud, ViewPose, ViewPosesFile,
};
use crate::formats::{PoseJson, Versioned};
use crate::scan::Cancel;
use crate::Result;

/// Normal radius over the cloud's sampling: about 50 neighbours on a surface, enough for a
/// steady plane and small against a tooth's curvature or the bunny's.
pub const NORMAL_RADIUS_OVER_SPACING: f64 = 4.0;

/// The cloud's normals: the file's where it has them, else estimated over
/// [`NORMAL_RADIUS_OVER_SPACING`] times its sampling.
pub fn normals_of(cloud: &Cloud, threads: usize) -> Result<Vec<[f32; 4]>> {
    if let Some(n) = &cloud.normals {
        return Ok(n.clone());
    }
    let radius = NORMAL_RADIUS_OVER_SPACING * typical_spacing(&cloud.points)?;
    estimate_normals(&cloud.points, radius as f32, None, threads)
}

fn metric_name(m: Metric) -> &'static str {
    match m {
        Metric::PointToPlane => "point-to-plane",
        Metric::PointToPoint => "point-to-point",
    }
}

/// Registers the cloud in `source` onto the one in `target` (PLY, in `units`) from the pose in
/// `init` (`arch3d-pose/1`) or the identity.
pub fn register_clouds(
    compute: &Compute,
    (source, target): (&Path, &Path),
    init: Option<&Path>,
    units: Units,
    options: &IcpOptions,
    (progress, cancel): (&mut dyn FnMut(IcpProgress), &Cancel),
) -> Result<PairPoseFile> {
    let start = match init {
        Some(p) => read_pair_pose(p)?,
        None => Isometry3::identity(),
    };
    let src = load_cloud(source, units)?;
    let dst = load_cloud(target, units)?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let normals = normals_of(&dst, threads)?;
    let reg = register_pair(
        compute,
        (&src.points, &dst.points, &normals),
        &start,
        options,
        (progress, cancel),
    )?;
    Ok(PairPoseFile {
        format: PairPoseFile::FORMAT.into(),
        source: source.to_path_buf(),
        target: target.to_path_buf(),
        t_target_source: PoseJson::of(&reg.t_target_source),
        rms_mm: reg.rms_mm,
        overlap: reg.overlap,
        metric: metric_name(options.metric).into(),
        iterations: reg.iterations,
    })
}

/// Registers every cloud in `files` (PLY, in `units`) together from the poses in `poses`
/// (`arch3d-view-poses/1`) or the identity for each (views already roughly in one frame, as
/// the stage places them); the first view is the anchor.
pub fn register_view_files(
    compute: &Compute,
    files: &[PathBuf],
    poses: Option<&Path>,
    units: Units,
    options: &GraphOptions,
    (progress, cancel): (&mut dyn FnMut(GraphProgress), &Cancel),
) -> Result<ViewPosesFile> {
    let initial = match poses {
        Some(p) => read_view_poses(p, files.len())?,
        None => vec![Isometry3::identity(); files.len()],
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let clouds = files
        .iter()
        .map(|f| {
            let c = load_cloud(f, units)?;
            let n = normals_of(&c, threads)?;
            Ok((c.points, n))
        })
        .collect::<Result<Vec<_>>>()?;
    let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
    let views = ViewCloud::list(&clouds, &names);
    let reg = register_views(compute, &views, &initial, options, (progress, cancel))?;
    Ok(ViewPosesFile {
        format: ViewPosesFile::FORMAT.into(),
        anchor: options.anchor,
        views: files
            .iter()
            .zip(&reg.poses)
            .map(|(f, t)| ViewPose {
                file: f.clone(),
                t_anchor_view: PoseJson::of(t),
            })
            .collect(),
        pairs: reg.edges.iter().map(PairRecord::of).collect(),
        rms_mm: reg.rms_mm,
    })
}
