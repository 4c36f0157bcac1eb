//! Every reader against real files mutated byte by byte (issue 18): 10,000 cases per reader in
//! every CI run, each one flipped, overwritten, inserted, deleted, duplicated or truncated bytes
//! of a real file (and, for text, numbers swapped for hostile ones). A reader may refuse a case
//! with an error; it may not panic, abort, or grow without bound (the run's peak memory is
//! checked at the end).

use std::io::Write;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use arch3d_engine::calib::{Board, CornerSet};
use arch3d_engine::capture::CaptureManifest;
use arch3d_engine::mesh::TriangleMesh;
use arch3d_engine::opencv::FileStorage;
use arch3d_engine::rig::Rig;
use arch3d_engine::{image, ply, reconstruct};
use arch3d_tests::shared_root;

/// Cases per reader.
const CASES: usize = 10_000;

/// xorshift64*: a small deterministic generator, so that a failing case can be replayed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Numbers that break naive readers: huge, negative, non-finite, not a number at all.
const HOSTILE: [&[u8]; 9] = [
    b"4000000000",
    b"-1",
    b"1e309",
    b"NaN",
    b"-0",
    b"99999999999999999999",
    b"0",
    b"0x10",
    b"",
];

/// `seed` with one to four mutations.
fn mutate(seed: &[u8], rng: &mut Rng, text: bool) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        let len = b.len().max(1);
        let at = rng.below(len);
        match rng.below(if text { 8 } else { 7 }) {
            0 => {
                if let Some(x) = b.get_mut(at) {
                    *x ^= 1 << rng.below(8);
                }
            }
            1 => {
                if let Some(x) = b.get_mut(at) {
                    *x = rng.next() as u8;
                }
            }
            2 => {
                let n = 1 + rng.below(8);
                let bytes: Vec<u8> = (0..n).map(|_| rng.next() as u8).collect();
                b.splice(at.min(b.len())..at.min(b.len()), bytes);
            }
            3 => {
                let end = (at + 1 + rng.below(64)).min(b.len());
                b.drain(at.min(end)..end);
            }
            4 => {
                let end = (at + 1 + rng.below(256)).min(b.len());
                let copy = b[at.min(end)..end].to_vec();
                b.splice(end..end, copy);
            }
            5 => b.truncate(at),
            6 => {
                // A byte from elsewhere in the file: a plausible token in the wrong place.
                let from = rng.below(len);
                if let (Some(&v), true) = (b.get(from), at < b.len()) {
                    b[at] = v;
                }
            }
            _ => {
                // A run of digits replaced by a hostile number.
                let start = (at..b.len()).find(|&i| b[i].is_ascii_digit());
                if let Some(s) = start {
                    let e = (s..b.len())
                        .find(|&i| !b[i].is_ascii_digit())
                        .unwrap_or(b.len());
                    b.splice(s..e, HOSTILE[rng.below(HOSTILE.len())].iter().copied());
                }
            }
        }
    }
    b
}

/// Rewrites the CRC of every PNG chunk whose length still fits, so that a mutation reaches the
/// decoder behind the checksum (half the cases), not only the checksum test.
fn fix_png_crcs(b: &mut [u8], rng: &mut Rng) {
    if rng.below(2) == 0 {
        return;
    }
    let mut at = 8;
    while at + 12 <= b.len() {
        let len = u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]) as usize;
        let Some(end) = (at + 8).checked_add(len).filter(|e| e + 4 <= b.len()) else {
            return;
        };
        let crc = crc32fast::hash(&b[at + 4..end]);
        b[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        at = end + 4;
    }
}

/// Runs `read` on `CASES` mutations of `seed` written to `path`; returns how many were read
/// without an error (for the report) after checking that none panicked.
fn fuzz(name: &str, seed: &[u8], path: &Path, text: bool, read: impl Fn(&Path) -> bool) -> usize {
    assert!(
        read_ok(path, seed, &read),
        "{name}: the unmutated seed must read"
    );
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15 ^ name.len() as u64);
    let mut accepted = 0;
    for case in 0..CASES {
        let mut bytes = mutate(seed, &mut rng, text);
        if name == "png" {
            fix_png_crcs(&mut bytes, &mut rng);
        }
        let outcome = catch_unwind(AssertUnwindSafe(|| read_ok(path, &bytes, &read)));
        match outcome {
            Ok(ok) => accepted += usize::from(ok),
            Err(_) => {
                let keep = std::env::temp_dir().join(format!("arch3d-fuzz-{name}-{case}"));
                let _ = std::fs::write(&keep, &bytes);
                panic!(
                    "{name}: case {case} panicked (input kept at {})",
                    keep.display()
                );
            }
        }
    }
    println!("{name}: {CASES} cases, {accepted} read, the rest refused with an error");
    accepted
}

fn read_ok(path: &Path, bytes: &[u8], read: &impl Fn(&Path) -> bool) -> bool {
    let mut f = std::fs::File::create(path).expect("temp file");
    f.write_all(bytes).expect("write");
    drop(f);
    read(path)
}

