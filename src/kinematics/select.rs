//! `odah select`: stage 1's trial selection over a subject's (or study's)
//! trials — IK per trial, the method's per-marker RMSE (eq. 1) and total RMSE
//! (eq. 2), and a table laid out like the method's Table 2 with the decision
//! and, for each rejection, the markers and frames that caused it.

use crate::formats::atomic_write;
use crate::kinematics::ik::{self, IkConfig};
use crate::kinematics::metrics::{Decision, SelectionCriteria};
use crate::{Error, Result};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

/// One trial's row.
#[derive(Debug, Serialize)]
pub struct TrialRow {
    /// The marker file.
    pub trial: PathBuf,
    /// Frames solved.
    pub frames: usize,
    /// The decision with every marker's RMSE.
    pub decision: Decision,
}

/// The whole selection.
#[derive(Debug, Serialize)]
pub struct Selection {
    /// The criteria applied.
    pub criteria: SelectionCriteria,
    /// One row per trial, in the order given.
    pub trials: Vec<TrialRow>,
}

impl Selection {
    /// Trials kept.
    pub fn kept(&self) -> usize {
        self.trials.iter().filter(|t| t.decision.passed).count()
    }

    /// The limited markers present in any trial, in the criteria's order.
    fn columns(&self) -> Vec<(String, f64)> {
        let mut cols: Vec<(String, f64)> = Vec::new();
        for l in &self.criteria.limits {
            let mut names: Vec<&String> = self
                .trials
                .iter()
                .flat_map(|t| t.decision.per_marker.iter().map(|(n, _)| n))
                .filter(|n| crate::kinematics::metrics::name_matches(n, &l.pattern))
                .collect();
            names.sort();
            names.dedup();
            for n in names {
                if !cols.iter().any(|(c, _)| c == n) {
                    cols.push((n.clone(), l.limit));
                }
            }
        }
        cols
    }

    /// The cells of the method's Table 2: header, the limits row, one row per
    /// trial (trial, selection, total RMSE and each limited marker's RMSE, cm)
    /// and a footnote per rejected trial naming the markers and frames.
    fn cells(&self) -> (Vec<String>, Vec<String>, Vec<Vec<String>>, Vec<String>) {
        let cols = self.columns();
        let mut header = vec!["trial".to_string(), "selection".into(), "total RMSE".into()];
        header.extend(cols.iter().map(|(c, _)| c.clone()));
        let mut limits = vec![
            "(limit, cm)".to_string(),
            String::new(),
            format!("{:.1}", self.criteria.total_limit * 100.0),
        ];
        limits.extend(cols.iter().map(|(_, l)| format!("{:.1}", l * 100.0)));
        let mut rows = Vec::new();
        let mut notes = Vec::new();
        for (i, t) in self.trials.iter().enumerate() {
            let name = t
                .trial
                .file_stem()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let mark = if t.decision.passed {
                "yes".to_string()
            } else {
                format!("no [{}]", notes.len() + 1)
            };
            let mut row = vec![name.clone(), mark, format!("{:.3}", t.decision.total_rmse * 100.0)];
            for (c, _) in &cols {
                row.push(match t.decision.per_marker.iter().find(|(n, _)| n == c) {
                    Some((_, r)) => format!("{:.3}", r * 100.0),
                    None => "-".into(),
                });
            }
            rows.push(row);
            if !t.decision.passed {
                let mut why = Vec::new();
                for v in &t.decision.violations {
                    why.push(format!(
                        "{} RMSE {:.2} cm > {:.1} cm (over the limit in {} of {} frames{})",
                        v.marker,
                        v.rmse * 100.0,
                        v.limit * 100.0,
                        v.frames.len(),
                        t.frames,
                        frame_ranges(&v.frames)
                    ));
                }
                if !t.decision.total_ok {
                    why.push(format!(
                        "total RMSE {:.2} cm > {:.1} cm{}",
                        t.decision.total_rmse * 100.0,
                        t.decision.total_limit * 100.0,
                        frame_ranges(&t.decision.worst_frames)
                    ));
                }
                notes.push(format!(
                    "[{}] {name} (trial {}): {}",
                    notes.len() + 1,
                    i + 1,
                    why.join("; ")
                ));
            }
        }
        (header, limits, rows, notes)
    }

    /// Tab-separated, like the method's Table 2: trial, selection, total RMSE
    /// and each limited marker's RMSE in cm, the limits in the second row, and
    /// footnotes for the rejected trials.
    pub fn table(&self) -> String {
        let (header, limits, rows, notes) = self.cells();
        let mut s = header.join("\t");
        for r in std::iter::once(&limits).chain(&rows) {
            s += "\n";
            s += &r.join("\t");
        }
        s += &format!("\nkept {} of {} trials\n", self.kept(), self.trials.len());
        for n in notes {
            s += &n;
            s.push('\n');
        }
        s
    }

    /// The same as a Markdown table with the footnotes below.
    pub fn markdown(&self) -> String {
        let (header, limits, rows, notes) = self.cells();
        let mut s = format!("| {} |\n|{}\n", header.join(" | "), "---|".repeat(header.len()));
        for r in std::iter::once(&limits).chain(&rows) {
            s += &format!("| {} |\n", r.join(" | "));
        }
        s += &format!("\nKept {} of {} trials.\n", self.kept(), self.trials.len());
        for n in notes {
            s += &format!("\n{n}\n");
        }
        s
    }

