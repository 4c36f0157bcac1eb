//! Output files are written whole or not at all: into a temporary file beside the target, which
//! is renamed over it only once everything was written. A path that is not a regular file is
//! never replaced: a symbolic link is written through (its target replaced atomically when that
//! is a regular file), a device or a FIFO (`/dev/null`, `/dev/stdout`) is written to directly.
//! Commands that write several files check every path first ([`check_writable`]), so that a bad
//! last path does not leave the first files behind.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// What an output path is now.
enum Target {
    /// Nothing, or a regular file: written atomically at this path.
    Regular(PathBuf),
    /// A device, FIFO or socket (directly or through links): written through.
    Stream,
}

/// Where writing to `path` goes.
fn target_of(path: &Path) -> Result<Target> {
    let Ok(link) = std::fs::symlink_metadata(path) else {
        return Ok(Target::Regular(path.to_path_buf()));
    };
    if link.is_dir() {
        return Err(Error::invalid(path, "output", "is a directory"));
    }
    if !link.file_type().is_symlink() {
        return Ok(if link.is_file() {
            Target::Regular(path.to_path_buf())
        } else {
            Target::Stream
        });
    }
    // A link: what it points to decides.
    match std::fs::metadata(path) {
        Ok(m) if m.is_dir() => Err(Error::invalid(path, "output", "links to a directory")),
        Ok(m) if m.is_file() => Ok(Target::Regular(
            std::fs::canonicalize(path).map_err(|e| Error::io(path, e))?,
        )),
        Ok(_) => Ok(Target::Stream),
        // A dangling link: its target is created (atomically), the link kept.
        Err(_) => {
            let to = std::fs::read_link(path).map_err(|e| Error::io(path, e))?;
            let to = match path.parent() {
                Some(dir) if to.is_relative() => dir.join(to),
                _ => to,
            };
            Ok(Target::Regular(to))
        }
    }
}

/// Writes the bytes that `fill` produces to `path` atomically (see the module's doc for paths
/// that are not regular files).
pub fn write_atomic(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let path = match target_of(path)? {
        Target::Regular(p) => p,
        Target::Stream => {
            let result = (|| {
                let file = OpenOptions::new().write(true).open(path)?;
                let mut w = std::io::BufWriter::new(file);
                fill(&mut w)?;
                w.flush()
            })();
            return result.map_err(|e| Error::io(path, e));
        }
    };
    let path = path.as_path();
    let tmp = temp_beside(path);
    let result = (|| {
        let file = std::fs::File::create(&tmp)?;
        let mut w = std::io::BufWriter::new(file);
        fill(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// The temporary file [`write_atomic`] writes before renaming it over `path`.
fn temp_beside(path: &Path) -> PathBuf {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    dir.join(format!(".{name}.tmp-{}", std::process::id()))
}

/// Checks, before a command writes anything, that each of `paths` can be written: a regular
/// file's folder takes a temporary file (made and removed at once); a device or FIFO is taken
/// as it is. The error names the first path that cannot.
pub fn check_writable<'a>(paths: impl IntoIterator<Item = &'a Path>) -> Result<()> {
    for path in paths {
        if let Target::Regular(p) = target_of(path)? {
            let tmp = temp_beside(&p);
            std::fs::File::create(&tmp).map_err(|e| Error::io(path, e))?;
            let _ = std::fs::remove_file(&tmp);
        }
    }
    Ok(())
}

/// Writes `value` as pretty JSON to `path` atomically.
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    write_atomic(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value)?;
        w.write_all(b"\n")
    })
}

/// Size limits of the readers, by kind of file: each large enough for any real file of its kind
/// and small enough that a wrong file (a device node, a disk image) is refused at once.
pub mod limits {
    /// Manifests, rigs, stage calibrations, pose lists, effects files.
    pub const DESCRIPTION_BYTES: u64 = 16 << 20;
    /// OpenCV FileStorage calibrations and chessboard-corner files.
    pub const CALIBRATION_BYTES: u64 = 64 << 20;
    /// Meshes and point clouds.
    pub const MESH_BYTES: u64 = 4 << 30;
}

