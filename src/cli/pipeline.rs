//! The whole job and its input: `odah synth`, `pipeline`, `demo`, `merge`, `eval`, `verify`.

use super::{positive_finite, print_summary};
use clap::Args;
use odah::gpu::ContextOptions;
use std::path::PathBuf;

/// Generate a synthetic study like the method's: skaters (models with
/// the truth), static and dynamic marker trials with realistic errors,
/// some made bad on purpose, ground-truth motions and setups.
#[derive(Args)]
pub(crate) struct SynthCmd {
    /// Number of skaters.
    #[arg(long, default_value_t = 6)]
    skaters: usize,
    /// Number of dynamic trials, over all skaters.
    #[arg(long, default_value_t = 52)]
    trials: usize,
    /// Seed (same seed, same files).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Frames per second.
    #[arg(long, default_value_t = 240.0, value_parser = positive_finite)]
    rate: f64,
    /// Metres of the straight each trial covers.
    #[arg(long, default_value_t = 40.0, value_parser = positive_finite)]
    length: f64,
    /// Trials made bad on purpose (selection must reject them).
    #[arg(long, default_value_t = 6)]
    bad: usize,
    /// Exact markers: no soft tissue, noise, gaps or spikes.
    #[arg(long)]
    clean: bool,
    /// Output folder (must not exist or be empty).
    #[arg(long)]
    out: PathBuf,
}

impl SynthCmd {
    pub(crate) fn run(self, _ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let SynthCmd {
            skaters,
            trials,
            seed,
            rate,
            length,
            bad,
            clean,
            out,
        } = self;
        let cfg = odah::synth::study::StudyConfig {
            skaters,
            trials,
            seed,
            rate,
            length,
            bad_trials: bad,
            artefacts: if clean {
                odah::synth::markers::ArtefactConfig::none()
            } else {
                Default::default()
            },
            ..Default::default()
        };
        let study = odah::synth::study::write_study(&cfg, &out)?;
        let frames: usize = study.trials.iter().map(|t| t.frames).sum();
        println!(
            "wrote {}: {} skaters, {} trials ({} made bad on purpose), {frames} frames",
            out.display(),
            study.skaters.len(),
            study.trials.len(),
            study.trials.iter().filter(|t| t.bad).count()
        );
        Ok(())
    }
}

/// The whole job: stages 1–4 over a study as described by a TOML
/// configuration, into a dataset folder (videos, labels, stage reports,
/// evaluation, report and a manifest with checksums). Rerun the same
/// command after an interruption to resume.
#[derive(Args)]
pub(crate) struct PipelineCmd {
    /// The configuration (TOML; see `odah demo --print-config`).
    config: PathBuf,
    /// Dataset folder.
    #[arg(long)]
    out: PathBuf,
    /// Run only shard I of N (1-based), for job arrays; join with `odah merge`.
    #[arg(long)]
    shard: Option<String>,
    /// Print the job list and its estimated cost; run nothing.
    #[arg(long)]
    dry_run: bool,
}

impl PipelineCmd {
    pub(crate) fn run(self, ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let PipelineCmd {
            config,
            out,
            shard,
            dry_run,
        } = self;
        let (cfg, bytes) = odah::pipeline::PipelineConfig::read(&config)?;
        let shard = shard.as_deref().map(odah::pipeline::Shard::parse).transpose()?;
        let opts = odah::pipeline::RunOptions {
            out,
            shard,
            dry_run,
            ctx,
        };
        let s = odah::pipeline::run(&cfg, &bytes, &opts)?;
        if !dry_run {
            print_summary(&opts.out, &s);
        }
        Ok(())
    }
}

/// `odah pipeline` on the built-in synthetic skaters: small by default
/// (a few minutes on two cores with lavapipe), the method's scale with --full.
#[derive(Args)]
pub(crate) struct DemoCmd {
    /// Dataset folder.
    #[arg(long, default_value = "odah-demo")]
    out: PathBuf,
    /// The method's scale: 6 skaters, 52 trials, set-ups 1–4 at 1920×1080.
    #[arg(long)]
    full: bool,
    /// Print the configuration and exit (a starting point for your own).
    #[arg(long)]
    print_config: bool,
    /// Print the job list and its estimated cost; run nothing.
    #[arg(long)]
    dry_run: bool,
}

