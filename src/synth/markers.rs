//! Virtual markers from a motion, with the errors real marker data has.
//!
//! * Soft-tissue artefact: each marker moves against its bone by a
//!   constant offset plus a part that follows the nearest joint's angle,
//!   along directions drawn per skater (the markers go on once per session)
//!   and varied a little per trial ([`SoftTissue`]); skaters differ in how
//!   much their markers move, and no marker of a good trial moves by more
//!   than most of its selection limit (`STA_CAP`). Magnitudes grow from the
//!   skate boot (a few mm) to the thigh and pelvis (2–3 cm), the order the
//!   literature reports (Leardini et al. 2005, Gait Posture 21:212–225:
//!   greatest at the thigh; Peters et al. 2010, Gait Posture 31:1–8) and that
//!   the method's Appendix C shows per marker (1–6 cm).
//! * Noise (white, per coordinate), gaps (runs of missing frames), spikes
//!   (single-frame jumps, e.g. a ghost marker) and markers missing at the
//!   start and end of the capture volume.
//! * Deliberately bad trials, after the method's footnotes to its Table 2:
//!   pelvis and hip markers with very high noise, pelvis markers not tracked
//!   properly (a drifting, swapped label), knee and ankle markers bad in
//!   sections.

use super::model::{MARKERS, STATIC_ONLY};
use super::rng::Rng;
use crate::kinematics::metrics::{marker_rmse, SelectionCriteria};
use crate::skeleton::model::Model;
use crate::skeleton::KinematicProgram;
use crate::Result;
use serde::{Deserialize, Serialize};

/// Which artefacts to add.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArtefactConfig {
    /// Multiplies every soft-tissue amplitude (0 = none); see [`SoftTissue`].
    pub soft_tissue: f64,
    /// Noise standard deviation per coordinate (m).
    pub noise: f64,
    /// Expected number of gaps per trial.
    pub gaps: f64,
    /// Longest gap (frames).
    pub max_gap: usize,
    /// Expected number of spikes per trial.
    pub spikes: f64,
    /// Most frames missing at either end of a trial, per marker.
    pub ragged_ends: usize,
}

impl Default for ArtefactConfig {
    fn default() -> Self {
        ArtefactConfig {
            soft_tissue: 1.0,
            noise: 0.0007,
            gaps: 3.0,
            max_gap: 30,
            spikes: 2.0,
            ragged_ends: 12,
        }
    }
}

impl ArtefactConfig {
    /// Exact markers: no artefact at all.
    pub fn none() -> ArtefactConfig {
        ArtefactConfig {
            soft_tissue: 0.0,
            noise: 0.0,
            gaps: 0.0,
            max_gap: 0,
            spikes: 0.0,
            ragged_ends: 0,
        }
    }
}

/// What makes a trial deliberately bad.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Defect {
    /// Pelvis and hip markers have very high noise throughout the trial.
    PelvisHipNoise,
    /// Pelvis markers are not tracked properly: for part of the trial the
    /// left and right labels are swapped.
    PelvisMislabelled,
    /// Knee and ankle markers are bad in different sections.
    KneeAnkleSections,
}

impl Defect {
    /// All defects.
    pub const ALL: [Defect; 3] = [
        Defect::PelvisHipNoise,
        Defect::PelvisMislabelled,
        Defect::KneeAnkleSections,
    ];

    /// The footnote a reviewer would write.
    pub fn description(self) -> &'static str {
        match self {
            Defect::PelvisHipNoise => "pelvis and hip markers have very high noise throughout the trial",
            Defect::PelvisMislabelled => "pelvis markers are not tracked properly (left and right labels swapped)",
            Defect::KneeAnkleSections => "knee and ankle markers are bad at different sections",
        }
    }
}

/// Everything that was done to one trial's markers, for the study manifest.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArtefactRecord {
    /// Per marker: soft-tissue amplitude (m) of the constant and of the
    /// angle-driven part.
    pub soft_tissue: Vec<(String, f64, f64)>,
    /// Noise standard deviation (m).
    pub noise: f64,
    /// (marker, first frame, frames) of each gap.
    pub gaps: Vec<(String, usize, usize)>,
    /// (marker, frame, size in m) of each spike.
    pub spikes: Vec<(String, usize, f64)>,
    /// (marker, frames missing at the start, at the end).
    pub ragged_ends: Vec<(String, usize, usize)>,
    /// The defect, if the trial was made bad on purpose.
    pub defect: Option<Defect>,
    /// What the defect changed.
    pub defect_detail: Option<String>,
}

