//! Benchmarks: decode + triangulate with the frames already in memory, beside the
//! memory-bandwidth floor (one plain pass that reads every frame byte once); pairwise ICP on
//! each compute path (`scripts/bench_registration.sh` runs it beside Open3D's).

use std::time::Instant;

use arch3d_kernels::Compute;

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

/// Seconds of one pass reading every byte of `stack`'s samples once on `threads` threads
/// (median of `repeats`), and the checksum it computed (so the pass cannot be optimised away).
pub fn memory_floor(stack: &FrameStack, threads: usize, repeats: usize) -> (f64, u64) {
    let bytes: &[u8] = match &stack.samples {
        Pixels::U8(s) => s,
        Pixels::U16(s) => bytemuck::cast_slice(s),
    };
    let mut times = Vec::new();
    let mut sum = 0u64;
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        sum = parallel_sum(bytes, threads);
        times.push(t.elapsed().as_secs_f64());
    }
    (median(times), sum)
}

/// [`word_sum`] of `bytes` in `threads` contiguous parts, one thread each.
fn parallel_sum(bytes: &[u8], threads: usize) -> u64 {
    // Parts of whole words, so that every part but the last reads aligned-size words.
    let part = bytes.len().div_ceil(threads.max(1)).div_ceil(8).max(1) * 8;
    let parts: Vec<&[u8]> = bytes.chunks(part).collect();
    arch3d_kernels::par::map(&parts, parts.len(), |c| word_sum(std::hint::black_box(c)))
        .into_iter()
        .fold(0u64, u64::wrapping_add)
}

/// Wrapping sum of `bytes` read as little-endian 8-byte words (a last partial word padded
/// with zeros). One vector load and one add per 16 bytes: the pass is bound by memory, not by
/// arithmetic, as a floor must be (a byte-by-byte sum widened to u64 takes several
/// instructions per byte and ran at a quarter of this speed).
fn word_sum(bytes: &[u8]) -> u64 {
    let words = bytes.chunks_exact(8);
    let mut last = [0u8; 8];
    last[..words.remainder().len()].copy_from_slice(words.remainder());
    words.fold(u64::from_le_bytes(last), |acc, w| {
        let word: [u8; 8] = std::array::from_fn(|i| w[i]);
        acc.wrapping_add(u64::from_le_bytes(word))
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The floor reads every byte exactly once: its sum is the sum of the buffer's
    /// little-endian words (the last one zero-padded), on any number of threads, and a change
    /// to any one byte changes it.
    #[test]
    fn floor_pass_reads_every_byte_once() {
        let bytes: Vec<u8> = (0..100_003u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        let expected = bytes.chunks(8).fold(0u64, |acc, w| {
            let mut word = [0u8; 8];
            word[..w.len()].copy_from_slice(w);
            acc.wrapping_add(u64::from_le_bytes(word))
        });
        for threads in 1..=5 {
            assert_eq!(parallel_sum(&bytes, threads), expected, "{threads} threads");
        }
        for at in [0, 7, 8, 50_000, bytes.len() - 1] {
            let mut changed = bytes.clone();
            changed[at] ^= 1;
            assert_ne!(word_sum(&changed), expected, "byte {at}");
        }
    }
}

/// `arch3d-bench-reconstruct/1`: what `arch3d bench reconstruct --json` writes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BenchReport {
    /// `arch3d-bench-reconstruct/1`.
    pub format: String,
    /// The capture manifest timed.
    pub capture: String,
    /// Bytes of the frames in memory.
    pub frame_bytes: usize,
    /// The memory floor: one pass over every frame byte, seconds.
    pub floor_s: f64,
    /// Threads of the floor's pass.
    pub floor_threads: usize,
    /// Each compute path's medians.
    pub paths: Vec<BenchPath>,
}

impl crate::formats::Versioned for BenchReport {
    const FORMAT: &'static str = "arch3d-bench-reconstruct/1";
}

/// One compute path in a [`BenchReport`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BenchPath {
    /// The compute path.
    pub device: String,
    /// The kernels alone.
    pub kernels: BenchKernels,
    /// A whole view.
    pub view: BenchView,
}

/// The kernels alone: decode and the dense triangulation, seconds.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[allow(missing_docs)]
pub struct BenchKernels {
    pub decode_s: f64,
    pub triangulate_s: f64,
    /// (decode + triangulate) / floor.
    pub ratio_to_floor: f64,
    /// Pixels triangulated.
    pub points: usize,
}

/// A whole view: decode, triangulation, normals and points, seconds.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[allow(missing_docs)]
pub struct BenchView {
    pub decode_s: f64,
    pub triangulate_s: f64,
    pub normals_s: f64,
    pub total_s: f64,
    /// total / floor.
    pub ratio_to_floor: f64,
    /// Points of the view.
    pub points: usize,
}

impl BenchReport {
    /// The report of `rows` timed on `capture` (`frame_bytes` of frames) against a floor of
    /// `floor_s` seconds on `floor_threads` threads.
    pub fn new(
        capture: String,
        frame_bytes: usize,
        (floor_s, floor_threads): (f64, usize),
        rows: &[PathTiming],
    ) -> Self {
        Self {
            format: <Self as crate::formats::Versioned>::FORMAT.into(),
            capture,
            frame_bytes,
            floor_s,
            floor_threads,
            paths: rows
                .iter()
                .map(|r| BenchPath {
                    device: r.device.clone(),
                    kernels: BenchKernels {
                        decode_s: r.kernels.decode_s,
                        triangulate_s: r.kernels.triangulate_s,
                        ratio_to_floor: (r.kernels.decode_s + r.kernels.triangulate_s) / floor_s,
                        points: r.kernel_points,
                    },
                    view: BenchView {
                        decode_s: r.view.decode_s,
                        triangulate_s: r.view.triangulate_s,
                        normals_s: r.view.normals_s,
                        total_s: r.view_total_s,
                        ratio_to_floor: r.view_total_s / floor_s,
                        points: r.points,
                    },
                })
                .collect(),
        }
    }
}

/// `arch3d-bench-register/1`: pairwise ICP timed on each compute path from each start.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BenchRegister {
    /// `"arch3d-bench-register/1"`.
    pub format: String,
    /// The cloud moved.
    pub source: std::path::PathBuf,
    /// The cloud it was moved onto.
    pub target: std::path::PathBuf,
    /// Seconds to estimate the target's normals (once, outside the timed runs).
    pub normals_s: f64,
    /// One entry per path and start.
    pub runs: Vec<BenchRegisterRun>,
}

