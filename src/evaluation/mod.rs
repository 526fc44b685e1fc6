//! Stage 4: joint-angle predictions scored against the ground truth with the
//! method's eq. 5, MAE = (1/f) Σₜ |θ̂ₜ − θₜ|, per coordinate, and grouped by
//! camera set-up and arm condition the way its Tables 5 (lower body) and 6
//! (upper body) are.
//!
//! Frames are matched by time (a prediction frame counts when a truth frame
//! lies within a quarter of the truth's frame interval), so a predictor that
//! saw only part of a trial — a rig's visible span — is scored on the frames
//! it predicted. Only rotational coordinates are scored, in degrees, with the
//! difference wrapped to ±180° so a yaw that crosses ±180° is not a 360° error;
//! translations (`*_tx`, `*_ty`, `*_tz`), coupled coordinates (`*_beta`,
//! which follow the knee) and locked ones (constant and equal in both files)
//! are left out.

pub mod baseline;

use crate::formats::atomic_write;
use crate::formats::mot::{read_mot, Storage};
use crate::{Error, Result};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

/// One predicted motion and the truth it is scored against.
#[derive(Debug, Clone)]
pub struct EvalItem {
    /// Predicted coordinates (.mot).
    pub pred: PathBuf,
    /// Ground-truth coordinates (.mot).
    pub truth: PathBuf,
    /// Camera set-up, when known (a `setupN` path component).
    pub setup: Option<u8>,
    /// What else tells predictions apart (a noise level, a method), `""` if nothing.
    pub variant: String,
    /// Subject (the truth's folder name).
    pub subject: String,
    /// Trial name.
    pub trial: String,
}

/// Eq. 5 sums for one group of frames.
#[derive(Debug, Clone, Default, Serialize)]
pub struct AbsSum {
    /// Σ |θ̂ − θ| (degrees).
    pub sum_deg: f64,
    /// Frames counted.
    pub frames: usize,
}

impl AbsSum {
    /// The MAE (degrees); NaN when nothing was counted.
    pub fn mae(&self) -> f64 {
        self.sum_deg / self.frames as f64
    }
}

/// One trial's scores.
#[derive(Debug, Clone, Serialize)]
pub struct TrialScore {
    /// Subject.
    pub subject: String,
    /// Trial.
    pub trial: String,
    /// Set-up, if known.
    pub setup: Option<u8>,
    /// Variant.
    pub variant: String,
    /// The method's arm condition (from the trial name).
    pub condition: String,
    /// Frames scored.
    pub frames: usize,
    /// Per coordinate (the report's column order).
    pub per_coordinate: Vec<AbsSum>,
}

/// All scores of one evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// Scored coordinates, lower body first.
    pub coordinates: Vec<String>,
    /// Which of them belong to the upper-body table (Table 6).
    pub upper_body: Vec<bool>,
    /// One row per trial.
    pub trials: Vec<TrialScore>,
}

/// Whether a coordinate is scored (rotational and independent).
pub fn scored(name: &str) -> bool {
    !(name.ends_with("_tx") || name.ends_with("_ty") || name.ends_with("_tz") || name.ends_with("_beta"))
}

/// Whether a coordinate goes into the upper-body table.
pub fn is_upper_body(name: &str) -> bool {
    [
        "lumbar", "arm_", "elbow", "pro_sup", "wrist", "shoulder", "neck", "thorax",
    ]
    .iter()
    .any(|p| name.starts_with(p))
}

fn degrees_factor(st: &Storage, path: &Path) -> Result<f64> {
    match st.in_degrees() {
        Some(true) => Ok(1.0),
        Some(false) => Ok(180.0 / std::f64::consts::PI),
        None => Err(Error::format(
            path,
            "header has no inDegrees=yes/no; cannot tell the angle unit",
        )),
    }
}