/// The bytes of `path`, refused when it holds more than `max_bytes` (a reader's limit suited to
/// its format, [`limits`]: a device node or a wrong file must not be read until memory runs out).
pub fn read_limited(path: &Path, max_bytes: u64) -> Result<Vec<u8>> {
    use std::io::Read;
    let file = open_input(path)?;
    let mut bytes = Vec::new();
    file.take(max_bytes + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > max_bytes {
        return Err(Error::invalid(
            path,
            "size",
            format!("more than {max_bytes} bytes: not a file of this kind"),
        ));
    }
    Ok(bytes)
}

/// Opens `path` for reading: a regular file, or a FIFO (a pipe from another program); a folder
/// or a device (`/dev/zero`, a disk) is refused, since no input of ours is one.
pub fn open_input(path: &Path) -> Result<std::fs::File> {
    use std::os::unix::fs::FileTypeExt;
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let kind = file.metadata().map_err(|e| Error::io(path, e))?.file_type();
    if kind.is_dir() {
        return Err(Error::invalid(path, "input", "is a directory"));
    }
    if kind.is_char_device() || kind.is_block_device() || kind.is_socket() {
        return Err(Error::invalid(path, "input", "is a device, not a file"));
    }
    Ok(file)
}

/// The text of `path`, refused when it holds more than `max_bytes` ([`read_limited`]) or is
/// not UTF-8.
pub fn read_to_string_limited(path: &Path, max_bytes: u64) -> Result<String> {
    String::from_utf8(read_limited(path, max_bytes)?)
        .map_err(|e| Error::invalid(path, "encoding", format!("not UTF-8: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_text(path: &Path, text: &str) -> Result<()> {
        write_atomic(path, |w| w.write_all(text.as_bytes()))
    }

    #[test]
    fn a_reader_stops_at_its_limit_and_refuses_a_device() {
        let e = read_to_string_limited(Path::new("/dev/zero"), 1 << 20)
            .expect_err("an endless device")
            .to_string();
        assert!(e.contains("/dev/zero") && e.contains("device"), "{e}");
        let dir = tempfile::tempdir().expect("temp dir");
        let big = dir.path().join("big.json");
        std::fs::write(&big, vec![b' '; 2048]).expect("write");
        let e = read_to_string_limited(&big, 1024)
            .expect_err("too large")
            .to_string();
        assert!(
            e.contains("big.json") && e.contains("size") && e.contains("1024"),
            "{e}"
        );
        assert_eq!(
            read_to_string_limited(&big, 2048)
                .expect("at the limit")
                .len(),
            2048
        );
    }

    #[test]
    fn a_device_is_written_through_and_kept() {
        use std::os::unix::fs::FileTypeExt;
        write_text(Path::new("/dev/null"), "gone").expect("written through /dev/null");
        let m = std::fs::symlink_metadata("/dev/null").expect("still there");
        assert!(
            m.file_type().is_char_device(),
            "/dev/null is still a device"
        );
    }

    #[test]
    fn a_symlink_is_written_through_and_kept() {
        let dir = tempfile::tempdir().expect("temp dir");
        let target = dir.path().join("real.json");
        std::fs::write(&target, "old").expect("write");
        let link = dir.path().join("link.json");
        std::os::unix::fs::symlink(&target, &link).expect("symlink");
        write_text(&link, "new").expect("written");
        assert!(std::fs::symlink_metadata(&link)
            .expect("link")
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read_to_string(&target).expect("target"), "new");
        // A dangling link: its target is created.
        let dangling = dir.path().join("dangling.json");
        std::os::unix::fs::symlink("made.json", &dangling).expect("symlink");
        write_text(&dangling, "made").expect("written");
        assert!(std::fs::symlink_metadata(&dangling)
            .expect("link")
            .file_type()
            .is_symlink());
        assert_eq!(
            std::fs::read_to_string(dir.path().join("made.json")).expect("made"),
            "made"
        );
        // Nothing else was left in the folder.
        let mut names: Vec<_> = std::fs::read_dir(dir.path())
            .expect("dir")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            ["dangling.json", "link.json", "made.json", "real.json"]
        );
    }

    #[test]
    fn a_folder_or_a_missing_folder_is_refused_by_name() {
        let dir = tempfile::tempdir().expect("temp dir");
        let e = write_text(dir.path(), "x")
            .expect_err("a directory")
            .to_string();
        assert!(e.contains("is a directory"), "{e}");
        let bad = dir.path().join("no/such/dir/out.json");
        let e = check_writable([dir.path().join("ok.json").as_path(), bad.as_path()])
            .expect_err("missing folder")
            .to_string();
        assert!(e.contains("no/such/dir/out.json"), "{e}");
        assert_eq!(
            std::fs::read_dir(dir.path()).expect("dir").count(),
            0,
            "nothing left"
        );
    }
}

/// A folder one job writes into: made when missing, else it must be empty, so that a job that
/// fails can remove everything it wrote ([`JobFolder::discard`]) and nothing half written is
/// left to be taken for a result.
#[derive(Debug)]
pub struct JobFolder {
    /// The folder.
    pub path: std::path::PathBuf,
    made: bool,
}

impl JobFolder {
    /// Makes `path`, or takes it when it exists and is empty; refused otherwise.
    pub fn new(path: &Path) -> Result<Self> {
        if path.exists() {
            let empty = std::fs::read_dir(path)
                .map_err(|e| Error::io(path, e))?
                .next()
                .is_none();
            if !empty {
                return Err(Error::Usage(format!(
                    "{} exists and is not empty: a scan is written into a new or empty folder",
                    path.display()
                )));
            }
            return Ok(Self {
                path: path.to_path_buf(),
                made: false,
            });
        }
        std::fs::create_dir_all(path).map_err(|e| Error::io(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            made: true,
        })
    }

    /// Removes what the job wrote: the folder when it was made for the job, else its contents
    /// (it was empty before).
    pub fn discard(self) {
        if self.made {
            let _ = std::fs::remove_dir_all(&self.path);
        } else if let Ok(entries) = std::fs::read_dir(&self.path) {
            for e in entries.flatten() {
                let p = e.path();
                let _ = if p.is_dir() {
                    std::fs::remove_dir_all(&p)
                } else {
                    std::fs::remove_file(&p)
                };
            }
        }
    }
}
