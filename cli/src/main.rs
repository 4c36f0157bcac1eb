//! `arch3d`: the command line of the arch3d engine.

mod cmd;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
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

/// Distinct exit codes by class (the README's table): 2 usage, 3 bad input data, 4 compute
/// device, 5 solver, 6 internal, 7 hardware device; clap's own usage errors are 2 too.
fn exit_code(e: &arch3d_engine::Error) -> u8 {
    e.exit_code()
}
