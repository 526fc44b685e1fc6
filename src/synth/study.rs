//! `odah synth`: a whole study shaped like the method's — skaters, a static
//! trial each, dynamic trials at mixed speeds and arm conditions, some made
//! bad on purpose — with the truth kept beside the data.
//!
//! Layout of the output folder:
//!
//! ```text
//! study.json                 manifest: skaters, trials, what was done to each
//! generic_skater.osim        the unscaled model to scale (stage 1 input)
//! ik_setup.xml               IK task set (every marker, weight 1)
//! P1/P1_static.trc           static trial (mm)
//! P1/P1_scale_setup.xml      ScaleTool setup: generic → P1_scaled.osim
//! P1/T03_normal_locked.trc   dynamic trial (mm), with artefacts
//! P1/truth/P1.osim           the model the markers were made with
//! P1/truth/T03_normal_locked.mot   its coordinates (ground truth)
//! ```
//!
//! How a skater differs from the generic model is exactly what OpenSim's
//! ScaleTool can express — one uniform factor per segment group, measured by
//! marker pairs on that group — so stage 1 can recover the truth.

use super::anthro::{de_leva, reference_stature, Segment, Sex};
use super::markers::{add_artefacts, exact_markers, ArtefactConfig, ArtefactRecord, Defect, SoftTissue};
use super::model::{skater_model, stand_on_blades, Anthropometry, SkateGeometry, MARKERS, STATIC_ONLY};
use super::motion::{generate, ArmCondition, SpeedClass, Technique, TrialSpec};
use super::rng::Rng;
use crate::formats::{atomic_write, osim, trc::Trc};
use crate::kinematics::ik::output::write_coordinates;
use crate::kinematics::scale::scale_model;
use crate::skeleton::model::Model;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// What to generate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StudyConfig {
    /// Number of skaters (the method: 6).
    pub skaters: usize,
    /// Number of dynamic trials over all skaters (the method: 52).
    pub trials: usize,
    /// Seed of everything random.
    pub seed: u64,
    /// Frames per second (the videos' 240 fps, so labels need no resampling;
    /// the method's Qualisys system recorded at 300 Hz).
    pub rate: f64,
    /// Metres of the straight each trial covers (the capture volume).
    pub length: f64,
    /// Length of the static trial (s).
    pub static_duration: f64,
    /// Number of trials made bad on purpose.
    pub bad_trials: usize,
    /// Marker errors.
    pub artefacts: ArtefactConfig,
}

impl Default for StudyConfig {
    fn default() -> Self {
        StudyConfig {
            skaters: 6,
            trials: 52,
            seed: 1,
            rate: 240.0,
            length: 40.0,
            static_duration: 1.0,
            bad_trials: 6,
            artefacts: ArtefactConfig::default(),
        }
    }
}

/// One skater of the study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SkaterRecord {
    /// `P1`, `P2`, …
    pub id: String,
    /// Sex, stature, mass.
    pub anthropometry: Anthropometry,
    /// (segment group, factor) the truth model applies to the generic one.
    pub segment_factors: Vec<(String, f64)>,
    /// How far this skater's markers move on their soft tissue, as a
    /// multiple of the study's `artefacts.soft_tissue`.
    pub soft_tissue: f64,
    /// Files, relative to the study folder.
    pub static_trc: PathBuf,
    /// ScaleTool setup.
    pub scale_setup: PathBuf,
    /// The truth model.
    pub truth_model: PathBuf,
}

/// One dynamic trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialRecord {
    /// `T01`, …
    pub id: String,
    /// Skater id.
    pub skater: String,
    /// Speed class.
    pub speed: SpeedClass,
    /// Arm condition.
    pub arms: ArmCondition,
    /// The generator's input.
    pub spec: TrialSpec,
    /// Frames.
    pub frames: usize,
    /// Marker file (relative).
    pub trc: PathBuf,
    /// Ground-truth coordinates (relative).
    pub truth_motion: PathBuf,
    /// Whether the trial was made bad on purpose (selection must reject it).
    pub bad: bool,
    /// Everything done to the markers.
    pub artefacts: ArtefactRecord,
}

