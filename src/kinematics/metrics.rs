//! The method's accuracy metrics of an IK solution and its trial selection.
//!
//! Eq. 1 (per marker j): `RMSE_j = ⅓ Σ_{k∈x,y,z} √( (1/f) Σ_i (P̂_ijk − P_ijk)² )`
//! — the mean over the axes of the per-axis RMS over frames, *not* the 3D
//! RMS distance. Eq. 2: total RMSE = mean of `RMSE_j` over the markers.
//! Frames where a marker has no data are left out of that marker's sums
//! (f counts the frames with data), the way IK dropped them.
//!
//! Selection: a trial passes when every marker with a limit is within it and
//! the total RMSE is within its limit. The defaults are the method's (2 cm
//! for C7, SAE, FAL, FM2, FM5; 3 cm for ICT, TROC, FLE, TTC), matched by
//! name token so `L_FLE`, `R.FLE`, `RFLE` all get the FLE limit.

use serde::{Deserialize, Serialize};

/// Eq. 1 for every marker. `residuals[frame][marker]` is model − experimental
/// (m), NaN where missing. A marker with no data in any frame gets NaN.
pub fn marker_rmse(residuals: &[Vec<[f64; 3]>]) -> Vec<f64> {
    let nm = residuals.first().map_or(0, |r| r.len());
    (0..nm)
        .map(|m| {
            let mut s = [0.0; 3];
            let mut n = 0usize;
            for fr in residuals {
                let r = fr[m];
                if r.iter().all(|v| v.is_finite()) {
                    for k in 0..3 {
                        s[k] += r[k] * r[k];
                    }
                    n += 1;
                }
            }
            if n == 0 {
                f64::NAN
            } else {
                s.iter().map(|v| (v / n as f64).sqrt()).sum::<f64>() / 3.0
            }
        })
        .collect()
}

/// Eq. 2: the mean of the per-marker RMSEs (markers without data left out;
/// NaN when none has data).
pub fn total_rmse(per_marker: &[f64]) -> f64 {
    // NaN is a marker without data; an infinite RMSE (a residual whose square
    // overflows) is an enormous error and must fail the trial, not vanish.
    let v: Vec<f64> = per_marker.iter().copied().filter(|v| !v.is_nan()).collect();
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Largest marker distance per frame and which marker (None: no data).
pub fn max_error_per_frame(residuals: &[Vec<[f64; 3]>]) -> Vec<(f64, Option<usize>)> {
    residuals
        .iter()
        .map(|fr| {
            let mut best = (f64::NAN, None);
            for (m, r) in fr.iter().enumerate() {
                let d = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                if d.is_finite() && (best.1.is_none() || d > best.0) {
                    best = (d, Some(m));
                }
            }
            best
        })
        .collect()
}

/// A per-marker limit: applies to every marker whose name contains the
/// pattern as a token (see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerLimit {
    /// Anatomical name, e.g. `FLE`.
    pub pattern: String,
    /// Limit on eq. 1 (m).
    pub limit: f64,
}

/// Whether marker `name` is covered by `pattern`: a token of the name
/// (split at anything not alphanumeric) equals it, or the name is the
/// pattern with a one-letter side prefix (`LFLE`, `RFLE`). Case-insensitive.
pub fn name_matches(name: &str, pattern: &str) -> bool {
    let n = name.to_ascii_uppercase();
    let p = pattern.to_ascii_uppercase();
    if p.is_empty() {
        return false;
    }
    if n.split(|c: char| !c.is_ascii_alphanumeric()).any(|t| t == p) {
        return true;
    }
    n.len() == p.len() + 1 && n.ends_with(&p) && (n.starts_with('L') || n.starts_with('R'))
}

/// Selection thresholds (JSON: `{"limits": [{"pattern": "C7", "limit": 0.02}, ...],
/// "total_limit": 0.015}`; omitted fields keep the method's defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectionCriteria {
    /// Per-marker limits; the first matching pattern applies.
    pub limits: Vec<MarkerLimit>,
    /// Limit on eq. 2 (m).
    pub total_limit: f64,
}

