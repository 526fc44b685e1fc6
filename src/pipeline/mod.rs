//! `odah pipeline`: stages 1–4 over a whole study as a list of jobs, each
//! owning its output folders, so a long run can be killed and resumed, split
//! across machines and merged, and still give the same bytes.
//!
//! The rules that make that hold:
//! - a job's outputs live only under the folders it owns; before it runs,
//!   those are removed (with any temporary files a killed run left), so a
//!   half-finished job never survives;
//! - a job is finished when its marker (`.odah/jobs/<id>.json`, written
//!   atomically after its outputs) lists every file it wrote with its size
//!   and SHA-256; a rerun skips such jobs;
//! - nothing written into the dataset depends on time, the machine or the
//!   output folder (paths inside files are relative; timings go to `logs/`,
//!   which the manifest leaves out);
//! - `--shard I/N` takes every N-th leaf job (renders, baselines) and the
//!   jobs they need; `odah merge` joins the shards and runs the jobs that
//!   read them all (evaluation, report).

pub mod config;
pub mod index;
pub mod manifest;
pub mod plan;
pub mod report;

pub use config::PipelineConfig;
pub use plan::{Job, Plan, Task};

use crate::gpu::ContextOptions;
use crate::{Error, Result};
use manifest::{hash_tree, JobMarker, Manifest};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One shard of a job list.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    /// 0-based index.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// Parses `I/N` (1-based I, as Slurm's and Kubernetes' indices are
    /// turned into with `$((SLURM_ARRAY_TASK_ID))` or `JOB_COMPLETION_INDEX + 1`).
    pub fn parse(s: &str) -> Result<Shard> {
        let bad = || Error::Invalid(format!("--shard '{s}': expected I/N with 1 ≤ I ≤ N, e.g. 2/8"));
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (i, n): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if n == 0 || i == 0 || i > n {
            return Err(bad());
        }
        Ok(Shard { index: i - 1, count: n })
    }
}

/// How to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The dataset folder.
    pub out: PathBuf,
    /// Only this shard.
    pub shard: Option<Shard>,
    /// Print the plan and its cost, run nothing.
    pub dry_run: bool,
    /// Device selection.
    pub ctx: ContextOptions,
}

/// What a run did.
#[derive(Debug, Clone, Default)]
pub struct RunSummary {
    /// Jobs run now.
    pub ran: Vec<(String, f64)>,
    /// Jobs found finished and skipped.
    pub skipped: usize,
    /// Files in the manifest.
    pub files: usize,
    /// Their bytes.
    pub bytes: u64,
    /// Wall seconds.
    pub seconds: f64,
}

const STATE: &str = ".odah";

/// `p` made absolute with its links resolved, also where its last parts do
/// not exist yet.
fn resolved(p: &Path) -> PathBuf {
    let mut rest = Vec::new();
    let mut at = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    loop {
        if let Ok(c) = std::fs::canonicalize(&at) {
            return rest.iter().rev().fold(c, |acc: PathBuf, n| acc.join(n));
        }
        match (at.file_name().map(|n| n.to_os_string()), at.parent()) {
            (Some(n), Some(parent)) => {
                rest.push(n);
                at = parent.to_path_buf();
            }
            _ => return p.to_path_buf(),
        }
    }
}

/// The pipeline writes only inside `--out` and never into the study it
/// reads: a dataset inside the study folder (or a study inside the dataset,
/// whose jobs remove the folders they own) is refused.
fn refuse_overlap(study: &Path, out: &Path) -> Result<()> {
    let (s, o) = (resolved(study), resolved(out));
    if o.starts_with(&s) || s.starts_with(&o) {
        return Err(Error::Invalid(format!(
            "--out {} and the study folder {} overlap; odah never writes into a study: give an --out outside it",
            out.display(),
            study.display()
        )));
    }
    Ok(())
}