/// Scores one item: per coordinate Σ|Δ| over the matched frames.
fn score(item: &EvalItem, coordinates: &mut Vec<String>) -> Result<TrialScore> {
    let p = read_mot(&item.pred)?;
    let t = read_mot(&item.truth)?;
    let (fp, ft) = (degrees_factor(&p, &item.pred)?, degrees_factor(&t, &item.truth)?);
    let tcol = t
        .column("time")
        .ok_or_else(|| Error::format(&item.truth, "no 'time' column"))?;
    let pcol = p
        .column("time")
        .ok_or_else(|| Error::format(&item.pred, "no 'time' column"))?;
    let ttimes: Vec<f64> = (0..t.num_rows()).map(|r| t.row(r)[tcol]).collect();
    if ttimes.is_empty() {
        return Err(Error::format(&item.truth, "has no rows: nothing to score against"));
    }
    let dt = ttimes.windows(2).map(|w| w[1] - w[0]).fold(f64::INFINITY, f64::min);
    let tol = if dt.is_finite() { dt / 4.0 } else { 1e-6 };
    // The coordinates both files have, in the truth's order.
    let mut pairs = Vec::new();
    for (ti, name) in t.labels.iter().enumerate() {
        if name == "time" || !scored(name) {
            continue;
        }
        if let Some(pi) = p.column(name) {
            let k = match coordinates.iter().position(|c| c == name) {
                Some(k) => k,
                None => {
                    coordinates.push(name.clone());
                    coordinates.len() - 1
                }
            };
            pairs.push((k, pi, ti));
        }
    }
    if pairs.is_empty() {
        return Err(Error::format(
            &item.pred,
            format!("shares no rotational coordinate with {}", item.truth.display()),
        ));
    }
    let mut per = vec![AbsSum::default(); coordinates.len()];
    // Range of each pair's truth and prediction, to leave out coordinates
    // that are locked (constant and equal in both): scoring them would only
    // pull the means toward zero.
    let mut range = vec![[f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY]; pairs.len()];
    let mut frames = 0;
    for r in 0..p.num_rows() {
        let row = p.row(r);
        let time = row[pcol];
        // The last truth frame at or before time + tol: truth frames are at
        // least 4·tol apart, so no other can be within tol. A search, not a
        // walk, so the prediction's rows may come in any order.
        let last = ttimes.partition_point(|&tt| tt <= time + tol);
        let Some(tj) = last.checked_sub(1).filter(|&k| (ttimes[k] - time).abs() <= tol) else {
            continue;
        };
        let trow = t.row(tj);
        frames += 1;
        for (n, &(k, pi, ti)) in pairs.iter().enumerate() {
            let (a, b) = (row[pi] * fp, trow[ti] * ft);
            // A NaN would vanish from the sums' ranges and leave the
            // coordinate looking locked, i.e. unscored with a perfect mean.
            for (v, file, row) in [(a, &item.pred, r), (b, &item.truth, tj)] {
                if !v.is_finite() {
                    let name = &t.labels[ti];
                    let msg = format!("data row {}: '{name}' is {v}; expected a finite angle", row + 1);
                    return Err(Error::format(file, msg));
                }
            }
            let r = &mut range[n];
            *r = [r[0].min(a), r[1].max(a), r[2].min(b), r[3].max(b)];
            let d = a - b;
            let d = (d + 180.0).rem_euclid(360.0) - 180.0;
            per[k].sum_deg += d.abs();
            per[k].frames += 1;
        }
    }
    for (n, &(k, _, _)) in pairs.iter().enumerate() {
        let r = range[n];
        let locked = r[1] - r[0] < 1e-9 && r[3] - r[2] < 1e-9 && (r[0] - r[2]).abs() < 1e-9;
        if locked {
            per[k] = AbsSum::default();
        }
    }
    if frames == 0 {
        return Err(Error::format(
            &item.pred,
            format!("no frame's time matches a frame of {}", item.truth.display()),
        ));
    }
    Ok(TrialScore {
        subject: item.subject.clone(),
        trial: item.trial.clone(),
        setup: item.setup,
        variant: item.variant.clone(),
        condition: crate::render::labels::arm_condition(&item.trial).to_string(),
        frames,
        per_coordinate: per,
    })
}

