//! The command line's subcommands, one file per stage: clap structs whose
//! `run` calls the library and prints. No stage logic lives here.

pub(crate) mod bench;
pub(crate) mod body;
pub(crate) mod fit;
pub(crate) mod kinematics;
pub(crate) mod pipeline;
pub(crate) mod render;

/// The end-of-run summary: jobs run and skipped, the dataset's size, and
/// where the report is.
pub(crate) fn print_summary(out: &std::path::Path, s: &odah::pipeline::RunSummary) {
    println!(
        "{} jobs run, {} already done; {} files, {:.1} MB in {} ({:.1} s)",
        s.ran.len(),
        s.skipped,
        s.files,
        s.bytes as f64 / 1e6,
        out.display(),
        s.seconds
    );
    let mut slow = s.ran.clone();
    slow.sort_by(|a, b| b.1.total_cmp(&a.1));
    for (id, secs) in slow.iter().take(5) {
        println!("  {id}: {secs:.1} s");
    }
    let report = out.join("report/report.md");
    if report.exists() {
        println!("report: {}", report.display());
    }
    let mae = out.join("stage4/eval/mae.md");
    if let Ok(t) = std::fs::read_to_string(&mae) {
        // The summary table: the first block of the evaluation.
        for line in t.lines().take_while(|l| !l.starts_with("###")) {
            println!("{line}");
        }
    }
}

/// A count that must be at least 1 (frames, iterations, influences).
pub(crate) fn positive_count(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("expected at least 1".into()),
        Ok(v) => Ok(v),
        Err(e) => Err(format!("'{s}': {e}")),
    }
}

/// A count from 1 to `max`: sizes that set what a command allocates are
/// bounded before it allocates.
pub(crate) fn count_up_to(max: usize) -> impl Fn(&str) -> Result<usize, String> + Clone + Send + Sync + 'static {
    move |s| match positive_count(s)? {
        v if v > max => Err(format!("{v} is more than the {max} allowed")),
        v => Ok(v),
    }
}

/// Samples per pixel: the counts Vulkan devices offer.
/// `--look`: the features of the skater's look.
pub(crate) fn look_features(s: &str) -> Result<odah::render::Features, String> {
    odah::render::Features::parse(s).map_err(|e| e.to_string())
}

pub(crate) fn msaa_samples(s: &str) -> Result<u32, String> {
    match s.parse::<u32>() {
        Ok(v @ (1 | 2 | 4 | 8)) => Ok(v),
        Ok(v) => Err(format!("{v}: expected 1, 2, 4 or 8")),
        Err(e) => Err(format!("'{s}': {e}")),
    }
}

/// A number that must be finite (an angle).
pub(crate) fn finite(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) => Err(format!("{v} is not a finite number")),
        Err(e) => Err(format!("'{s}': {e}")),
    }
}

/// A number that must be positive and finite (a focal length, a distance).
pub(crate) fn positive_finite(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(v) => Err(format!("{v} is not a positive finite number")),
        Err(e) => Err(format!("'{s}': {e}")),
    }
}