/// The manifest (`study.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Study {
    /// The configuration it was made from.
    pub config: StudyConfig,
    /// The generic model (relative).
    pub generic_model: PathBuf,
    /// IK setup (relative).
    pub ik_setup: PathBuf,
    /// Skaters.
    pub skaters: Vec<SkaterRecord>,
    /// Trials.
    pub trials: Vec<TrialRecord>,
}

/// A segment group: its name, the bodies that share one scale factor, and
/// the marker pairs (on those bodies) that measure it.
pub type SegmentGroup = (&'static str, Vec<&'static str>, Vec<(&'static str, &'static str)>);

/// The skater's segment groups.
pub fn segment_groups() -> Vec<SegmentGroup> {
    let mut g = vec![(
        "pelvis",
        vec!["pelvis"],
        vec![
            ("R_IAS", "L_IAS"),
            ("R_ICT", "L_ICT"),
            ("R_IAS", "R_ICT"),
            ("L_IAS", "L_ICT"),
        ],
    )];
    g.push((
        "torso",
        vec![
            "torso",
            "humerus_r",
            "ulna_r",
            "radius_r",
            "hand_r",
            "humerus_l",
            "ulna_l",
            "radius_l",
            "hand_l",
        ],
        vec![("C7", "CLAV"), ("R_SAE", "L_SAE"), ("C7", "R_SAE"), ("C7", "L_SAE")],
    ));
    g.push((
        "thigh_r",
        vec!["femur_r", "patella_r"],
        vec![("R_TROC", "R_FLE"), ("R_TROC", "R_FME")],
    ));
    g.push((
        "thigh_l",
        vec!["femur_l", "patella_l"],
        vec![("L_TROC", "L_FLE"), ("L_TROC", "L_FME")],
    ));
    g.push((
        "shank_r",
        vec!["tibia_r", "talus_r", "calcn_r", "toes_r"],
        vec![("R_TTC", "R_FAL"), ("R_TTC", "R_TAM"), ("R_FAL", "R_TAM")],
    ));
    g.push((
        "shank_l",
        vec!["tibia_l", "talus_l", "calcn_l", "toes_l"],
        vec![("L_TTC", "L_FAL"), ("L_TTC", "L_TAM"), ("L_FAL", "L_TAM")],
    ));
    g
}