impl DemoCmd {
    pub(crate) fn run(self, ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let DemoCmd {
            out,
            full,
            print_config,
            dry_run,
        } = self;
        let text = odah::pipeline::config::demo_config(full);
        if print_config {
            print!("{text}");
            return Ok(());
        }
        let path = PathBuf::from(if full { "odah-demo-full.toml" } else { "odah-demo.toml" });
        let cfg = odah::pipeline::PipelineConfig::parse(&text, &path)?;
        let opts = odah::pipeline::RunOptions {
            out,
            shard: None,
            dry_run,
            ctx,
        };
        let s = odah::pipeline::run(&cfg, text.as_bytes(), &opts)?;
        if !dry_run {
            print_summary(&opts.out, &s);
        }
        Ok(())
    }
}

/// Join the outputs of `odah pipeline --shard` runs into one dataset and
/// run the jobs that need all of it (evaluation, report).
#[derive(Args)]
pub(crate) struct MergeCmd {
    /// Shard dataset folders.
    #[arg(num_args = 1.., required = true)]
    shards: Vec<PathBuf>,
    /// Merged dataset folder.
    #[arg(long)]
    out: PathBuf,
}

impl MergeCmd {
    pub(crate) fn run(self, ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let MergeCmd { shards, out } = self;
        let s = odah::pipeline::merge(&shards, &out, &ctx)?;
        print_summary(&out, &s);
        Ok(())
    }
}

/// Stage 4: joint-angle MAE (the method's eq. 5) of predicted motions
/// against the truth, per coordinate, set-up and arm condition (its
/// Tables 5 and 6), as CSV, JSON and Markdown.
#[derive(Args)]
pub(crate) struct EvalCmd {
    /// Predicted motion (.mot) or a folder of them (setupN folders give the set-up).
    #[arg(long)]
    pred: PathBuf,
    /// Ground-truth motion (.mot) or a folder of them (paired by file name).
    #[arg(long)]
    truth: PathBuf,
    /// Folder for mae_trials.csv, mae_groups.csv, mae.json and mae.md.
    #[arg(long)]
    out: Option<PathBuf>,
}

impl EvalCmd {
    pub(crate) fn run(self, _ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let EvalCmd { pred, truth, out } = self;
        let items = odah::evaluation::pair(&pred, &truth)?;
        let r = odah::evaluation::evaluate(&items)?;
        if let Some(o) = &out {
            r.write(o)?;
            eprintln!("wrote {}", o.display());
        }
        print!("{}", r.markdown());
        Ok(())
    }
}

/// Verify a dataset against its manifest (sizes and SHA-256 of every file).
#[derive(Args)]
pub(crate) struct VerifyCmd {
    /// Dataset folder.
    dir: PathBuf,
}

impl VerifyCmd {
    pub(crate) fn run(self, _ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let VerifyCmd { dir } = self;
        let m = odah::pipeline::manifest::Manifest::load(&dir)?;
        let (bad, unlisted) = m.verify(&dir)?;
        if !bad.is_empty() {
            return Err(odah::Error::Invalid(format!(
                "{}: {} of {} files missing or changed: {}",
                dir.display(),
                bad.len(),
                m.files.len(),
                odah::pipeline::manifest::Manifest::preview(&bad)
            )));
        }
        if !unlisted.is_empty() {
            return Err(odah::Error::Invalid(format!(
                "{}: {} files are not in manifest.json (not made by this run?): {}",
                dir.display(),
                unlisted.len(),
                odah::pipeline::manifest::Manifest::preview(&unlisted)
            )));
        }
        println!("{}: all {} files match manifest.json", dir.display(), m.files.len());
        Ok(())
    }
}
