//! What every CLI test needs: the binary, run on the CPU compute path, its exit code and
//! output.

#![allow(dead_code)] // each test file uses its part

use std::process::Command;

/// The binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_arch3d");

/// What one run printed.
pub struct Run {
    /// Exit code (-1 when killed by a signal).
    pub code: i32,
    /// Standard output.
    pub stdout: String,
    /// Standard error.
    pub stderr: String,
}

/// Runs `arch3d args` on the CPU compute path.
pub fn arch3d(args: &[&str]) -> Run {
    let out = Command::new(BIN)
        .args(args)
        .env("ARCH3D_COMPUTE", "cpu")
        .output()
        .expect("run arch3d");
    Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// The workspace's root.
pub fn workspace() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the cli crate lies in the workspace")
        .to_path_buf()
}

/// The Python the Python suites run on (`ARCH3D_PYTHON`, else `scripts/pyenv.sh`'s venv in
/// `target/pyenv`), or `None` outside CI when there is none (the test then says it is skipped;
/// in CI a missing interpreter fails it).
pub fn python(test: &str) -> Option<std::path::PathBuf> {
    let python = std::env::var_os("ARCH3D_PYTHON")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| workspace().join("target/pyenv/bin/python"));
    if python.is_file() {
        return Some(python);
    }
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!(
            "{test}: no Python at {} (run scripts/pyenv.sh)",
            python.display()
        );
    }
    eprintln!(
        "{test}: skipped, no Python at {} (run scripts/pyenv.sh)",
        python.display()
    );
    None
}