/// A run removes the folders its jobs own before redoing them, so it must
/// never run in a folder that is not one of its datasets: a user's own
/// `input/` or `report/` would go. New, empty or odah's own folders only.
fn refuse_foreign(out: &Path) -> Result<()> {
    let Ok(mut entries) = std::fs::read_dir(out) else {
        return Ok(());
    };
    if out.join(STATE).is_dir() || entries.next().is_none() {
        return Ok(());
    }
    Err(Error::Invalid(format!(
        "{} exists, is not empty and holds no odah dataset (no {STATE}/); give a new or empty folder",
        out.display()
    )))
}

/// One run per dataset folder at a time: two runs into one folder (a job
/// array task started twice, say) would remove each other's half-written
/// jobs. An advisory lock on `.odah/lock` (flock), which the OS drops when
/// the process dies however it dies, so a killed run never blocks its
/// resume; the file holds the holder's host and process id for the message.
struct RunLock(#[allow(dead_code)] std::fs::File);

impl RunLock {
    fn take(state: &Path) -> Result<RunLock> {
        let p = state.join("lock");
        let mut f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&p)
            .map_err(|e| Error::io(&p, e))?;
        match f.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let holder = std::fs::read_to_string(&p).unwrap_or_default();
                return Err(Error::Invalid(format!(
                    "{} is being written by another odah run ({}); wait for it, or give another --out",
                    state.parent().unwrap_or(state).display(),
                    if holder.trim().is_empty() {
                        "unknown process"
                    } else {
                        holder.trim()
                    }
                )));
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(Error::io(&p, e)),
        }
        let host = std::fs::read_to_string("/etc/hostname").unwrap_or_default();
        let me = format!("host {}, process {}", host.trim(), std::process::id());
        use std::io::{Seek, Write};
        let _ = f.set_len(0);
        let _ = f.seek(std::io::SeekFrom::Start(0));
        let _ = f.write_all(me.as_bytes());
        Ok(RunLock(f))
    }
}

/// Runs (or resumes) the pipeline: `config_bytes` is the configuration
/// file's content, kept in the dataset so a resume or a merge can tell it is
/// the same job.
pub fn run(cfg: &PipelineConfig, config_bytes: &[u8], opts: &RunOptions) -> Result<RunSummary> {
    run_holding(cfg, config_bytes, opts, None)
}

