//! `arch3d bench attitude LOG`: the attitude filter's speed on a real log (a BROAD `.mat`
//! trial or an x-io `.csv`), and its error where the log has a reference.

use std::path::PathBuf;

use arch3d_engine::attitude::{self, bench};
use arch3d_engine::{formats, Result};
use clap::Args;

#[derive(Args, Debug)]
pub(crate) struct BenchAttitudeArgs {
    /// The log: a BROAD trial (`.mat`) or an x-io CSV (`.csv`).
    log: PathBuf,
    /// Runs over the whole log each way; the fastest is reported.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Also write the figures here (`arch3d-bench-attitude/1`).
    #[arg(long)]
    json: Option<PathBuf>,
}

pub(crate) fn bench_attitude(a: BenchAttitudeArgs) -> Result<()> {
    let (log, trial) = attitude::read_log(&a.log)?;
    let b = bench::bench_filter(&log, trial.as_ref(), a.repeats);
    println!(
        "{}: {} samples, fastest of {} runs, one thread",
        a.log.display(),
        b.samples,
        b.repeats
    );
    println!(
        "  arch3d filter, gyro + acc + compass  {:>8.2} M samples/s",
        b.samples_per_s_compass / 1e6
    );
    println!(
        "  arch3d filter, gyro + acc            {:>8.2} M samples/s",
        b.samples_per_s_gyro_acc / 1e6
    );
    if let Some([total, heading, inclination]) = b.errors_deg {
        println!(
            "  error over the motion phases: total {total:.3}°, heading {heading:.3}°, inclination {inclination:.3}° RMS"
        );
    }
    if let Some(path) = &a.json {
        formats::write(path, &b)?;
    }
    Ok(())
}