    /// The same as CSV (RFC 4180 quoting), one row per trial, no footnotes:
    /// the reasons are in the JSON.
    pub fn csv(&self) -> String {
        let (header, limits, rows, _) = self.cells();
        let quote = |c: &String| {
            if c.contains([',', '"', '\n']) {
                format!("\"{}\"", c.replace('"', "\"\""))
            } else {
                c.clone()
            }
        };
        std::iter::once(&header)
            .chain(std::iter::once(&limits))
            .chain(&rows)
            .map(|r| r.iter().map(quote).collect::<Vec<_>>().join(",") + "\n")
            .collect()
    }

    /// Writes the report in the format its extension names: .md, .csv or .json.
    pub fn write_report(&self, path: &Path) -> Result<()> {
        let text = match path.extension().and_then(|e| e.to_str()) {
            Some("md") => self.markdown(),
            Some("csv") => self.csv(),
            Some("json") => serde_json::to_string_pretty(self).map_err(|e| Error::Invalid(e.to_string()))?,
            _ => {
                return Err(Error::Invalid(format!(
                    "--report {}: expected a .md, .csv or .json file name",
                    path.display()
                )))
            }
        };
        atomic_write(path, |w| w.write_all(text.as_bytes()))
    }
}

/// ", frames 3–17, 40" for a sorted list of frame indices (empty when none).
fn frame_ranges(frames: &[usize]) -> String {
    if frames.is_empty() {
        return String::new();
    }
    let mut parts = Vec::new();
    let mut start = frames[0];
    let mut prev = frames[0];
    for &f in &frames[1..] {
        if f != prev + 1 {
            parts.push(if start == prev {
                format!("{start}")
            } else {
                format!("{start}–{prev}")
            });
            start = f;
        }
        prev = f;
    }
    parts.push(if start == prev {
        format!("{start}")
    } else {
        format!("{start}–{prev}")
    });
    if parts.len() > 8 {
        let n = parts.len();
        parts.truncate(8);
        parts.push(format!("… ({} more runs)", n - 8));
    }
    format!(", frames {}", parts.join(", "))
}

/// Reads selection criteria from JSON, naming the file and what was expected.
pub fn read_criteria(path: &Path) -> Result<SelectionCriteria> {
    let text = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let c: SelectionCriteria = serde_json::from_slice(&text).map_err(|e| {
        Error::format(path, format!("{e}; expected {{\"limits\": [{{\"pattern\": \"C7\", \"limit\": 0.02}}], \"total_limit\": 0.015}} (metres)"))
    })?;
    // Positive and finite (NaN fails the comparison, so it is refused too).
    let valid = |x: f64| x > 0.0 && x.is_finite();
    if !valid(c.total_limit) || c.limits.iter().any(|l| !valid(l.limit) || l.pattern.is_empty()) {
        return Err(Error::format(
            path,
            "limits must be positive numbers (metres) with non-empty patterns",
        ));
    }
    Ok(c)
}

/// Solves IK for every trial (outputs in `out`), applies `criteria`, and writes
/// `selection.tsv` and `selection.json` there. With `gpu`, each trial is
/// solved by the batched device path (`odah ik --gpu`).
pub fn run(
    model: &Path,
    setup: Option<&Path>,
    trials: &[PathBuf],
    out: &Path,
    criteria: SelectionCriteria,
    gpu: Option<&crate::gpu::ContextOptions>,
) -> Result<Selection> {
    if trials.is_empty() {
        return Err(Error::Invalid("no trials given (--trc FILE...)".into()));
    }
    let stem = |i: usize, trc: &Path| {
        trc.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| format!("trial{i}"))
    };
    for (i, t) in trials.iter().enumerate() {
        if let Some(o) = trials[..i].iter().find(|o| stem(0, o) == stem(0, t)) {
            return Err(Error::Invalid(format!(
                "{} and {} are both trial '{}': their outputs would overwrite each other",
                o.display(),
                t.display(),
                stem(i, t)
            )));
        }
    }
    // The trials' motions and errors and the tables appear together or not at
    // all: a bad third trial leaves neither the first two's files nor a new
    // folder behind.
    let made = !out.exists();
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let r = crate::formats::all_or_nothing(|| {
        // One Vulkan context for all trials, and their device IK built once while
        // the model and task set stay the same.
        let ctx = gpu.map(crate::gpu::Context::new).transpose()?;
        let mut cache = None;
        let mut rows = Vec::with_capacity(trials.len());
        for (i, trc) in trials.iter().enumerate() {
            let stem = stem(i, trc);
            crate::progress::line(&format!("[{}/{}] {}", i + 1, trials.len(), trc.display()));
            let opts = IkConfig {
                model: Some(model.to_path_buf()),
                marker_file: Some(trc.clone()),
                output_motion: Some(out.join(format!("{stem}.mot"))),
                errors_file: Some(out.join(format!("{stem}_ik_marker_errors.sto"))),
                criteria: Some(criteria.clone()),
                gpu: gpu.cloned(),
                only_these_outputs: true,
                ..Default::default()
            };
            let report = ik::run_with(setup, &opts, ctx.as_ref().map(|c| (c, &mut cache)))?;
            crate::progress::fraction(i, trials.len());
            rows.push(TrialRow {
                trial: crate::formats::relative_to(trc, out),
                frames: report.frames,
                decision: report.selection,
            });
        }
        let sel = Selection { criteria, trials: rows };
        write_outputs(&sel, out)?;
        Ok(sel)
    });
    if r.is_err() && made {
        let _ = std::fs::remove_dir(out);
    }
    r
}

/// `selection.tsv` and `selection.json` in `out`.
pub fn write_outputs(sel: &Selection, out: &Path) -> Result<()> {
    atomic_write(&out.join("selection.tsv"), |w| w.write_all(sel.table().as_bytes()))?;
    let json = serde_json::to_vec_pretty(sel).map_err(|e| Error::Invalid(e.to_string()))?;
    atomic_write(&out.join("selection.json"), |w| w.write_all(&json))
}
