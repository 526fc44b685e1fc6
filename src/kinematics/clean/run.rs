//! The cleaning step as a job: read a trial, clean it, write the cleaned
//! trial; `odah clean` and the pipeline's clean job both call [`run`].

use super::{clean_trial, CleanConfig, TrialReport};
use crate::formats::trc;
use crate::{Error, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// What `odah clean` did to one file.
#[derive(Debug, Clone, Serialize)]
pub struct CleanReport {
    /// The input trial.
    pub input: PathBuf,
    /// The cleaned trial written.
    pub output: PathBuf,
    /// The thresholds used.
    pub config: CleanConfig,
    /// What was found and done.
    pub trial: TrialReport,
}

impl CleanReport {
    /// A few lines for the terminal: the totals, and the markers that need a look.
    pub fn summary(&self) -> String {
        let t = &self.trial;
        let mut s = format!(
            "clean: {} → {} frames (trimmed {} at the start, {} at the end); {} spikes removed; \
             {} gaps: {} filled, {} left missing",
            t.frames_in,
            t.frames_out,
            t.trimmed_start,
            t.trimmed_end,
            t.spikes_removed,
            t.gaps_found,
            t.gaps_filled,
            t.gaps_left
        );
        for m in &t.markers {
            let left: Vec<String> = m
                .gaps
                .iter()
                .filter(|g| !g.filled)
                .map(|g| format!("{}+{}", g.start, g.frames))
                .collect();
            if !left.is_empty() {
                s.push_str(&format!(
                    "\n  {}: gaps left at frame+length {}",
                    m.name,
                    left.join(", ")
                ));
            }
            if m.jittery {
                s.push_str(&format!("\n  {}: jitter {:.2} mm", m.name, m.jitter * 1e3));
            }
        }
        s.push_str(&format!("\nwrote {}", self.output.display()));
        s
    }
}

/// Reads `trc_in`, cleans it with `config`, writes the cleaned trial to `out`.
pub fn run(trc_in: &Path, out: &Path, config: &CleanConfig) -> Result<CleanReport> {
    let data = trc::read_trc(trc_in)?;
    let (cleaned, trial) = clean_trial(&data, config).map_err(|e| match e {
        Error::Invalid(m) => Error::Invalid(format!("{}: {m}", trc_in.display())),
        e => e,
    })?;
    crate::formats::ensure_parent(out)?;
    trc::write_trc(&cleaned, out)?;
    Ok(CleanReport {
        input: trc_in.to_path_buf(),
        output: out.to_path_buf(),
        config: config.clone(),
        trial,
    })
}