/// Column of one of this module's marker names in [`MARKERS`].
fn marker_index(name: &str) -> usize {
    MARKERS
        .iter()
        .position(|m| *m == name)
        .unwrap_or_else(|| unreachable!("{name} is not in MARKERS"))
}

/// Peak soft-tissue amplitude (m) and the coordinate whose angle drives it.
fn sta_table(name: &str) -> (f64, &'static str) {
    let side = |r: &'static str, l: &'static str| if name.starts_with('R') { r } else { l };
    let core = name.trim_start_matches(['R', 'L']).trim_start_matches('_');
    match core {
        "TROC" => (0.028, side("hip_flexion_r", "hip_flexion_l")),
        "FLE" | "FME" => (0.020, side("knee_angle_r", "knee_angle_l")),
        "ICT" | "IAS" => (0.025, side("hip_flexion_r", "hip_flexion_l")),
        "TTC" => (0.026, side("knee_angle_r", "knee_angle_l")),
        "FAL" | "TAM" => (0.038, side("ankle_angle_r", "ankle_angle_l")),
        "FM2" | "FM5" => (0.021, side("ankle_angle_r", "ankle_angle_l")),
        "SAE" => (0.024, side("arm_flex_r", "arm_flex_l")),
        "LEL" | "MEL" => (0.030, side("elbow_flex_r", "elbow_flex_l")),
        "FAradius" | "FAulna" => (0.025, side("pro_sup_r", "pro_sup_l")),
        "C7" | "CLAV" => (0.034, "lumbar_extension"),
        _ => (0.01, "lumbar_extension"),
    }
}

/// A skater's soft tissue: per marker of [`MARKERS`], the amplitudes (m) of
/// its constant and angle-driven parts and their directions. The markers go
/// on once per session, so the directions are the skater's own; each trial
/// moves them some way ([`SoftTissue::for_trial`]). Drawn independently per
/// trial, the directions made one trial's thigh marker RMSE twice another's
/// and spread the kept trials far wider than the method's (its Table 2).
#[derive(Debug, Clone, PartialEq)]
pub struct SoftTissue {
    parts: Vec<(f64, f64, [f64; 3], [f64; 3])>,
}

impl SoftTissue {
    /// Draws a skater's soft tissue with every amplitude times `scale`.
    pub fn draw(scale: f64, rng: &mut Rng) -> SoftTissue {
        let parts = MARKERS
            .iter()
            .map(|name| {
                let a = sta_table(name).0 * scale;
                let (c, v) = (a * rng.uniform(0.4, 0.7), a * rng.uniform(0.75, 0.95));
                (c, v, rng.direction(), rng.direction())
            })
            .collect();
        SoftTissue { parts }
    }

    /// One trial's: amplitudes within ±10 % and directions within 37° of the
    /// skater's (`TRIAL_TURN`).
    pub fn for_trial(&self, rng: &mut Rng) -> SoftTissue {
        let mut turn = |d: [f64; 3]| {
            let e = rng.direction();
            let v = [
                d[0] + TRIAL_TURN * e[0],
                d[1] + TRIAL_TURN * e[1],
                d[2] + TRIAL_TURN * e[2],
            ];
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            v.map(|x| x / n)
        };
        // Every direction is drawn before any amplitude: the order of the
        // draws is part of the study's bytes.
        let parts = self
            .parts
            .iter()
            .map(|&(c, v, d_c, d_v)| (c, v, turn(d_c), turn(d_v)))
            .collect::<Vec<_>>();
        let parts = parts
            .into_iter()
            .map(|(c, v, d_c, d_v)| (c * rng.uniform(0.9, 1.1), v * rng.uniform(0.9, 1.1), d_c, d_v))
            .collect();
        SoftTissue { parts }
    }
}

/// The largest soft-tissue displacement a marker may have in a good trial,
/// as its eq. 1 measure over the trial, relative to the method's limit for
/// it (2 cm where the method sets none). IK absorbs part of it, and trades
/// some back between markers: at 0.8 a kept trochanter reached 2.89 of its
/// 3 cm; without a cap one skater of the tests' study had a thigh marker at
/// 4 cm in every trial.
const STA_CAP: f64 = 0.7;