/// The ScaleTool setup that scales `generic` to a skater from its static
/// trial, over the trial's whole `time_range` (first and last frame times):
/// OpenSim's ScaleTool refuses a setup without one ("Invalid time range").
pub fn scale_setup_xml(
    name: &str,
    generic: &str,
    static_trc: &str,
    time_range: [f64; 2],
    mass: f64,
    out_model: &str,
) -> String {
    let [t0, t1] = time_range;
    let mut m = String::new();
    for (group, bodies, pairs) in segment_groups() {
        m.push_str(&format!("\t\t\t\t\t<Measurement name=\"{group}\">\n\t\t\t\t\t\t<apply>true</apply>\n\t\t\t\t\t\t<MarkerPairSet><objects>\n"));
        for (a, b) in pairs {
            m.push_str(&format!(
                "\t\t\t\t\t\t\t<MarkerPair><markers>{a} {b}</markers></MarkerPair>\n"
            ));
        }
        m.push_str("\t\t\t\t\t\t</objects></MarkerPairSet>\n\t\t\t\t\t\t<BodyScaleSet><objects>\n");
        for b in bodies {
            m.push_str(&format!(
                "\t\t\t\t\t\t\t<BodyScale name=\"{b}\"><axes>X Y Z</axes></BodyScale>\n"
            ));
        }
        m.push_str("\t\t\t\t\t\t</objects></BodyScaleSet>\n\t\t\t\t\t</Measurement>\n");
    }
    let tasks: String = MARKERS
        .iter()
        .map(|n| format!("\t\t\t\t\t<IKMarkerTask name=\"{n}\"><apply>true</apply><weight>1</weight></IKMarkerTask>\n"))
        .collect();
    format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n\t<ScaleTool name=\"{name}\">\n\
         \t\t<mass>{mass}</mass>\n\
         \t\t<GenericModelMaker>\n\t\t\t<model_file>{generic}</model_file>\n\t\t</GenericModelMaker>\n\
         \t\t<ModelScaler>\n\t\t\t<apply>true</apply>\n\t\t\t<scaling_order>measurements</scaling_order>\n\
         \t\t\t<MeasurementSet>\n\t\t\t\t<objects>\n{m}\t\t\t\t</objects>\n\t\t\t</MeasurementSet>\n\
         \t\t\t<marker_file>{static_trc}</marker_file>\n\t\t\t<time_range>{t0} {t1}</time_range>\n\
         \t\t\t<preserve_mass_distribution>false</preserve_mass_distribution>\n\
         \t\t</ModelScaler>\n\
         \t\t<MarkerPlacer>\n\t\t\t<apply>true</apply>\n\t\t\t<IKTaskSet>\n\t\t\t\t<objects>\n{tasks}\t\t\t\t</objects>\n\t\t\t</IKTaskSet>\n\
         \t\t\t<marker_file>{static_trc}</marker_file>\n\t\t\t<time_range>{t0} {t1}</time_range>\n\
         \t\t\t<output_model_file>{out_model}</output_model_file>\n\
         \t\t\t<max_marker_movement>-1</max_marker_movement>\n\t\t</MarkerPlacer>\n\
         \t</ScaleTool>\n</OpenSimDocument>\n"
    )
}

/// An IK setup with every marker at weight 1 (model and files come from
/// the command line).
pub fn ik_setup_xml() -> String {
    let tasks: String = MARKERS
        .iter()
        .map(|n| format!("\t\t\t\t<IKMarkerTask name=\"{n}\"><apply>true</apply><weight>1</weight></IKMarkerTask>\n"))
        .collect();
    format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n\t<InverseKinematicsTool name=\"skater\">\n\
         \t\t<IKTaskSet>\n\t\t\t<objects>\n{tasks}\t\t\t</objects>\n\t\t</IKTaskSet>\n\
         \t\t<accuracy>1e-5</accuracy>\n\t</InverseKinematicsTool>\n</OpenSimDocument>\n"
    )
}

/// Range of the per-skater soft-tissue factor ([`SkaterRecord::soft_tissue`]).
/// Chosen so that the default study's kept trials spread over the method's
/// range of total RMSE (its Table 2: 0.85–1.51 cm, 1.092 cm over all).
const SOFT_TISSUE_SPREAD: (f64, f64) = (1.5, 1.85);

/// Draws a skater: sex, stature, mass and per-group segment factors.
pub fn draw_skater(i: usize, seed: u64) -> (Anthropometry, Vec<(String, f64)>) {
    let mut rng = Rng::new(seed, &[1, i as u64]);
    // Four men and two women in six, as in the method's study.
    let sex = if i % 3 == 1 { Sex::Female } else { Sex::Male };
    let (h, sd) = match sex {
        Sex::Male => (1.82, 0.05),
        Sex::Female => (1.70, 0.04),
    };
    let stature = rng.normal(h, sd).clamp(h - 2.5 * sd, h + 2.5 * sd);
    let bmi = rng.normal(23.0, 1.0).clamp(20.5, 25.5);
    let mass = bmi * stature * stature;
    let generic = Anthropometry::default();
    let rel = |s: Segment| {
        let own = de_leva(sex, s).length / reference_stature(sex) * stature;
        let gen = de_leva(generic.sex, s).length / reference_stature(generic.sex) * generic.stature;
        own / gen
    };
    let mut jitter = |f: f64| f * (1.0 + rng.normal(0.0, 0.02).clamp(-0.05, 0.05));
    let pelvis = jitter(stature / generic.stature * if sex == Sex::Female { 1.04 } else { 1.0 });
    let torso = jitter(rel(Segment::Trunk));
    let thigh = jitter(rel(Segment::Thigh));
    let shank = jitter(rel(Segment::Shank));
    let factors = vec![
        ("pelvis".to_string(), pelvis),
        ("torso".to_string(), torso),
        ("thigh_r".to_string(), thigh),
        ("thigh_l".to_string(), thigh),
        ("shank_r".to_string(), shank),
        ("shank_l".to_string(), shank),
    ];
    (Anthropometry { sex, stature, mass }, factors)
}