/// Peak resident memory of this process, kB (Linux's VmHWM).
fn peak_rss_kb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The first `n` vertices of a PLY whose header declares `element vertex N`: the header (its
/// own line ends kept) with the count changed, and the first `n` records (lines for ASCII,
/// `stride` bytes for binary).
fn ply_prefix(path: &Path, n: usize, stride: Option<usize>) -> Vec<u8> {
    let bytes = std::fs::read(path).expect("seed ply");
    let at = bytes
        .windows(10)
        .position(|w| w == b"end_header")
        .expect("end_header");
    let end = at
        + bytes[at..]
            .iter()
            .position(|&c| c == b'\n')
            .expect("header line end")
        + 1;
    let header = String::from_utf8_lossy(&bytes[..end]).into_owned();
    let declared = header
        .split_inclusive('\n')
        .find(|l| l.starts_with("element vertex"))
        .expect("element vertex")
        .to_string();
    let eol = if declared.ends_with("\r\n") {
        "\r\n"
    } else {
        "\n"
    };
    let mut out = header
        .replacen(&declared, &format!("element vertex {n}{eol}"), 1)
        .into_bytes();
    let body = &bytes[end..];
    match stride {
        Some(s) => out.extend_from_slice(&body[..n * s]),
        None => {
            for l in body.split_inclusive(|&c| c == b'\n').take(n) {
                out.extend_from_slice(l);
            }
        }
    }
    out
}

#[test]
fn every_reader_survives_mutated_real_files() {
    let shared = shared_root();
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("case");
    let sl = shared.join("data/structured-light");
    let read = |p: &Path| std::fs::read(p).expect("seed file");

    fuzz(
        "capture",
        &read(&repo().join("tests/data/skull_gray.capture.json")),
        &path,
        true,
        |p| CaptureManifest::load(p, &shared).is_ok(),
    );
    let xml = read(&sl.join("kamino410-procam-capture0/calibration_result.xml"));
    fuzz("opencv-xml", &xml, &path.with_extension("xml"), true, |p| {
        FileStorage::load(p).is_ok()
    });
    fuzz(
        "opencv-yaml",
        &read(&shared.join("data/calibration/opencv-samples-stereo/intrinsics.yml")),
        &path.with_extension("yml"),
        true,
        |p| FileStorage::load(p).is_ok(),
    );
    // A rig file as arch3d writes it, of a real calibration.
    let sizes = arch3d_engine::opencv::SizeOverrides {
        camera: None,
        projector: Some((1920, 1080)),
    };
    let rig = reconstruct::load_rig(
        &sl.join("kamino410-procam-capture0/calibration_result.xml"),
        sizes,
    )
    .expect("real rig");
    let rig_seed = dir.path().join("rig.json");
    rig.save(&rig_seed).expect("rig written");
    fuzz(
        "rig",
        &read(&rig_seed),
        &path.with_extension("json"),
        true,
        |p| Rig::load(p).is_ok(),
    );
    let board = Board {
        cols: 9,
        rows: 6,
        square: 25.0,
    };
    fuzz(
        "corners",
        &read(&shared.join(
            "data/calibration/opencv-samples-stereo/opencv-corners/corners_classic_subpix5_left.json",
        )),
        &path.with_extension("json"),
        true,
        |p| CornerSet::load(p, &board).is_ok(),
    );
    let binary_cloud = ply_prefix(
        &sl.join("slstudio-skull/skull_gray/reference_cloud.ply"),
        400,
        Some(20),
    );
    fuzz(
        "ply-binary",
        &binary_cloud,
        &path.with_extension("ply"),
        false,
        |p| ply::read_vertices(p).is_ok(),
    );
    let ascii_cloud = ply_prefix(
        &shared.join("data/registration/stanford-bunny/bun000.ply"),
        300,
        None,
    );
    fuzz(
        "ply-ascii",
        &ascii_cloud,
        &path.with_extension("ply"),
        true,
        |p| ply::read_vertices(p).is_ok(),
    );
    // A mesh of the scan's own points (consecutive triples), as STL and as PLY.
    let cloud = ply::read_vertices(&{
        let p = dir.path().join("seed.ply");
        std::fs::write(&p, &binary_cloud).expect("write");
        p
    })
    .expect("seed cloud");
    let mut mesh = TriangleMesh::default();
    for r in cloud.rows.iter().take(300) {
        mesh.vertices.push(nalgebra::Point3::new(r[0], r[1], r[2]));
    }
    mesh.triangles = (0..100).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect();
    let (stl, mesh_ply) = (
        dir.path().join("seed.stl"),
        dir.path().join("seed-mesh.ply"),
    );
    mesh.write_stl(&stl).expect("stl");
    mesh.write_ply(&mesh_ply).expect("mesh ply");
    fuzz(
        "stl",
        &read(&stl),
        &path.with_extension("stl"),
        false,
        |p| TriangleMesh::load(p).is_ok(),
    );
    fuzz(
        "mesh-ply",
        &read(&mesh_ply),
        &path.with_extension("ply"),
        false,
        |p| TriangleMesh::load(p).is_ok(),
    );
    fuzz(
        "png",
        &read(&sl.join("kamino410-procam-capture0/capture_0/graycode_41.png")),
        &path.with_extension("png"),
        false,
        |p| image::read_png(p).is_ok(),
    );
    let peak_mb = peak_rss_kb() / 1024;
    println!("peak resident memory {peak_mb} MB");
    assert!(peak_mb < 2048, "peak memory {peak_mb} MB");
}