impl Default for SelectionCriteria {
    /// The method's limits; the total limit is 1.5 cm, the bound the method
    /// reports for its selected trials.
    fn default() -> Self {
        let mk = |p: &str, l: f64| MarkerLimit {
            pattern: p.into(),
            limit: l,
        };
        SelectionCriteria {
            limits: vec![
                mk("C7", 0.02),
                mk("SAE", 0.02),
                mk("FAL", 0.02),
                mk("FM2", 0.02),
                mk("FM5", 0.02),
                mk("ICT", 0.03),
                mk("TROC", 0.03),
                mk("FLE", 0.03),
                mk("TTC", 0.03),
            ],
            total_limit: 0.015,
        }
    }
}

impl SelectionCriteria {
    /// The limit for a marker, if any pattern covers it.
    pub fn limit_for(&self, name: &str) -> Option<f64> {
        self.limits
            .iter()
            .find(|l| name_matches(name, &l.pattern))
            .map(|l| l.limit)
    }
}

/// A marker over its limit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Violation {
    /// Marker name.
    pub marker: String,
    /// Its eq. 1 RMSE (m).
    pub rmse: f64,
    /// Its limit (m).
    pub limit: f64,
    /// Frames (indices into the solution) where its distance exceeds the limit.
    pub frames: Vec<usize>,
}

/// The verdict on one trial, with the method's Table 2 row.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Decision {
    /// Whether the trial is selected.
    pub passed: bool,
    /// Eq. 2 (m).
    pub total_rmse: f64,
    /// Its limit (m).
    pub total_limit: f64,
    /// Whether eq. 2 is within its limit.
    pub total_ok: bool,
    /// (marker, eq. 1 RMSE in m) for every marker.
    pub per_marker: Vec<(String, f64)>,
    /// Markers over their limits.
    pub violations: Vec<Violation>,
    /// For a rejection on total RMSE: frames whose largest marker distance
    /// exceeds three times the total limit, to find the bad part of the trial.
    pub worst_frames: Vec<usize>,
}