/// The truth model of a skater: the generic model scaled group by group,
/// as OpenSim's ScaleTool would scale it, to the skater's mass plus skates.
pub fn truth_model(generic: &Model, factors: &[(String, f64)], mass: f64, skate: &SkateGeometry) -> Result<Model> {
    let mut f = vec![[1.0; 3]; generic.bodies.len()];
    for (group, bodies, _) in segment_groups() {
        let s = factors.iter().find(|(g, _)| g == group).map(|(_, s)| *s).unwrap_or(1.0);
        for b in bodies {
            let i = generic
                .body_index(b)
                .ok_or_else(|| Error::Invalid(format!("generic model lacks body '{b}'")))?;
            f[i] = [s; 3];
        }
    }
    let mut m = scale_model(generic, &f, false, mass + 2.0 * skate.mass)?;
    stand_on_blades(&mut m, skate)?;
    Ok(m)
}

/// Counts per category for `n` items in the proportions `weights`
/// (largest remainder), so a study of any size keeps the method's mix.
fn apportion(n: usize, weights: &[f64]) -> Vec<usize> {
    let total: f64 = weights.iter().sum();
    let exact: Vec<f64> = weights.iter().map(|w| w / total * n as f64).collect();
    let mut c: Vec<usize> = exact.iter().map(|e| e.floor() as usize).collect();
    let mut rest: Vec<usize> = (0..weights.len()).collect();
    rest.sort_by(|&a, &b| (exact[b] - exact[b].floor()).total_cmp(&(exact[a] - exact[a].floor())));
    let mut left = n - c.iter().sum::<usize>();
    for i in rest {
        if left == 0 {
            break;
        }
        c[i] += 1;
        left -= 1;
    }
    c
}

fn shuffle<T>(v: &mut [T], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        v.swap(i, rng.below(i + 1));
    }
}

/// Writes markers (m, [`MARKERS`] order) as a .trc in mm; with `dynamic`
/// the static-only markers' columns are left out, as a lab's dynamic
/// trials would not have them.
pub fn write_markers(path: &Path, times: &[f64], markers: &[Vec<[f64; 3]>], rate: f64, dynamic: bool) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let keep: Vec<usize> = (0..MARKERS.len())
        .filter(|&m| !dynamic || !STATIC_ONLY.contains(&MARKERS[m]))
        .collect();
    let mut t = Trc::new(
        keep.iter().map(|&m| MARKERS[m].to_string()).collect(),
        rate,
        "mm",
        &name,
    );
    for (time, fr) in times.iter().zip(markers) {
        let mm: Vec<[f64; 3]> = keep.iter().map(|&m| fr[m].map(|v| v * 1e3)).collect();
        t.push_frame(*time, &mm)?;
    }
    crate::formats::trc::write_trc(&t, path)
}