/// [`run`], with the dataset's lock already taken (by `merge`, which must
/// hold it from before its first copy to the end of the jobs it runs).
fn run_holding(
    cfg: &PipelineConfig,
    config_bytes: &[u8],
    opts: &RunOptions,
    held: Option<RunLock>,
) -> Result<RunSummary> {
    let t0 = Instant::now();
    let out = &opts.out;
    let state = out.join(STATE);
    let saved = state.join("config.toml");
    if saved.exists() {
        let old = std::fs::read(&saved).map_err(|e| Error::io(&saved, e))?;
        if old != config_bytes {
            return Err(Error::Invalid(format!(
                "{} holds a run of a different configuration ({}); give a new --out, or delete the folder to start over",
                out.display(),
                saved.display()
            )));
        }
    }
    refuse_foreign(out)?;
    if let Some(study) = &cfg.study.dir {
        refuse_overlap(study, out)?;
    }
    let plan = Plan::load_or_make(cfg, out)?;
    let selected = plan.select(opts.shard);
    if opts.dry_run {
        print!("{}", plan.describe(cfg, &selected, opts.shard));
        return Ok(RunSummary::default());
    }
    for d in [&state, &state.join("jobs"), &out.join("logs")] {
        std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }
    let _lock = match held {
        Some(l) => l,
        None => RunLock::take(&state)?,
    };
    crate::formats::atomic_write(&saved, |w| std::io::Write::write_all(w, config_bytes))?;
    crate::formats::atomic_write(&out.join("config.toml"), |w| std::io::Write::write_all(w, config_bytes))?;
    plan.save(out)?;
    let mut summary = RunSummary::default();
    let total: f64 = selected.iter().map(|&j| plan.jobs[j].cost).sum();
    let bar = indicatif::ProgressBar::new((total * 10.0).ceil() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {percent:>3}% ETA {eta:>5} {wide_msg}")
            .expect("valid template"),
    );
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut done_cost = 0.0;
    for (n, &j) in selected.iter().enumerate() {
        let job = &plan.jobs[j];
        if JobMarker::load(out, &job.id)?.is_some_and(|m| m.intact(out)) {
            summary.skipped += 1;
            done_cost += job.cost;
            bar.set_position((done_cost * 10.0) as u64);
            continue;
        }
        bar.set_message(job.id.clone());
        let t = Instant::now();
        for owned in &job.owns {
            manifest::remove_owned(out, owned)?;
        }
        let _ = std::fs::remove_file(out.join(STATE).join("jobs").join(format!("{}.json", job.id)));
        // The job's own progress moves the bar within its share and shows
        // its latest line (on a terminal; elsewhere the lines go to stderr).
        let (b2, start, share, id) = (bar.clone(), done_cost, job.cost, job.id.clone());
        let sink = move |e: crate::progress::Event| match e {
            crate::progress::Event::Fraction(f) => b2.set_position(((start + share * f) * 10.0) as u64),
            crate::progress::Event::Line(l) if tty => b2.set_message(format!("{id}: {l}")),
            crate::progress::Event::Line(l) => eprintln!("  {l}"),
        };
        let result = crate::progress::with_sink(sink, || plan::execute(&plan, job, cfg, out, &opts.ctx));
        let log = match result {
            Ok(l) => l,
            Err(e) => {
                // A failed job leaves nothing half-written behind.
                bar.finish_and_clear();
                for owned in &job.owns {
                    let _ = manifest::remove_owned(out, owned);
                }
                return Err(match e {
                    Error::Invalid(m) => Error::Invalid(format!("job {}: {m}", job.id)),
                    other => other,
                });
            }
        };
        let secs = t.elapsed().as_secs_f64();
        let mut files = Vec::new();
        for owned in &job.owns {
            files.extend(hash_tree(out, owned)?);
        }
        JobMarker {
            id: job.id.clone(),
            files,
        }
        .save(out)?;
        let text = serde_json::to_vec_pretty(&serde_json::json!({"job": job.id, "seconds": secs, "log": log}))
            .map_err(|e| Error::Invalid(e.to_string()))?;
        crate::formats::atomic_write(&out.join("logs").join(format!("{}.json", job.id)), |w| {
            std::io::Write::write_all(w, &text)
        })?;
        done_cost += job.cost;
        bar.set_position((done_cost * 10.0) as u64);
        if !tty {
            let eta = if done_cost > 0.0 {
                t0.elapsed().as_secs_f64() * (total - done_cost) / done_cost
            } else {
                0.0
            };
            eprintln!(
                "[{}/{}] {} done in {secs:.1} s{}; ETA {eta:.0} s",
                n + 1,
                selected.len(),
                job.id,
                if log.is_empty() {
                    String::new()
                } else {
                    format!(" ({log})")
                }
            );
        }
        summary.ran.push((job.id.clone(), secs));
    }
    bar.finish_and_clear();
    let m = Manifest::collect(out, &plan, &selected, opts.shard)?;
    summary.files = m.files.len();
    summary.bytes = m.files.iter().map(|f| f.bytes).sum();
    m.save(out)?;
    summary.seconds = t0.elapsed().as_secs_f64();
    Ok(summary)
}