impl crate::formats::Versioned for BenchRegister {
    const FORMAT: &'static str = "arch3d-bench-register/1";
}

/// One path from one start in [`BenchRegister`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BenchRegisterRun {
    /// The compute path, as it describes itself.
    pub path: String,
    /// The start: `identity` or the pose file's name.
    pub start: String,
    /// Median seconds of the timed runs (ICP alone: the clouds and normals are in memory).
    pub median_s: f64,
    /// Every timed run's seconds.
    pub runs_s: Vec<f64>,
    /// The result.
    pub t_target_source: crate::formats::PoseJson,
    /// Its RMS residual (mm).
    pub rms_mm: f64,
    /// Gauss–Newton steps.
    pub iterations: usize,
}

/// Times [`crate::register::register_pair`] of `source` onto `target` (PLY, `units`) on each of
/// `computes` from the identity and from each pose file in `starts`, `repeats` times after one
/// warm-up.
pub fn bench_register(
    computes: &[Compute],
    (source, target): (&std::path::Path, &std::path::Path),
    starts: &[std::path::PathBuf],
    units: crate::register::Units,
    repeats: usize,
) -> crate::Result<BenchRegister> {
    use crate::register::{load_cloud, normals_of, read_pair_pose, register_pair, IcpOptions};
    let src = load_cloud(source, units)?;
    let dst = load_cloud(target, units)?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let t0 = Instant::now();
    let normals = normals_of(&dst, threads)?;
    let normals_s = t0.elapsed().as_secs_f64();
    let mut from = vec![("identity".to_string(), nalgebra::Isometry3::identity())];
    for s in starts {
        from.push((s.display().to_string(), read_pair_pose(s)?));
    }
    let mut runs = Vec::new();
    for compute in computes {
        for (name, init) in &from {
            let once = || {
                let t = Instant::now();
                let r = register_pair(
                    compute,
                    (&src.points, &dst.points, &normals),
                    init,
                    &IcpOptions::default(),
                    (&mut |_| {}, &crate::scan::Cancel::new()),
                )?;
                Ok::<_, crate::Error>((t.elapsed().as_secs_f64(), r))
            };
            let (_, mut last) = once()?;
            let mut times = Vec::with_capacity(repeats);
            for _ in 0..repeats.max(1) {
                let (t, r) = once()?;
                times.push(t);
                last = r;
            }
            let mut sorted = times.clone();
            sorted.sort_by(f64::total_cmp);
            runs.push(BenchRegisterRun {
                path: compute.describe(),
                start: name.clone(),
                median_s: sorted[sorted.len() / 2],
                runs_s: times,
                t_target_source: crate::formats::PoseJson::of(&last.t_target_source),
                rms_mm: last.rms_mm,
                iterations: last.iterations,
            });
        }
    }
    Ok(BenchRegister {
        format: <BenchRegister as crate::formats::Versioned>::FORMAT.into(),
        source: source.to_path_buf(),
        target: target.to_path_buf(),
        normals_s,
        runs,
    })
}
