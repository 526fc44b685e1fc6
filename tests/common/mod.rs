//! Shared test helpers: locating the fixtures without copying them.
#![allow(dead_code)]

use std::path::PathBuf;

/// The fixtures root ($ODAH_FIXTURES or ../shared/fixtures next to the crate),
/// or `None` (after printing why) so the test can skip.
pub fn fixtures() -> Option<PathBuf> {
    let root = std::env::var_os("ODAH_FIXTURES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/fixtures"));
    if root.join("opensim/rajagopal").is_dir() {
        Some(root)
    } else {
        println!("skipped: fixtures not found at {}", root.display());
        None
    }
}

/// The Rajagopal fixture folder.
pub fn rajagopal() -> Option<PathBuf> {
    fixtures().map(|f| f.join("opensim/rajagopal"))
}