/// Joins shard outputs into `out` (copies every file a shard's manifest
/// lists, checking that files two shards both made are the same bytes),
/// then runs the jobs that read the whole dataset. The result equals an
/// unsharded run's, byte for byte.
pub fn merge(shards: &[PathBuf], out: &Path, ctx: &ContextOptions) -> Result<RunSummary> {
    if shards.is_empty() {
        return Err(Error::Invalid("odah merge: give the shard folders".into()));
    }
    refuse_foreign(out)?;
    // Merging a shard into itself (or into a folder inside it) would copy
    // files onto their own sources and leave the shard unlisted files.
    let o = resolved(out);
    if let Some(s) = shards.iter().find(|s| o.starts_with(resolved(s))) {
        return Err(Error::Invalid(format!(
            "--out {} is the shard {} (or inside it); give a new folder for the merged dataset",
            out.display(),
            s.display()
        )));
    }
    // The lock comes before any check or copy: a live run in `out` would
    // otherwise see files appear under it (and a refused merge would only
    // say so afterwards). What this merge creates to hold it is removed again
    // when the merge is refused.
    let state = out.join(STATE);
    let made = [!out.exists(), !state.exists()];
    std::fs::create_dir_all(&state).map_err(|e| Error::io(&state, e))?;
    let lock = match RunLock::take(&state) {
        Ok(l) => l,
        Err(e) => {
            undo_made(out, made);
            return Err(e);
        }
    };
    let r = merge_locked(shards, out, ctx, lock);
    if r.is_err() {
        undo_made(out, made);
    }
    r
}

/// Removes the lock file and folders a refused merge made (folders only
/// when empty: anything else in them is not the merge's).
fn undo_made(out: &Path, [made_out, made_state]: [bool; 2]) {
    if made_state {
        let _ = std::fs::remove_file(out.join(STATE).join("lock"));
        let _ = std::fs::remove_dir(out.join(STATE));
    }
    if made_out {
        let _ = std::fs::remove_dir(out);
    }
}