/// Scores every item.
pub fn evaluate(items: &[EvalItem]) -> Result<EvalReport> {
    if items.is_empty() {
        return Err(Error::Invalid(
            "nothing to evaluate: no predicted motion matched a truth".into(),
        ));
    }
    let mut coordinates = Vec::new();
    let mut trials = Vec::with_capacity(items.len());
    for it in items {
        trials.push(score(it, &mut coordinates)?);
    }
    // Lower body first, then upper, each in first-seen order (Tables 5 and 6).
    let mut order: Vec<usize> = (0..coordinates.len()).collect();
    order.sort_by_key(|&k| is_upper_body(&coordinates[k]));
    for t in &mut trials {
        t.per_coordinate.resize(coordinates.len(), AbsSum::default());
        t.per_coordinate = order.iter().map(|&k| t.per_coordinate[k].clone()).collect();
    }
    let coordinates: Vec<String> = order.iter().map(|&k| coordinates[k].clone()).collect();
    Ok(EvalReport {
        upper_body: coordinates.iter().map(|c| is_upper_body(c)).collect(),
        coordinates,
        trials,
    })
}

/// One (variant, set-up, condition) group: per coordinate sums over all its frames.
#[derive(Debug, Clone, Serialize)]
pub struct GroupScore {
    /// Variant.
    pub variant: String,
    /// Set-up.
    pub setup: Option<u8>,
    /// Arm condition, or `"all"`.
    pub condition: String,
    /// Trials in the group.
    pub trials: usize,
    /// Per coordinate.
    pub per_coordinate: Vec<AbsSum>,
}

impl GroupScore {
    /// The mean of the per-coordinate MAEs over `cols` (degrees).
    pub fn mean_over(&self, cols: impl Iterator<Item = usize>) -> f64 {
        let v: Vec<f64> = cols
            .map(|k| self.per_coordinate[k].mae())
            .filter(|x| x.is_finite())
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    }
}

const CONDITIONS: [&str; 4] = ["no arm movement", "one arm movement", "both-arm movement", "other"];

impl EvalReport {
    /// Groups by variant, set-up and condition (the frame-weighted MAE over
    /// the group's trials), plus an `"all"` row per variant and set-up.
    pub fn groups(&self) -> Vec<GroupScore> {
        let mut keys: Vec<(String, Option<u8>)> = Vec::new();
        for t in &self.trials {
            if !keys.contains(&(t.variant.clone(), t.setup)) {
                keys.push((t.variant.clone(), t.setup));
            }
        }
        keys.sort();
        let mut out = Vec::new();
        for (v, s) in keys {
            for cond in CONDITIONS.iter().copied().chain(["all"]) {
                let members: Vec<&TrialScore> = self
                    .trials
                    .iter()
                    .filter(|t| t.variant == v && t.setup == s && (cond == "all" || t.condition == cond))
                    .collect();
                if members.is_empty() {
                    continue;
                }
                let mut per = vec![AbsSum::default(); self.coordinates.len()];
                for m in &members {
                    for (a, b) in per.iter_mut().zip(&m.per_coordinate) {
                        a.sum_deg += b.sum_deg;
                        a.frames += b.frames;
                    }
                }
                out.push(GroupScore {
                    variant: v.clone(),
                    setup: s,
                    condition: cond.to_string(),
                    trials: members.len(),
                    per_coordinate: per,
                });
            }
        }
        out
    }

