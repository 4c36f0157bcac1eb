//! Benchmark of decode + triangulate with the frames already in memory, beside the
//! memory-bandwidth floor: one plain pass that reads every frame byte once.

use std::time::Instant;

use crate::capture::{CaptureManifest, FrameStack};
use crate::error::Result;
use crate::image::Pixels;
use crate::reconstruct::{Reconstructor, StageTimes};
use crate::rig::Rig;

/// Median seconds of one compute path.
#[derive(Debug, Clone, PartialEq)]
pub struct PathTiming {
    /// The compute path.
    pub device: String,
    /// The kernels alone (what the speed goal measures): decode, and the dense triangulation.
    pub kernels: StageTimes,
    /// Pixels the kernels triangulated.
    pub kernel_points: usize,
    /// The whole reconstruction of a view: decode, triangulate (on the CPU path with the
    /// normals and the packing, which run in the same pass over bands of rows), normals and
    /// packing (GPU path; 0 on the CPU path).
    pub view: StageTimes,
    /// Wall time of the whole reconstruction of a view.
    pub view_total_s: f64,
    /// Points of the view (to show both paths did the same work).
    pub points: usize,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Seconds of one pass reading every sample of `stack` once on `threads` threads (median of
/// `repeats`), and the checksum it computed (so the pass cannot be optimised away).
pub fn memory_floor(stack: &FrameStack, threads: usize, repeats: usize) -> (f64, u64) {
    let mut times = Vec::new();
    let mut sum = 0u64;
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        sum = match &stack.samples {
            Pixels::U8(s) => parallel_sum(s, threads, |c| c.iter().map(|&b| u64::from(b)).sum()),
            Pixels::U16(s) => parallel_sum(s, threads, |c| c.iter().map(|&b| u64::from(b)).sum()),
        };
        times.push(t.elapsed().as_secs_f64());
    }
    (median(times), sum)
}

fn parallel_sum<T: Sync>(s: &[T], threads: usize, f: impl Fn(&[T]) -> u64 + Sync) -> u64 {
    let chunk = s.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|sc| {
        let hs: Vec<_> = s
            .chunks(chunk)
            .map(|c| {
                let f = &f;
                sc.spawn(move || f(std::hint::black_box(c)))
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap_or(0)).sum()
    })
}

/// Times camera 0 on `rec`, the kernels alone and the whole reconstruction taking turns: one
/// warm-up each, then the median of `repeats` runs.
pub fn time_path(
    rec: &Reconstructor,
    rig: &Rig,
    stack: &FrameStack,
    manifest: &CaptureManifest,
    repeats: usize,
) -> Result<PathTiming> {
    let (mut kernel_runs, mut view_runs) = (Vec::new(), Vec::new());
    let (mut kernel_points, mut points) = (0, 0);
    // One cloud buffer for every view, as a scanner reconstructing view after view keeps.
    let mut cloud = Vec::new();
    for i in 0..=repeats.max(1) {
        let (n, times) = rec.decode_and_triangulate(rig, 0, stack, manifest)?;
        kernel_points = n;
        cloud.clear();
        let t = Instant::now();
        let (_, view_times) = rec.reconstruct_camera_into(rig, 0, stack, manifest, &mut cloud)?;
        let total = t.elapsed().as_secs_f64();
        points = cloud.len();
        if i > 0 {
            kernel_runs.push(times);
            view_runs.push((view_times, total));
        }
    }
    let medians = |runs: Vec<StageTimes>| StageTimes {
        decode_s: median(runs.iter().map(|r| r.decode_s).collect()),
        triangulate_s: median(runs.iter().map(|r| r.triangulate_s).collect()),
        normals_s: median(runs.iter().map(|r| r.normals_s).collect()),
    };
    Ok(PathTiming {
        device: rec.compute().describe(),
        kernels: medians(kernel_runs),
        kernel_points,
        view: medians(view_runs.iter().map(|r| r.0).collect()),
        view_total_s: median(view_runs.iter().map(|r| r.1).collect()),
        points,
    })
}
