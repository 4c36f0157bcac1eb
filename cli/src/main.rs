//! `arch3d`: the command line of the arch3d engine.

mod cmd;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    quiet_wayland();
    let filter = tracing_subscriber::EnvFilter::try_from_env("ARCH3D_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    let cli = cmd::Cli::parse();
    match cmd::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("arch3d: error: {e}");
            ExitCode::from(exit_code(&e))
        }
    }
}

/// Mesa's Vulkan drivers ask libwayland for a display when the GPU path opens an adapter, and
/// without `XDG_RUNTIME_DIR` it prints an error twice, though a command-line run needs no display
/// and succeeds. Where the variable is unset, point it at the temporary folder (which holds no
/// Wayland socket, so no display is found, silently). Called first, before any thread exists.
fn quiet_wayland() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
}

/// Distinct exit codes by class (the README's table): 2 usage, 3 bad input data, 4 compute
/// device, 5 solver, 6 internal, 7 hardware device; clap's own usage errors are 2 too.
fn exit_code(e: &arch3d_engine::Error) -> u8 {
    e.exit_code()
}