    /// Writes `mae_trials.csv`, `mae_groups.csv`, `mae.json` and `mae.md` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let groups = self.groups();
        let setup = |s: Option<u8>| s.map(|s| s.to_string()).unwrap_or_default();
        atomic_write(&dir.join("mae_trials.csv"), |w| {
            write!(w, "variant,setup,subject,trial,condition,frames")?;
            for c in &self.coordinates {
                write!(w, ",{c}")?;
            }
            writeln!(w)?;
            for t in &self.trials {
                write!(
                    w,
                    "{},{},{},{},{},{}",
                    t.variant,
                    setup(t.setup),
                    t.subject,
                    t.trial,
                    t.condition,
                    t.frames
                )?;
                for a in &t.per_coordinate {
                    write!(w, ",{}", cell(a.mae(), 3, ""))?;
                }
                writeln!(w)?;
            }
            Ok(())
        })?;
        atomic_write(&dir.join("mae_groups.csv"), |w| {
            write!(w, "variant,setup,condition,trials")?;
            for c in &self.coordinates {
                write!(w, ",{c}")?;
            }
            writeln!(w, ",mean")?;
            for g in &groups {
                write!(w, "{},{},{},{}", g.variant, setup(g.setup), g.condition, g.trials)?;
                for a in &g.per_coordinate {
                    write!(w, ",{}", cell(a.mae(), 3, ""))?;
                }
                writeln!(w, ",{}", cell(g.mean_over(0..self.coordinates.len()), 3, ""))?;
            }
            Ok(())
        })?;
        let json = serde_json::to_vec_pretty(&serde_json::json!({
            "metric": "eq. 5: mean absolute error per coordinate, degrees",
            "coordinates": self.coordinates,
            "trials": self.trials.iter().map(|t| serde_json::json!({
                "variant": t.variant, "setup": t.setup, "subject": t.subject, "trial": t.trial,
                "condition": t.condition, "frames": t.frames,
                "mae_deg": t.per_coordinate.iter().map(|a| round3(a.mae())).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
            "groups": groups.iter().map(|g| serde_json::json!({
                "variant": g.variant, "setup": g.setup, "condition": g.condition, "trials": g.trials,
                "mae_deg": g.per_coordinate.iter().map(|a| round3(a.mae())).collect::<Vec<_>>(),
                "mean_deg": round3(g.mean_over(0..self.coordinates.len())),
            })).collect::<Vec<_>>(),
        }))
        .map_err(|e| Error::Invalid(e.to_string()))?;
        atomic_write(&dir.join("mae.json"), |w| w.write_all(&json))?;
        let md = self.markdown();
        atomic_write(&dir.join("mae.md"), |w| w.write_all(md.as_bytes()))
    }

    /// The Markdown tables: a summary (mean MAE per set-up and variant), then
    /// Tables 5 and 6 per variant.
    pub fn markdown(&self) -> String {
        use std::fmt::Write as _;
        let groups = self.groups();
        let name = |s: Option<u8>| match s {
            Some(s @ 1..=4) => format!("{s}: {}", crate::render::camera_setups::SETUP_NAMES[s as usize - 1]),
            Some(s) => format!("{s}"),
            None => "-".into(),
        };
        let lower: Vec<usize> = (0..self.coordinates.len()).filter(|&k| !self.upper_body[k]).collect();
        let upper: Vec<usize> = (0..self.coordinates.len()).filter(|&k| self.upper_body[k]).collect();
        let mut md = String::new();
        let mut variants: Vec<&str> = groups.iter().map(|g| g.variant.as_str()).collect();
        variants.dedup();
        let _ = writeln!(md, "Mean absolute error of the joint angles (eq. 5), degrees.\n");
        let heads: Vec<&str> = variants.iter().map(|v| if v.is_empty() { "MAE" } else { v }).collect();
        let _ = writeln!(md, "| set-up | {} |", heads.join(" | "));
        let _ = writeln!(md, "|---|{}", "---|".repeat(variants.len()));
        let mut setups: Vec<Option<u8>> = groups.iter().map(|g| g.setup).collect();
        setups.sort();
        setups.dedup();
        for s in &setups {
            let _ = write!(md, "| {} |", name(*s));
            for v in &variants {
                match groups
                    .iter()
                    .find(|g| g.variant == *v && g.setup == *s && g.condition == "all")
                {
                    Some(g) => {
                        let _ = write!(md, " {} |", cell(g.mean_over(0..self.coordinates.len()), 2, "-"));
                    }
                    None => md.push_str(" - |"),
                }
            }
            md.push('\n');
        }
        for v in &variants {
            for (title, cols) in [("lower body (Table 5)", &lower), ("upper body (Table 6)", &upper)] {
                if cols.is_empty() {
                    continue;
                }
                let label = if v.is_empty() { String::new() } else { format!(", {v}") };
                let _ = writeln!(md, "\n### MAE, {title}{label}\n");
                let _ = write!(md, "| set-up | condition | trials |");
                for &k in cols.iter() {
                    let _ = write!(md, " {} |", self.coordinates[k]);
                }
                let _ = writeln!(md, " mean |");
                let _ = writeln!(md, "|---|---|---|{}---|", "---|".repeat(cols.len()));
                for g in groups.iter().filter(|g| g.variant == *v) {
                    let _ = write!(md, "| {} | {} | {} |", name(g.setup), g.condition, g.trials);
                    for &k in cols.iter() {
                        let _ = write!(md, " {} |", cell(g.per_coordinate[k].mae(), 2, "-"));
                    }
                    let _ = writeln!(md, " {} |", cell(g.mean_over(cols.iter().copied()), 2, "-"));
                }
            }
        }
        md
    }
}

/// A number for a table, `none` where there is none (a locked coordinate).
fn cell(x: f64, digits: usize, none: &str) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        none.to_string()
    }
}