fn merge_locked(shards: &[PathBuf], out: &Path, ctx: &ContextOptions, lock: RunLock) -> Result<RunSummary> {
    // Everything is checked before anything is copied, so a refused merge
    // leaves `out` as it was.
    let mut config: Option<Vec<u8>> = None;
    let mut plan_bytes: Option<Vec<u8>> = None;
    for s in shards {
        let cp = s.join(STATE).join("config.toml");
        let c = std::fs::read(&cp).map_err(|e| Error::io(&cp, e))?;
        if config.get_or_insert_with(|| c.clone()) != &c {
            return Err(Error::Invalid(format!(
                "{}: made from a different configuration",
                s.display()
            )));
        }
        let pp = s.join(STATE).join("plan.json");
        let p = std::fs::read(&pp).map_err(|e| Error::io(&pp, e))?;
        if plan_bytes.get_or_insert_with(|| p.clone()) != &p {
            return Err(Error::Invalid(format!(
                "{}: planned differently from {} (MP4 on one host, PNG on another where only one has ffmpeg?); \
                 set [stage3] outputs to \"png\" or \"mp4\" and rerun the shards",
                s.display(),
                shards[0].display()
            )));
        }
    }
    if let Ok(existing) = std::fs::read(out.join(STATE).join("config.toml")) {
        if Some(&existing) != config.as_ref() {
            return Err(Error::Invalid(format!(
                "{} holds a dataset of another configuration; give a new --out",
                out.display()
            )));
        }
    }
    // Same configuration, other plan (its first run chose PNG where the
    // shards chose MP4, say): its files would mix with the shards'.
    if let Ok(existing) = std::fs::read(out.join(STATE).join("plan.json")) {
        if Some(&existing) != plan_bytes.as_ref() {
            return Err(Error::Invalid(format!(
                "{} holds a dataset of another plan than the shards' ({}); give a new --out",
                out.display(),
                out.join(STATE).join("plan.json").display()
            )));
        }
    }
    // The plan decides what the final run removes: checked like any input.
    Plan::parse(
        plan_bytes.as_deref().unwrap_or_default(),
        &shards[0].join(STATE).join("plan.json"),
    )?;
    let mut count = None;
    let mut seen = Vec::new();
    // Each file's first shard and hash: every path is copied once, from there.
    let mut taken: std::collections::BTreeMap<String, (usize, String)> = Default::default();
    // The manifests first: a missing, repeated or changed shard is refused
    // before a file is copied.
    let mut manifests = Vec::with_capacity(shards.len());
    for (si, s) in shards.iter().enumerate() {
        let m = Manifest::load(s)?;
        let sh = m
            .shard
            .ok_or_else(|| Error::Invalid(format!("{}: not a shard (its manifest has no \"shard\")", s.display())))?;
        if *count.get_or_insert(sh.count) != sh.count {
            return Err(Error::Invalid(format!(
                "{}: shard {}/{} of a different split",
                s.display(),
                sh.index + 1,
                sh.count
            )));
        }
        if seen.contains(&sh.index) {
            return Err(Error::Invalid(format!(
                "{}: shard {} given twice",
                s.display(),
                sh.index + 1
            )));
        }
        seen.push(sh.index);
        let (changed, _) = m.verify(s)?;
        if !changed.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: {} files missing or changed since the shard ran: {}",
                s.display(),
                changed.len(),
                Manifest::preview(&changed)
            )));
        }
        for f in &m.files {
            if let Some((_, sha)) = taken.get(&f.path) {
                if *sha != f.sha256 {
                    return Err(Error::Invalid(format!(
                        "{}: {} differs from another shard's copy (the shards did not run the same software or device)",
                        s.display(),
                        f.path
                    )));
                }
            } else {
                taken.insert(f.path.clone(), (si, f.sha256.clone()));
            }
        }
        manifests.push(m);
    }
    let n = count.unwrap_or(0);
    let missing: Vec<String> = (0..n)
        .filter(|i| !seen.contains(i))
        .map(|i| format!("{}/{n}", i + 1))
        .collect();
    if !missing.is_empty() {
        return Err(Error::Invalid(format!(
            "odah merge: shards {} are missing",
            missing.join(", ")
        )));
    }
    for (path, &(si, _)) in &taken {
        let (src, dst) = (shards[si].join(path), out.join(path));
        if let Some(p) = dst.parent() {
            std::fs::create_dir_all(p).map_err(|e| Error::io(p, e))?;
        }
        let tmp = dst.with_file_name(format!(
            ".{}.merge-{}",
            dst.file_name().unwrap_or_default().to_string_lossy(),
            std::process::id()
        ));
        std::fs::copy(&src, &tmp).map_err(|e| Error::io(&src, e))?;
        std::fs::rename(&tmp, &dst).map_err(|e| Error::io(&dst, e))?;
    }
    for (s, m) in shards.iter().zip(&manifests) {
        for id in &m.jobs {
            let src = s.join(STATE).join("jobs").join(format!("{id}.json"));
            let dst_dir = out.join(STATE).join("jobs");
            std::fs::create_dir_all(&dst_dir).map_err(|e| Error::io(&dst_dir, e))?;
            let bytes = std::fs::read(&src).map_err(|e| Error::io(&src, e))?;
            crate::formats::atomic_write(&dst_dir.join(format!("{id}.json")), |w| {
                std::io::Write::write_all(w, &bytes)
            })?;
        }
    }
    // Every shard's plan is the same bytes (checked above): write it once.
    let plan_bytes = plan_bytes.unwrap_or_default();
    crate::formats::atomic_write(&out.join(STATE).join("plan.json"), |w| {
        std::io::Write::write_all(w, &plan_bytes)
    })?;
    let config = config.unwrap_or_default();
    let text = std::str::from_utf8(&config).map_err(|_| Error::Invalid("shard config is not UTF-8".into()))?;
    // Paths in the saved configuration resolve against the first shard's
    // folder only for reading; everything the remaining jobs read is in the dataset.
    let cfg = PipelineConfig::parse(text, &shards[0].join(STATE).join("config.toml"))?;
    // Everything but the whole-dataset jobs must be there now.
    let plan = Plan::load_or_make(&cfg, out)?;
    for (j, job) in plan.jobs.iter().enumerate() {
        if !job.task.reads_all() && JobMarker::load(out, &job.id)?.is_none_or(|m| !m.intact(out)) {
            return Err(Error::Invalid(format!(
                "odah merge: job {} (#{j}) is in no shard's output; rerun its shard",
                job.id
            )));
        }
    }
    run_holding(
        &cfg,
        &config,
        &RunOptions {
            out: out.to_path_buf(),
            shard: None,
            dry_run: false,
            ctx: ctx.clone(),
        },
        Some(lock),
    )
}
