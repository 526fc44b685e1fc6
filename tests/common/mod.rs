//! Shared helpers for integration tests.
#![allow(dead_code)]

pub mod pickle;

use std::path::PathBuf;

/// Every file below `dir` (not folders), sorted.
pub fn files_under(dir: &std::path::Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The shared fixtures folder: $ODAH_FIXTURES, else ../shared/fixtures beside the
/// checkout. `None` (and a plain "skipped" line) when absent, as in a user's clone.
pub fn fixtures() -> Option<PathBuf> {
    let dir = odah::bench::fixtures_dir();
    if dir.is_dir() {
        Some(dir)
    } else {
        println!("skipped: fixtures not found at {} (set ODAH_FIXTURES)", dir.display());
        None
    }
}

/// A GPU context for tests, with the validation layer when it is installed
/// (CI installs it and sets ODAH_REQUIRE_VALIDATION=1 so its absence fails).
pub fn gpu() -> odah::gpu::Context {
    let require = std::env::var("ODAH_REQUIRE_VALIDATION").is_ok_and(|v| v == "1");
    let opts = odah::gpu::ContextOptions {
        validation: true,
        ..Default::default()
    };
    match odah::gpu::Context::new(&opts) {
        Ok(c) => c,
        Err(e) if !require => {
            eprintln!("validation layer unavailable ({e}); running without it");
            odah::gpu::Context::new(&odah::gpu::ContextOptions::default()).expect("Vulkan device")
        }
        Err(e) => panic!("{e}"),
    }
}

/// Fails the test if the validation layer reported anything on `ctx`.
pub fn assert_clean(ctx: &odah::gpu::Context) {
    assert_eq!(
        ctx.validation_errors(),
        0,
        "Vulkan validation reported errors (see stderr)"
    );
}

/// Small deterministic PRNG (splitmix64) so tests need no extra crate.
pub struct Rng(pub u64);
impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// The Rajagopal fixture folder.
pub fn rajagopal() -> Option<PathBuf> {
    fixtures().map(|f| f.join("opensim/rajagopal")).filter(|p| p.is_dir())
}

/// A test's own scratch folder under the system temp dir, emptied when made
/// and removed when the test passes. A failing test keeps it and says where,
/// to look at; a passing one leaves nothing behind (the render tests alone
/// wrote about 190 MB a run).
pub struct Scratch(PathBuf);

impl Scratch {
    /// `odah-<tag>-<pid>`; `tag` must be unique among the binary's tests,
    /// which run in parallel in one process.
    pub fn new(tag: &str) -> Scratch {
        let d = std::env::temp_dir().join(format!("odah-{tag}-{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        Scratch(d)
    }
}

impl std::ops::Deref for Scratch {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept {} for inspection", self.0.display());
        } else {
            std::fs::remove_dir_all(&self.0).ok();
        }
    }
}

impl AsRef<std::path::Path> for Scratch {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

/// The seed of the property tests' runners: fixed, so CI repeats itself;
/// ODAH_FUZZ_SEED picks another set of cases for a run outside CI.
pub fn fuzz_seed() -> proptest::test_runner::RngSeed {
    let n = std::env::var("ODAH_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0x0DA4_F022);
    proptest::test_runner::RngSeed::Fixed(n)
}