fn round3(x: f64) -> Option<f64> {
    x.is_finite().then(|| (x * 1e3).round() / 1e3)
}

/// The .mot files under `dir`, sorted. Linked folders are not entered: a
/// link to `.` or to a parent would score the same files again, or never
/// end; a linked file is read like any other.
fn mot_files(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let mut entries: Vec<(PathBuf, std::fs::FileType)> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .map(|e| {
            e.and_then(|e| Ok((e.path(), e.file_type()?)))
                .map_err(|e| Error::io(dir, e))
        })
        .collect::<Result<_>>()?;
    entries.sort_by(|a, b| a.0.cmp(&b.0));
    for (p, kind) in entries {
        if kind.is_dir() {
            mot_files(&p, out)?;
        } else if (kind.is_file() || kind.is_symlink() && p.is_file()) && p.extension().is_some_and(|x| x == "mot") {
            out.push(p);
        }
    }
    Ok(())
}

/// Pairs predictions with truths for `odah eval`. Files pair by name; when
/// several truths share a name (two subjects' `T01.mot`), the one whose
/// folder names appear in the prediction's path wins. A `setupN` folder in
/// the prediction's path gives the set-up; any other folder between the
/// prediction root and the file that is neither the subject nor the set-up
/// (a noise level, say) gives the variant.
pub fn pair(pred: &Path, truth: &Path) -> Result<Vec<EvalItem>> {
    let list = |p: &Path| -> Result<Vec<PathBuf>> {
        if p.is_dir() {
            let mut v = Vec::new();
            mot_files(p, &mut v)?;
            Ok(v)
        } else if p.exists() {
            Ok(vec![p.to_path_buf()])
        } else {
            Err(Error::Invalid(format!("{}: no such file or folder", p.display())))
        }
    };
    let preds = list(pred)?;
    let truths = list(truth)?;
    if truths.is_empty() {
        return Err(Error::Invalid(format!("{}: no .mot files", truth.display())));
    }
    let mut items = Vec::new();
    for p in &preds {
        let rel = if pred.is_dir() {
            p.strip_prefix(pred).unwrap_or(p).to_path_buf()
        } else {
            PathBuf::from(p.file_name().unwrap_or_default())
        };
        let comps: Vec<String> = rel
            .parent()
            .map(|d| {
                d.components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        let fname = p.file_name().unwrap_or_default();
        let candidates: Vec<&PathBuf> = if truth.is_dir() {
            truths.iter().filter(|t| t.file_name() == Some(fname)).collect()
        } else {
            truths.iter().collect()
        };
        let subject_of = |t: &Path| {
            t.parent()
                .and_then(|d| d.file_name())
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        };
        let Some(t) = candidates
            .iter()
            .max_by_key(|t| {
                t.components()
                    .filter(|c| comps.iter().any(|x| x.as_str() == c.as_os_str()))
                    .count()
            })
            .copied()
        else {
            continue;
        };
        let subject = t
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .find(|c| comps.contains(c))
            .unwrap_or_else(|| subject_of(t));
        // A `setupN` folder, else a `-setupN-` in the name (the two-view
        // export's `ik_<trial>-setupN-rigK_radians.mot`).
        let stem = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let setup = comps
            .iter()
            .find_map(|c| c.strip_prefix("setup").and_then(|n| n.parse::<u8>().ok()))
            .or_else(|| {
                stem.split(['_', '-'])
                    .find_map(|w| w.strip_prefix("setup").and_then(|n| n.parse::<u8>().ok()))
            });
        let variant: Vec<&str> = comps
            .iter()
            .filter(|c| **c != subject && !(c.starts_with("setup") && c[5..].parse::<u8>().is_ok()))
            .map(String::as_str)
            .collect();
        items.push(EvalItem {
            pred: p.clone(),
            truth: t.clone(),
            setup,
            variant: variant.join("/"),
            subject,
            trial: p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
        });
    }
    Ok(items)
}

#[cfg(test)]
mod tests;
