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
    /// The Vulkan device that solved the trial; none: the f64 CPU path.
    pub device: Option<String>,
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
                only_these_outputs: true,
                ..Default::default()
            };
            let report = ik::run_with(setup, &opts, ctx.as_ref().map(|c| (c, &mut cache)))?;
            crate::progress::fraction(i, trials.len());
            rows.push(TrialRow {
                trial: crate::formats::relative_to(trc, out),
                frames: report.frames,
                decision: report.selection,
                device: report.device.map(|d| d.name),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::metrics::{MarkerLimit, Violation};

    fn decision(total: f64, per: &[(&str, f64)], violations: Vec<Violation>, worst: Vec<usize>) -> Decision {
        let total_ok = total <= 0.015;
        Decision {
            passed: violations.is_empty() && total_ok,
            total_rmse: total,
            total_limit: 0.015,
            total_ok,
            per_marker: per.iter().map(|(n, r)| (n.to_string(), *r)).collect(),
            violations,
            worst_frames: worst,
        }
    }

    fn violation(marker: &str, rmse: f64, limit: f64, frames: Vec<usize>) -> Violation {
        Violation {
            marker: marker.into(),
            rmse,
            limit,
            frames,
        }
    }

    /// Three trials: one kept, one rejected on two markers and the total,
    /// one without the FLE markers; columns in the criteria's order, sorted
    /// within a pattern, an unlimited marker left out.
    fn three_trials() -> Selection {
        let row = |trial: &str, frames: usize, decision: Decision| TrialRow {
            trial: PathBuf::from(trial),
            frames,
            decision,
            device: None,
        };
        Selection {
            criteria: SelectionCriteria {
                limits: vec![
                    MarkerLimit {
                        pattern: "C7".into(),
                        limit: 0.02,
                    },
                    MarkerLimit {
                        pattern: "FLE".into(),
                        limit: 0.03,
                    },
                ],
                total_limit: 0.015,
            },
            trials: vec![
                row(
                    "stage1/walk_ok.trc",
                    4,
                    decision(
                        0.0051234,
                        &[("C7", 0.0042), ("R_FLE", 0.011), ("L_FLE", 0.0123456), ("HEAD", 0.03)],
                        vec![],
                        vec![],
                    ),
                ),
                row(
                    "stage1/skate_bad.trc",
                    10,
                    decision(
                        0.0213,
                        &[("C7", 0.0251), ("L_FLE", 0.0311), ("R_FLE", 0.009)],
                        vec![
                            violation("C7", 0.0251, 0.02, vec![1, 2, 3, 7]),
                            violation("L_FLE", 0.0311, 0.03, vec![0]),
                        ],
                        vec![2, 3, 4, 9],
                    ),
                ),
                row(
                    "input/T03.trc",
                    6,
                    decision(0.004, &[("C7", 0.001), ("HEAD", 0.002)], vec![], vec![]),
                ),
            ],
        }
    }

    const NOTE: &str = "[1] skate_bad (trial 2): C7 RMSE 2.51 cm > 2.0 cm (over the limit in 4 of 10 \
        frames, frames 1–3, 7); L_FLE RMSE 3.11 cm > 3.0 cm (over the limit in 1 of 10 frames, frames 0); \
        total RMSE 2.13 cm > 1.5 cm, frames 2–4, 9";

    #[test]
    fn the_table_is_the_methods_table_2_cell_for_cell() {
        let sel = three_trials();
        assert_eq!(sel.kept(), 2);
        let tsv = "trial\tselection\ttotal RMSE\tC7\tL_FLE\tR_FLE\n\
                   (limit, cm)\t\t1.5\t2.0\t3.0\t3.0\n\
                   walk_ok\tyes\t0.512\t0.420\t1.235\t1.100\n\
                   skate_bad\tno [1]\t2.130\t2.510\t3.110\t0.900\n\
                   T03\tyes\t0.400\t0.100\t-\t-\n\
                   kept 2 of 3 trials\n";
        assert_eq!(sel.table(), format!("{tsv}{NOTE}\n"));
        let md = "| trial | selection | total RMSE | C7 | L_FLE | R_FLE |\n\
                  |---|---|---|---|---|---|\n\
                  | (limit, cm) |  | 1.5 | 2.0 | 3.0 | 3.0 |\n\
                  | walk_ok | yes | 0.512 | 0.420 | 1.235 | 1.100 |\n\
                  | skate_bad | no [1] | 2.130 | 2.510 | 3.110 | 0.900 |\n\
                  | T03 | yes | 0.400 | 0.100 | - | - |\n\
                  \nKept 2 of 3 trials.\n";
        assert_eq!(sel.markdown(), format!("{md}\n{NOTE}\n"));
        let csv = "trial,selection,total RMSE,C7,L_FLE,R_FLE\n\
                   \"(limit, cm)\",,1.5,2.0,3.0,3.0\n\
                   walk_ok,yes,0.512,0.420,1.235,1.100\n\
                   skate_bad,no [1],2.130,2.510,3.110,0.900\n\
                   T03,yes,0.400,0.100,-,-\n";
        assert_eq!(sel.csv(), csv);
    }

    #[test]
    fn frame_lists_are_runs_and_long_ones_are_cut_after_eight() {
        assert_eq!(frame_ranges(&[]), "");
        assert_eq!(frame_ranges(&[5]), ", frames 5");
        assert_eq!(frame_ranges(&[0, 1, 2, 4, 6, 7]), ", frames 0–2, 4, 6–7");
        let spread: Vec<usize> = (0..11).map(|i| 2 * i).collect();
        assert_eq!(
            frame_ranges(&spread),
            ", frames 0, 2, 4, 6, 8, 10, 12, 14, … (3 more runs)"
        );
        let nine: Vec<usize> = (0..9).map(|i| 3 * i).collect();
        assert_eq!(
            frame_ranges(&nine),
            ", frames 0, 3, 6, 9, 12, 15, 18, 21, … (1 more runs)"
        );
        let eight: Vec<usize> = (0..8).map(|i| 3 * i).collect();
        assert_eq!(frame_ranges(&eight), ", frames 0, 3, 6, 9, 12, 15, 18, 21");
    }

    /// Limits must be positive: zero, negative or an empty pattern is refused
    /// with the file named; omitted fields keep the method's defaults.
    #[test]
    fn criteria_files_are_checked() {
        let dir = std::env::temp_dir().join(format!("odah-criteria-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("limits.json");
        let read = |text: &str| {
            std::fs::write(&p, text).unwrap();
            read_criteria(&p)
        };
        let c = read(r#"{"limits": [{"pattern": "C7", "limit": 0.025}]}"#).unwrap();
        assert_eq!(c.limits.len(), 1);
        assert_eq!(c.total_limit, SelectionCriteria::default().total_limit);
        assert_eq!(
            read(r#"{"total_limit": 0.01}"#).unwrap().limits,
            SelectionCriteria::default().limits
        );
        for bad in [
            r#"{"total_limit": 0}"#,
            r#"{"total_limit": -0.01}"#,
            r#"{"limits": [{"pattern": "C7", "limit": 0}]}"#,
            r#"{"limits": [{"pattern": "C7", "limit": 0.02}, {"pattern": "FLE", "limit": -1}]}"#,
            r#"{"limits": [{"pattern": "", "limit": 0.02}]}"#,
        ] {
            let e = read(bad).expect_err(bad).to_string();
            assert!(e.contains("limits.json") && e.contains("positive"), "{bad}: {e}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn reports_are_written_in_the_format_their_name_says() {
        let dir = std::env::temp_dir().join(format!("odah-select-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let sel = three_trials();
        for (ext, want) in [("md", sel.markdown()), ("csv", sel.csv())] {
            let p = dir.join(format!("r.{ext}"));
            sel.write_report(&p).unwrap();
            assert_eq!(std::fs::read_to_string(&p).unwrap(), want);
        }
        let p = dir.join("r.json");
        sel.write_report(&p).unwrap();
        let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        assert_eq!(
            j["trials"][1]["decision"]["violations"][0]["frames"],
            serde_json::json!([1, 2, 3, 7])
        );
        write_outputs(&sel, &dir).unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("selection.tsv")).unwrap(), sel.table());
        let j: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("selection.json")).unwrap()).unwrap();
        assert_eq!(j["trials"][2]["trial"], "input/T03.trc");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
