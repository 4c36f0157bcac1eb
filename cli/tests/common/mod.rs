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