impl StudyConfig {
    /// What `write_study` would refuse, also for a pipeline configuration's
    /// `[study.synthetic]`, so that `odah pipeline --dry-run` says it first.
    pub fn check(&self) -> std::result::Result<(), String> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if self.skaters == 0 || self.trials == 0 || !positive(self.rate) || !positive(self.length) {
            return Err(format!(
                "skaters ({}), trials ({}), rate ({}) and length ({}) must be positive and finite",
                self.skaters, self.trials, self.rate, self.length
            ));
        }
        // Each trial is generated in memory before it is written: bound its
        // frames (at the slowest skating speed) and the count of files.
        let frames = self.length / MIN_SPEED * self.rate;
        if frames > MAX_TRIAL_FRAMES as f64 {
            return Err(format!(
                "length {} m at rate {} Hz gives up to {frames:.3e} frames per trial; at most {MAX_TRIAL_FRAMES} \
                 (lower the length or the rate)",
                self.length, self.rate
            ));
        }
        if self.trials > MAX_TRIALS || self.skaters > MAX_TRIALS {
            return Err(format!(
                "skaters ({}) and trials ({}) must be at most {MAX_TRIALS}",
                self.skaters, self.trials
            ));
        }
        if self.bad_trials > self.trials {
            return Err(format!(
                "{} bad trials asked for, but only {} trials",
                self.bad_trials, self.trials
            ));
        }
        Ok(())
    }
}

/// Slowest skating speed a trial can get (m/s), for the frame bound.
const MIN_SPEED: f64 = 5.0;
/// Frames one synthetic trial may have (over an hour at 240 Hz).
const MAX_TRIAL_FRAMES: usize = 1_000_000;
/// Trials (and skaters) one synthetic study may have.
const MAX_TRIALS: usize = 100_000;

/// Generates the study into `out`, which must not exist yet or be empty.
/// Everything is first written to a sibling folder and renamed into place,
/// so a failed or killed run leaves no half-written study behind.
pub fn write_study(cfg: &StudyConfig, out: &Path) -> Result<Study> {
    cfg.check().map_err(|m| Error::Invalid(format!("synth: {m}")))?;
    if out.exists() && std::fs::read_dir(out).map_err(|e| Error::io(out, e))?.next().is_some() {
        return Err(Error::Invalid(format!(
            "{}: already exists and is not empty; give a new folder (odah never overwrites a study)",
            out.display()
        )));
    }
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
    let tmp = parent.join(format!(
        ".{}.partial-{}",
        out.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "study".into()),
        std::process::id()
    ));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    }
    let result = write_into(cfg, &tmp);
    match result {
        Ok(study) => {
            if out.exists() {
                std::fs::remove_dir(out).map_err(|e| Error::io(out, e))?;
            }
            std::fs::rename(&tmp, out).map_err(|e| Error::io(out, e))?;
            Ok(study)
        }
        Err(e) => {
            std::fs::remove_dir_all(&tmp).ok();
            Err(e)
        }
    }
}

fn mkdir(p: &Path) -> Result<()> {
    std::fs::create_dir_all(p).map_err(|e| Error::io(p, e))
}

