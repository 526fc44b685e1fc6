//! What each `odah` subcommand does, as library functions so that tests can
//! call them and the binary stays a thin argument parser.

pub mod bench_fk;
pub mod bench_ik;
pub mod bench_lbs;
pub mod bench_render;
pub mod body;
pub mod cameras;
pub mod fit;
pub mod render;
pub mod select;

use std::path::PathBuf;

/// The shared fixtures folder benchmarks default to: `$ODAH_FIXTURES`, else
/// `../shared/fixtures` beside the source (it may not exist in a user's clone).
pub fn fixtures_dir() -> PathBuf {
    std::env::var_os("ODAH_FIXTURES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/fixtures"))
}

/// The median of timing samples (the upper one for an even count); benchmarks
/// report it so one interrupted repetition does not move the figure.
pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
