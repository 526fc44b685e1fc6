//! `odah bench ...`: each kernel timed together with the error it buys, against
//! a peer measured in the same run (the f64 CPU path, OpenSim, smplx, Blender).

pub mod fk;
pub mod ik;
pub mod lbs;
pub mod render;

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