/// How far a trial's soft-tissue directions leave the skater's: a random
/// unit vector of this weight is added (up to asin 0.6 = 37°). The method
/// corrected a "constant offset throughout all trials of the skater" on
/// the model (its section 2.4, `clean::systematic`): at 0.25 the correction
/// moved 3–18 markers per skater by up to 64 mm and the kept trials' RMSE
/// fell to 0.36–0.91 cm, below the method's; at 1.0 it found nothing to
/// move; at 0.6 it moves 1–3 per skater and the RMSE stays in the method's
/// range with and without it.
const TRIAL_TURN: f64 = 0.6;

/// Marker positions (m, ground) for every frame of `q`, in [`MARKERS`] order.
pub fn exact_markers(model: &Model, q: &[Vec<f64>]) -> Result<Vec<Vec<[f64; 3]>>> {
    let prog = KinematicProgram::new(model)?;
    let order: Vec<usize> = MARKERS
        .iter()
        .map(|n| {
            model.markers.iter().position(|m| m.name == *n).ok_or_else(|| {
                crate::Error::Invalid(format!(
                    "model '{}' has no marker '{n}' of the method's set",
                    model.name
                ))
            })
        })
        .collect::<Result<_>>()?;
    q.iter()
        .map(|qq| {
            let p = prog.pose(qq)?;
            Ok(order.iter().map(|&i| p.markers[i]).collect())
        })
        .collect()
}

/// Adds the artefacts of `cfg` (and `defect`) to exact markers
/// `exact[frame][marker]`: `sta`'s soft tissue, driven by `q` and zero in
/// the pose `q_static`, then noise, gaps, spikes and ragged ends. Missing
/// samples become NaN. `static_trial` keeps the static-only markers and
/// skips gaps and defects.
#[allow(clippy::too_many_arguments)]
pub fn add_artefacts(
    model: &Model,
    exact: &[Vec<[f64; 3]>],
    q: &[Vec<f64>],
    q_static: &[f64],
    sta: Option<&SoftTissue>,
    cfg: &ArtefactConfig,
    defect: Option<Defect>,
    static_trial: bool,
    rng: &mut Rng,
) -> (Vec<Vec<[f64; 3]>>, ArtefactRecord) {
    let frames = exact.len();
    let n = MARKERS.len();
    let mut out: Vec<Vec<[f64; 3]>> = exact.to_vec();
    let mut rec = ArtefactRecord {
        soft_tissue: vec![],
        noise: cfg.noise,
        gaps: vec![],
        spikes: vec![],
        ragged_ends: vec![],
        defect,
        defect_detail: None,
    };
    // Soft tissue: constant + angle-driven parts along the trial's directions.
    let limits = SelectionCriteria::default();
    for (m, name) in MARKERS.iter().enumerate() {
        let (c, v, d_c, d_v) = sta.map_or((0.0, 0.0, [0.0; 3], [0.0; 3]), |s| s.parts[m]);
        if c == 0.0 && v == 0.0 {
            rec.soft_tissue.push((name.to_string(), c, v));
            continue;
        }
        let k = model.coordinate_index(sta_table(name).1);
        // Per frame, as a one-marker residual series for eq. 1.
        let offsets: Vec<Vec<[f64; 3]>> = q
            .iter()
            .map(|q| {
                // One radian of the driving angle away from the static pose
                // moves the marker by its full angle-driven amplitude.
                let s = k.map_or(0.0, |k| (q[k] - q_static[k]).clamp(-1.5, 1.5));
                vec![[0, 1, 2].map(|i| c * d_c[i] + v * s * d_v[i])]
            })
            .collect();
        // The kept trials of a study are those whose markers stayed within
        // the limits: a skater whose draw would move a marker by more (its
        // own eq. 1 measure) gets that marker's soft tissue scaled down.
        let cap = STA_CAP * limits.limit_for(name).unwrap_or(0.02);
        let measure = marker_rmse(&offsets).first().copied().unwrap_or(0.0);
        let scale = if measure > cap { cap / measure } else { 1.0 };
        rec.soft_tissue.push((name.to_string(), c * scale, v * scale));
        for (f, o) in offsets.iter().enumerate() {
            for i in 0..3 {
                out[f][m][i] += scale * o[0][i];
            }
        }
    }
    if cfg.noise > 0.0 {
        for fr in out.iter_mut() {
            for p in fr.iter_mut() {
                for v in p.iter_mut() {
                    *v += rng.normal(0.0, cfg.noise);
                }
            }
        }
    }
    if !static_trial {
        // Static-only markers are taken off before the dynamic trials (they
        // stay NaN here; the trial writer leaves their columns out).
        for name in STATIC_ONLY {
            let m = marker_index(name);
            for fr in out.iter_mut() {
                fr[m] = [f64::NAN; 3];
            }
        }
        let dynamic: Vec<usize> = (0..n).filter(|&m| !STATIC_ONLY.contains(&MARKERS[m])).collect();
        let count = |rng: &mut Rng, mean: f64| (mean * rng.uniform(0.5, 1.5)).round() as usize;
        for _ in 0..count(rng, cfg.gaps) {
            if cfg.max_gap < 2 || frames < 4 * cfg.max_gap {
                break;
            }
            let m = dynamic[rng.below(dynamic.len())];
            let len = 2 + rng.below(cfg.max_gap - 1);
            let start = cfg.max_gap + rng.below(frames - 3 * cfg.max_gap);
            for fr in out.iter_mut().skip(start).take(len) {
                fr[m] = [f64::NAN; 3];
            }
            rec.gaps.push((MARKERS[m].to_string(), start, len));
        }
        for _ in 0..count(rng, cfg.spikes) {
            if frames < 10 {
                break;
            }
            let m = dynamic[rng.below(dynamic.len())];
            let f = 5 + rng.below(frames - 10);
            let size = rng.uniform(0.04, 0.10);
            let d = rng.direction();
            for i in 0..3 {
                out[f][m][i] += size * d[i];
            }
            rec.spikes.push((MARKERS[m].to_string(), f, size));
        }
        if cfg.ragged_ends > 0 {
            for &m in &dynamic {
                let (a, b) = (rng.below(cfg.ragged_ends + 1), rng.below(cfg.ragged_ends + 1));
                for fr in out.iter_mut().take(a) {
                    fr[m] = [f64::NAN; 3];
                }
                for fr in out.iter_mut().rev().take(b) {
                    fr[m] = [f64::NAN; 3];
                }
                if a + b > 0 {
                    rec.ragged_ends.push((MARKERS[m].to_string(), a, b));
                }
            }
        }
        if let Some(d) = defect {
            rec.defect_detail = Some(apply_defect(d, &mut out, rng));
        }
    }
    (out, rec)
}