/// Applies the criteria. `names[m]` labels `residuals[frame][m]`.
pub fn select(names: &[String], residuals: &[Vec<[f64; 3]>], c: &SelectionCriteria) -> Decision {
    let per = marker_rmse(residuals);
    let total = total_rmse(&per);
    let mut violations = Vec::new();
    for (m, name) in names.iter().enumerate() {
        let Some(limit) = c.limit_for(name) else { continue };
        let r = per.get(m).copied().unwrap_or(f64::NAN);
        // A limited marker without any data cannot be shown to be within limits.
        if r.is_nan() || r > limit {
            let frames = residuals
                .iter()
                .enumerate()
                .filter(|(_, fr)| {
                    let e = fr[m];
                    (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt() > limit
                })
                .map(|(i, _)| i)
                .collect();
            violations.push(Violation {
                marker: name.clone(),
                rmse: r,
                limit,
                frames,
            });
        }
    }
    let total_ok = total <= c.total_limit;
    let worst_frames = if total_ok {
        vec![]
    } else {
        // The frames where the largest error exceeds three times the total
        // limit: the frames that pushed the mean over.
        max_error_per_frame(residuals)
            .iter()
            .enumerate()
            .filter(|(_, (d, _))| *d > 3.0 * c.total_limit)
            .map(|(i, _)| i)
            .collect()
    };
    Decision {
        passed: violations.is_empty() && total_ok,
        total_rmse: total,
        total_limit: c.total_limit,
        total_ok,
        per_marker: names.iter().cloned().zip(per).collect(),
        violations,
        worst_frames,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A residual of 1e300 m (a wild marker coordinate) overflows its square:
    /// the trial fails on the total even when that marker has no own limit,
    /// while a marker without data is still left out.
    #[test]
    fn an_overflowing_residual_fails_the_trial() {
        let names: Vec<String> = ["C7", "HEAD", "NODATA"].map(String::from).to_vec();
        let ok = [0.001, 0.0, 0.0];
        let frames = |wild: f64| -> Vec<Vec<[f64; 3]>> {
            (0..10)
                .map(|f| vec![ok, [if f == 4 { wild } else { 0.002 }, 0.0, 0.0], [f64::NAN; 3]])
                .collect()
        };
        let c = SelectionCriteria::default();
        let good = select(&names, &frames(0.002), &c);
        assert!(good.passed && good.total_rmse.is_finite(), "{good:?}");
        let bad = select(&names, &frames(1e300), &c);
        assert!(!bad.passed && bad.total_rmse.is_infinite(), "{bad:?}");
    }

    #[test]
    fn eq1_is_mean_of_axis_rms_not_3d_rms() {
        // Marker 0: x error 3 in one frame, −3 in the other → x RMS 3, y, z 0 → 1.
        // The 3D RMS distance would be 3.
        let r = vec![
            vec![[3.0, 0.0, 0.0], [1.0, 2.0, 2.0]],
            vec![[-3.0, 0.0, 0.0], [1.0, 2.0, 2.0]],
        ];
        let per = marker_rmse(&r);
        assert!((per[0] - 1.0).abs() < 1e-15);
        assert!((per[1] - 5.0 / 3.0).abs() < 1e-15);
        assert!((total_rmse(&per) - (1.0 + 5.0 / 3.0) / 2.0).abs() < 1e-15);
    }

    #[test]
    fn missing_frames_are_left_out_per_marker() {
        let n = f64::NAN;
        let r = vec![vec![[0.3, 0.3, 0.3], [n, n, n]], vec![[0.3, 0.3, 0.3], [n; 3]]];
        let per = marker_rmse(&r);
        assert!((per[0] - 0.3).abs() < 1e-15);
        assert!(per[1].is_nan());
        assert!((total_rmse(&per) - 0.3).abs() < 1e-15);
        let mx = max_error_per_frame(&r);
        assert_eq!(mx[0].1, Some(0));
        assert!((mx[0].0 - (0.27f64).sqrt()).abs() < 1e-15);
    }

    /// The largest distance of a frame and its marker, whatever the order:
    /// a marker without data (first or not) is skipped, ties go to the first,
    /// and a frame without data has none.
    #[test]
    fn the_frame_maximum_is_the_largest_finite_distance() {
        let n = f64::NAN;
        let r = vec![
            vec![[n; 3], [1.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, 2.0]],
            vec![[0.0, 3.0, 0.0], [1.0, 0.0, 0.0], [n; 3]],
            vec![[2.0, 0.0, 0.0], [0.0, 2.0, 0.0]],
            vec![[n; 3], [n; 3]],
        ];
        let mx = max_error_per_frame(&r);
        assert_eq!((mx[0].0, mx[0].1), (3.0, Some(2)), "{mx:?}");
        assert_eq!((mx[1].0, mx[1].1), (3.0, Some(0)), "{mx:?}");
        assert_eq!((mx[2].0, mx[2].1), (2.0, Some(0)), "ties keep the first: {mx:?}");
        assert!(mx[3].0.is_nan() && mx[3].1.is_none(), "{mx:?}");
    }

    /// "Within limits" includes the limit: a marker whose eq. 1 equals its
    /// limit is kept, the next float above fails.
    #[test]
    fn a_marker_exactly_at_its_limit_is_within_it() {
        let names: Vec<String> = vec!["C7".into()];
        let r: Vec<Vec<[f64; 3]>> = (0..5).map(|f| vec![[0.004 + 0.001 * f as f64, 0.002, 0.003]]).collect();
        let at = marker_rmse(&r)[0];
        let c = |limit: f64| SelectionCriteria {
            limits: vec![MarkerLimit {
                pattern: "C7".into(),
                limit,
            }],
            total_limit: 1.0,
        };
        assert!(select(&names, &r, &c(at)).passed, "at the limit {at}");
        let below = f64::from_bits(at.to_bits() - 1);
        let d = select(&names, &r, &c(below));
        assert!(!d.passed && d.violations.len() == 1, "{d:?}");
        let total = SelectionCriteria {
            limits: vec![],
            total_limit: total_rmse(&[at]),
        };
        assert!(select(&names, &r, &total).total_ok, "a total at its limit is within it");
    }

    /// A violation names the frames whose 3D marker distance exceeds the
    /// limit: not those at it, not those where only the axes sum past it.
    #[test]
    fn a_violation_names_the_frames_beyond_the_limit_in_3d() {
        let names: Vec<String> = vec!["L_FLE".into()];
        let r = vec![
            vec![[0.02, 0.02, 0.02]],    // 34.6 mm
            vec![[0.03, 0.0, 0.0]],      // at the limit
            vec![[0.001, 0.001, 0.001]], // 1.7 mm
            vec![[0.0, 0.025, 0.025]],   // 35.4 mm
            vec![[0.1, 0.1, 0.1]],       // 173 mm
        ];
        let d = select(&names, &r, &SelectionCriteria::default());
        assert_eq!(d.violations.len(), 1, "{d:?}");
        assert_eq!(d.violations[0].limit, 0.03);
        assert_eq!(d.violations[0].frames, vec![0, 3, 4], "{d:?}");
    }

    #[test]
    fn names_match_by_token_and_side_prefix() {
        for n in ["L_FLE", "R.FLE", "FLE_r", "RFLE", "fle"] {
            assert!(name_matches(n, "FLE"), "{n}");
        }
        for n in ["FLEX", "L_FLEX", "XXFLE", "C77"] {
            assert!(!name_matches(n, "FLE") && !name_matches(n, "C7"), "{n}");
        }
        let c = SelectionCriteria::default();
        assert_eq!(c.limit_for("R_TROC"), Some(0.03));
        assert_eq!(c.limit_for("C7"), Some(0.02));
        assert_eq!(c.limit_for("R.Knee"), None);
    }

    /// Every marker of the method's Table 2 has the limit printed under its
    /// name there (2 cm: C7, SAE, FAL, FM5, FM2; 3 cm: ICT, TROC, FLE, TTC),
    /// on both sides.
    #[test]
    fn every_table_2_marker_has_the_methods_limit() {
        let table = [
            ("C7", 0.02),
            ("L_SAE", 0.02),
            ("R_SAE", 0.02),
            ("L_ICT", 0.03),
            ("L_TROC", 0.03),
            ("L_FLE", 0.03),
            ("L_TTC", 0.03),
            ("L_FAL", 0.02),
            ("L_FM5", 0.02),
            ("L_FM2", 0.02),
            ("R_ICT", 0.03),
            ("R_TROC", 0.03),
            ("R_FLE", 0.03),
            ("R_TTC", 0.03),
            ("R_FAL", 0.02),
            ("R_FM5", 0.02),
            ("R_FM2", 0.02),
        ];
        let c = SelectionCriteria::default();
        for (m, l) in table {
            assert_eq!(c.limit_for(m), Some(l), "{m}");
        }
        assert_eq!(c.total_limit, 0.015);
    }

    /// A trial rejected on eq. 2 names the frames whose largest marker
    /// distance exceeds three times the total limit: 2.5× is not one, 3.5×
    /// and 4.5× are.
    #[test]
    fn worst_frames_are_those_beyond_three_times_the_total_limit() {
        let names: Vec<String> = vec!["Other".into()];
        let c = SelectionCriteria {
            total_limit: 0.01,
            ..Default::default()
        };
        let r: Vec<Vec<[f64; 3]>> = [0.0, 0.025, 0.035, 0.0, 0.045]
            .iter()
            .map(|&d| vec![[d / 3f64.sqrt(); 3]])
            .collect();
        let d = select(&names, &r, &c);
        assert!(!d.total_ok && d.violations.is_empty());
        assert_eq!(d.worst_frames, vec![2, 4]);
        // A frame exactly at three times the limit is not beyond it.
        let at = 3.0 * c.total_limit;
        let mut r = r;
        r.push(vec![[at, 0.0, 0.0]]);
        assert_eq!(select(&names, &r, &c).worst_frames, vec![2, 4]);
    }

    #[test]
    fn selection_names_the_offending_marker_and_frames() {
        let names: Vec<String> = ["C7", "R_FLE", "Other"].iter().map(|s| s.to_string()).collect();
        // C7: 1 cm on x in every frame → eq.1 = 1/3 cm; fine. R_FLE: 12 cm on
        // every axis in frame 1 only → per-axis RMS 12/√2 cm → over 3 cm.
        let mut r = vec![vec![[0.01, 0.0, 0.0], [0.0; 3], [0.0; 3]]; 2];
        r[1][1] = [0.12, 0.12, 0.12];
        let c = SelectionCriteria {
            total_limit: 1.0,
            ..Default::default()
        };
        let d = select(&names, &r, &c);
        assert!(!d.passed && d.total_ok);
        assert_eq!(d.violations.len(), 1);
        assert_eq!(d.violations[0].marker, "R_FLE");
        assert_eq!(d.violations[0].frames, vec![1]);
        // Within limits when the spike is gone; total limit then decides.
        r[1][1] = [0.0; 3];
        assert!(select(&names, &r, &c).passed);
        let strict = SelectionCriteria {
            total_limit: 0.0001,
            ..Default::default()
        };
        let d = select(&names, &r, &strict);
        assert!(!d.passed && !d.total_ok && d.violations.is_empty());
    }
}
