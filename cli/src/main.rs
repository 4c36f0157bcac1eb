//! `arch3d`: the command line of the arch3d engine.

mod commands;
mod sim_cmds;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let filter = tracing_subscriber::EnvFilter::try_from_env("ARCH3D_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    let cli = commands::Cli::parse();
    match commands::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("arch3d: error: {e}");
            ExitCode::from(exit_code(&e))
        }
    }
}

/// Distinct exit codes: 3 bad input data, 4 compute device, 5 anything else (clap uses 2).
fn exit_code(e: &arch3d_engine::Error) -> u8 {
    match e {
        arch3d_engine::Error::Io { .. } | arch3d_engine::Error::Invalid { .. } => 3,
        arch3d_engine::Error::Kernel(_) => 4,
        arch3d_engine::Error::Usage(_) | arch3d_engine::Error::Device(_) => 5,
    }
}