fn apply_defect(d: Defect, out: &mut [Vec<[f64; 3]>], rng: &mut Rng) -> String {
    let frames = out.len();
    match d {
        Defect::PelvisHipNoise => {
            // Enough that IK cannot absorb it: at 30 mm a short trial's ICT and
            // TROC RMSE came out at 2.3–2.8 cm, under the method's 3 cm limit
            // (IK absorbs about a third of the noise).
            let sd = rng.uniform(0.055, 0.075);
            for name in ["R_ICT", "L_ICT", "R_TROC", "L_TROC"] {
                let m = marker_index(name);
                for fr in out.iter_mut() {
                    for v in fr[m].iter_mut() {
                        *v += rng.normal(0.0, sd);
                    }
                }
            }
            format!("noise sd {:.0} mm on R/L_ICT and R/L_TROC", sd * 1e3)
        }
        Defect::PelvisMislabelled => {
            // The tracker swaps the left and right pelvis labels for a
            // section of the trial (the commonest labelling error).
            let (m, o) = (marker_index("R_ICT"), marker_index("L_ICT"));
            let len = frames / 4;
            let a = rng.below(frames - len);
            for fr in out.iter_mut().skip(a).take(len) {
                fr.swap(m, o);
            }
            format!("R_ICT and L_ICT labels swapped over frames {a}..{}", a + len)
        }
        Defect::KneeAnkleSections => {
            let mut parts = vec![];
            for name in ["R_FLE", "L_FAL", "L_FLE", "R_FAL"] {
                let m = marker_index(name);
                let len = frames / 3;
                let start = rng.below(frames - len);
                let off = rng.direction().map(|v| v * 0.12);
                for fr in out.iter_mut().skip(start).take(len) {
                    for i in 0..3 {
                        fr[m][i] += off[i];
                    }
                }
                parts.push(format!("{name} off by 120 mm over frames {start}..{}", start + len));
            }
            parts.join("; ")
        }
    }
}