fn write_into(cfg: &StudyConfig, dir: &Path) -> Result<Study> {
    let skate = SkateGeometry::default();
    let generic = skater_model(&Anthropometry::default(), &skate)?;
    mkdir(dir)?;
    osim::write_osim(&generic, &dir.join("generic_skater.osim"))?;
    atomic_write(&dir.join("ik_setup.xml"), |w| w.write_all(ik_setup_xml().as_bytes()))?;
    let mut rng = Rng::new(cfg.seed, &[0]);
    // The method's mix: 7 slow, 25 normal, 12 medium, 7 fast of 51 files;
    // 31 locked, 8 one-arm, 2 both-arm of its 41 recorded trials.
    let mut speeds = vec![];
    for (c, k) in SpeedClass::ALL
        .iter()
        .zip(apportion(cfg.trials, &[7.0, 25.0, 12.0, 7.0]))
    {
        speeds.extend(std::iter::repeat_n(*c, k));
    }
    let mut arms = vec![];
    let conds = [ArmCondition::Locked, ArmCondition::OneArm, ArmCondition::BothArms];
    for (c, k) in conds.iter().zip(apportion(cfg.trials, &[31.0, 8.0, 2.0])) {
        arms.extend(std::iter::repeat_n(*c, k));
    }
    shuffle(&mut speeds, &mut rng);
    shuffle(&mut arms, &mut rng);
    let mut bad: Vec<bool> = (0..cfg.trials).map(|i| i < cfg.bad_trials).collect();
    shuffle(&mut bad, &mut rng);

    let mut skaters = vec![];
    let mut models = vec![];
    for i in 0..cfg.skaters {
        let id = format!("P{}", i + 1);
        let (anthropometry, factors) = draw_skater(i, cfg.seed);
        let truth = truth_model(&generic, &factors, anthropometry.mass, &skate)?;
        let sdir = dir.join(&id);
        mkdir(&sdir.join("truth"))?;
        let truth_rel = PathBuf::from(&id).join("truth").join(format!("{id}.osim"));
        osim::write_osim(&truth, &dir.join(&truth_rel))?;
        // Static trial: the default standing pose, held.
        let q0 = truth.default_coordinates();
        let n = (cfg.static_duration * cfg.rate).round().max(1.0) as usize;
        let qs = vec![q0.clone(); n];
        let times: Vec<f64> = (0..n).map(|f| f as f64 / cfg.rate).collect();
        let exact = exact_markers(&truth, &qs)?;
        let mut srng = Rng::new(cfg.seed, &[2, i as u64]);
        let (noisy, _) = add_artefacts(&truth, &exact, &qs, &q0, None, &cfg.artefacts, None, true, &mut srng);
        let static_rel = PathBuf::from(&id).join(format!("{id}_static.trc"));
        write_markers(&dir.join(&static_rel), &times, &noisy, cfg.rate, false)?;
        let setup_rel = PathBuf::from(&id).join(format!("{id}_scale_setup.xml"));
        let xml = scale_setup_xml(
            &id,
            "../generic_skater.osim",
            &format!("{id}_static.trc"),
            [times[0], times[n - 1]],
            anthropometry.mass + 2.0 * skate.mass,
            &format!("{id}_scaled.osim"),
        );
        atomic_write(&dir.join(&setup_rel), |w| w.write_all(xml.as_bytes()))?;
        // The skater's own technique per speed class.
        let mut trng = Rng::new(cfg.seed, &[3, i as u64]);
        let techniques: Vec<Technique> = SpeedClass::ALL
            .iter()
            .map(|c| Technique::for_class(*c).vary(&mut trng, 0.03))
            .collect();
        // Skaters differ in how much their markers move: the method's kept
        // trials run 0.85–1.04 cm total RMSE for P1 but 1.08–1.39 cm for P4
        // (its Table 2).
        let mut st_rng = Rng::new(cfg.seed, &[5, i as u64]);
        let soft_tissue = st_rng.uniform(SOFT_TISSUE_SPREAD.0, SOFT_TISSUE_SPREAD.1);
        let sta = SoftTissue::draw(cfg.artefacts.soft_tissue * soft_tissue, &mut st_rng);
        skaters.push(SkaterRecord {
            id,
            anthropometry,
            segment_factors: factors,
            soft_tissue,
            static_trc: static_rel,
            scale_setup: setup_rel,
            truth_model: truth_rel,
        });
        models.push((truth, techniques, q0, sta));
    }
    let defects = Defect::ALL;
    // Which defect each bad trial gets: the k-th bad trial in trial order
    // the k-th defect, as if made one after another.
    let defect_of: Vec<Option<Defect>> = bad
        .iter()
        .scan(0usize, |seen, &b| {
            Some(b.then(|| {
                *seen += 1;
                defects[(*seen - 1) % defects.len()]
            }))
        })
        .collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    // One trial: everything random in it comes from its own stream, so the
    // trials can be made in any order, on any number of threads, and give
    // the same files.
    let make_trial = |t: usize| -> Result<TrialRecord> {
        let s = t % cfg.skaters;
        let (truth, techniques, q0, sta) = &models[s];
        let sid = skaters[s].id.clone();
        let id = format!("T{:02}", t + 1);
        let mut r = Rng::new(cfg.seed, &[4, t as u64]);
        let speed = speeds[t];
        let class = SpeedClass::ALL.iter().position(|c| *c == speed).unwrap_or(1);
        let technique = techniques[class].vary(&mut r, 0.015);
        let spec = TrialSpec {
            technique,
            arms: arms[t],
            swing_right: r.unit() < 0.5,
            duration: cfg.length / technique.speed,
            rate: cfg.rate,
            phase: r.unit(),
            start_x: 0.0,
        };
        let name = format!("{id}_{}_{}", speed.name(), arms[t].name());
        crate::progress::line(&format!(
            "[{}/{}] {sid} {name}: {:.1} s at {:.1} m/s, {:.2} strokes/s{}",
            t + 1,
            cfg.trials,
            spec.duration,
            technique.speed,
            technique.stroke_rate,
            if bad[t] { " (made bad on purpose)" } else { "" }
        ));
        let motion = generate(truth, &skate, &spec).map_err(|e| Error::Invalid(format!("{sid} {name}: {e}")))?;
        let exact = exact_markers(truth, &motion.q)?;
        let (noisy, record) = add_artefacts(
            truth,
            &exact,
            &motion.q,
            q0,
            Some(&sta.for_trial(&mut r)),
            &cfg.artefacts,
            defect_of[t],
            false,
            &mut r,
        );
        let trc_rel = PathBuf::from(&sid).join(format!("{name}.trc"));
        let mot_rel = PathBuf::from(&sid).join("truth").join(format!("{name}.mot"));
        write_markers(&dir.join(&trc_rel), &motion.times, &noisy, cfg.rate, true)?;
        write_coordinates(
            &dir.join(&mot_rel),
            truth,
            motion.times.iter().copied().zip(motion.q.iter().map(Vec::as_slice)),
        )?;
        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        crate::progress::fraction(n, cfg.trials);
        Ok(TrialRecord {
            id,
            skater: sid,
            speed,
            arms: arms[t],
            spec,
            frames: motion.times.len(),
            trc: trc_rel,
            truth_motion: mot_rel,
            bad: bad[t],
            artefacts: record,
        })
    };
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(cfg.trials)
        .max(1);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut made: Vec<(usize, Result<TrialRecord>)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let t = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        if t >= cfg.trials {
                            break;
                        }
                        mine.push((t, make_trial(t)));
                    }
                    mine
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("a trial thread panicked"))
            .collect()
    });
    made.sort_by_key(|(t, _)| *t);
    let trials = made.into_iter().map(|(_, r)| r).collect::<Result<Vec<_>>>()?;
    let study = Study {
        config: cfg.clone(),
        generic_model: "generic_skater.osim".into(),
        ik_setup: "ik_setup.xml".into(),
        skaters,
        trials,
    };
    let json = serde_json::to_vec_pretty(&study).map_err(|e| Error::Invalid(e.to_string()))?;
    atomic_write(&dir.join("study.json"), |w| w.write_all(&json))?;
    Ok(study)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn scale_setups_name_the_static_trials_time_range_for_both_steps() {
        let xml = scale_setup_xml(
            "P1",
            "g.osim",
            "P1_static.trc",
            [0.0, 0.9958333333333333],
            80.0,
            "P1_scaled.osim",
        );
        let s = crate::kinematics::scale::setup::ScaleSetup::parse(&xml, Path::new("P1_scale_setup.xml")).unwrap();
        let want = Some([0.0, 0.9958333333333333]);
        assert_eq!(s.scaler.as_ref().unwrap().time_range, want);
        assert_eq!(s.placer.as_ref().unwrap().time_range, want);
    }
}
