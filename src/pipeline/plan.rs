//! The job list of a study and what each job runs.

use super::config::PipelineConfig;
use super::Shard;
use crate::gpu::ContextOptions;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What a job does.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// Generate the synthetic study into `input/`.
    Synth,
    /// Stage 1: scale the generic model to subject `s`.
    Scale(usize),
    /// Stage 1: clean subject `s`'s trials.
    Clean(usize),
    /// Stage 1: IK and selection of subject `s`'s trials.
    Select(usize),
    /// Stage 2: the body fitted to subject `s`'s kept trials.
    Fit(usize),
    /// Stage 3: cameras and 2D labels of subject `s` for every set-up used.
    Labels(usize),
    /// Stage 3: subject `s` rendered through a set-up.
    Render(usize, u8),
    /// Stage 4: the baseline estimator on subject `s` through a set-up.
    Baseline(usize, u8),
    /// Stage 4: eq. 5 over every baseline output.
    Eval,
    /// The dataset report.
    Report,
}

impl Task {
    /// Whether the job reads the whole dataset (run after all shards, by `odah merge`).
    pub fn reads_all(&self) -> bool {
        matches!(self, Task::Eval | Task::Report)
    }

    /// Whether shards split on it.
    pub fn is_leaf(&self) -> bool {
        matches!(self, Task::Render(..) | Task::Baseline(..))
    }

    /// The subject a per-subject job works on.
    fn subject(&self) -> Option<usize> {
        match *self {
            Task::Scale(k)
            | Task::Clean(k)
            | Task::Select(k)
            | Task::Fit(k)
            | Task::Labels(k)
            | Task::Render(k, _)
            | Task::Baseline(k, _) => Some(k),
            Task::Synth | Task::Eval | Task::Report => None,
        }
    }

    fn stage(&self) -> &'static str {
        match self {
            Task::Synth => "input (synthetic study)",
            Task::Scale(_) => "stage 1: scale",
            Task::Clean(_) => "stage 1: clean",
            Task::Select(_) => "stage 1: IK + selection",
            Task::Fit(_) => "stage 2: body fit",
            Task::Labels(_) => "stage 3: cameras + labels",
            Task::Render(..) => "stage 3: render",
            Task::Baseline(..) => "stage 4: baseline",
            Task::Eval => "stage 4: evaluation",
            Task::Report => "report",
        }
    }
}

/// One job.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Job {
    /// Name (also its marker's file name).
    pub id: String,
    /// What it runs.
    pub task: Task,
    /// Jobs that must finish first (indices).
    pub deps: Vec<usize>,
    /// Folders it owns, relative to the dataset.
    pub owns: Vec<PathBuf>,
    /// Estimated seconds on a 2-core lavapipe machine (progress and --dry-run).
    pub cost: f64,
    /// Estimated images it writes.
    pub images: f64,
}

/// One subject's input files.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SubjectInput {
    /// `P1`, …
    pub id: String,
    /// ScaleTool setup.
    pub scale_setup: PathBuf,
    /// Static trial.
    pub static_trc: PathBuf,
    /// Dynamic trials.
    pub trials: Vec<PathBuf>,
    /// Estimated frames over its dynamic trials.
    pub frames: usize,
}

/// A study's jobs, in an order where every job follows its dependencies.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Plan {
    /// Paths are relative to the dataset when the study is synthetic.
    pub in_dataset: bool,
    /// How renders store their frames: `mp4`, `png` or `png,mp4`, decided once when
    /// the plan is made ("rgb" means MP4 where ffmpeg is installed) and kept
    /// with it, so a resume or a shard on another host writes the same files.
    pub video: String,
    /// The study's IK setup (task set).
    pub ik_setup: PathBuf,
    /// Subjects.
    pub subjects: Vec<SubjectInput>,
    /// Jobs.
    pub jobs: Vec<Job>,
}

/// Cameras per set-up.
pub fn cameras_in(setup: u8) -> usize {
    if setup == 4 {
        4
    } else {
        2
    }
}

/// Images per fitted trial frame of each set-up with the method's rigs,
/// measured over the labels of the method's whole study (41,852 fitted
/// frames: 73,712 / 107,026 / 56,752 / 38,644 images for set-ups 1–4): a
/// frame is in a rig's visible span only while the whole skater is in view.
const IMAGES_PER_TRIAL_FRAME: [f64; 4] = [1.76, 2.56, 1.36, 0.92];

/// Measured on the 2-core machine with lavapipe: 1920×1080 frames rendered
/// in the default look and written (`odah render --setup 2 --outputs png`
/// of the demo's subject P1: 3,440 images in 179.0 s of rendering and
/// writing, the hall drawn once per camera, each frame in the body's own
/// rectangle, the files written beside the render).
const IMAGES_PER_SECOND_1080P: f64 = 19.2;

/// The same with tracking cameras, whose rink and hall are drawn again for
/// every frame (`odah render --setup 2 --tracking --outputs png` of the
/// demo's trial T01_normal_one_arm: 896 images in 177.4 s of rendering and
/// 0.3 s of writing). A tracking rig sees the skater for the whole trial:
/// every trial frame is an image of every camera.
const TRACKING_IMAGES_PER_SECOND_1080P: f64 = 5.04;

fn list_trcs(dir: &Path, static_trc: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "trc") && p != static_trc)
        .collect();
    v.sort();
    Ok(v)
}

impl Plan {
    /// The saved plan of `out` if there is one, else a new one.
    pub fn load_or_make(cfg: &PipelineConfig, out: &Path) -> Result<Plan> {
        let p = out.join(super::STATE).join("plan.json");
        if let Ok(b) = std::fs::read(&p) {
            return Plan::parse(&b, &p);
        }
        Plan::make(cfg)
    }

    /// Reads a saved plan (`file` names it in messages) and checks it.
    pub fn parse(bytes: &[u8], file: &Path) -> Result<Plan> {
        let plan: Plan = serde_json::from_slice(bytes).map_err(|e| Error::format(file, e.to_string()))?;
        plan.check(file)?;
        Ok(plan)
    }

    /// A plan read back from a dataset decides what a run deletes and where
    /// it writes, so it is trusted no more than any input: every name must be
    /// a plain name, every path must stay inside the dataset, every index
    /// must point at something that exists, and a job may depend only on
    /// jobs before it (so the order runs and cannot loop).
    fn check(&self, file: &Path) -> Result<()> {
        use crate::formats::{plain_name, stays_inside};
        let bad = |m: String| {
            Err(Error::format(
                file,
                format!("{m}; odah never writes that (delete the dataset's .odah/ folder and rerun to plan anew)"),
            ))
        };
        if !["mp4", "png", "png,mp4"].contains(&self.video.as_str()) {
            return bad(format!("video '{}' is not mp4, png or png,mp4", self.video));
        }
        if self.in_dataset && !stays_inside(&self.ik_setup) {
            return bad(format!("ik_setup '{}' leaves the dataset", self.ik_setup.display()));
        }
        for s in &self.subjects {
            if !plain_name(&s.id) {
                return bad(format!("subject '{}' is not a plain name", s.id));
            }
            let inputs = [&s.scale_setup, &s.static_trc].into_iter().chain(&s.trials);
            for p in inputs {
                if self.in_dataset && !stays_inside(p) {
                    return bad(format!("subject {}: input '{}' leaves the dataset", s.id, p.display()));
                }
            }
        }
        let mut ids = std::collections::HashSet::new();
        for (j, job) in self.jobs.iter().enumerate() {
            if !plain_name(&job.id) {
                return bad(format!("job {j}: id '{}' is not a plain name", job.id));
            }
            if !ids.insert(job.id.as_str()) {
                return bad(format!("job id '{}' appears twice", job.id));
            }
            if let Some(o) = job.owns.iter().find(|o| !stays_inside(o)) {
                return bad(format!(
                    "job {}: owned path '{}' leaves the dataset",
                    job.id,
                    o.display()
                ));
            }
            if let Some(d) = job.deps.iter().find(|&&d| d >= j) {
                return bad(format!(
                    "job {}: depends on job {d}, which does not come before it",
                    job.id
                ));
            }
            if job.task.subject().is_some_and(|k| k >= self.subjects.len()) {
                return bad(format!("job {}: no such subject", job.id));
            }
            if let Task::Render(_, st) | Task::Baseline(_, st) = job.task {
                if !(1..=4).contains(&st) {
                    return bad(format!("job {}: camera set-up {st} (expected 1-4)", job.id));
                }
            }
            if !(job.cost.is_finite() && job.cost >= 0.0 && job.images.is_finite() && job.images >= 0.0) {
                return bad(format!(
                    "job {}: cost and images must be finite and not negative",
                    job.id
                ));
            }
        }
        Ok(())
    }

    /// Saves the plan, so a resume or merge uses the same job list.
    pub fn save(&self, out: &Path) -> Result<()> {
        let b = serde_json::to_vec_pretty(self).map_err(|e| Error::Invalid(e.to_string()))?;
        crate::formats::atomic_write(&out.join(super::STATE).join("plan.json"), |w| {
            std::io::Write::write_all(w, &b)
        })
    }

    /// Resolves a plan path against the dataset.
    pub fn path(&self, out: &Path, p: &Path) -> PathBuf {
        if self.in_dataset {
            out.join(p)
        } else {
            p.to_path_buf()
        }
    }

    /// The job list of a study.
    pub fn make(cfg: &PipelineConfig) -> Result<Plan> {
        let (in_dataset, ik_setup, subjects) = match &cfg.study.synthetic {
            Some(s) => (true, PathBuf::from("input/ik_setup.xml"), synthetic_subjects(s)),
            None => {
                let (ik, subjects) = study_subjects(cfg.study.dir.as_ref().expect("checked by the config"))?;
                (false, ik, subjects)
            }
        };
        if cfg.stage3.two_view {
            if let Some(why) = subjects
                .iter()
                .find_map(|s| crate::render::video::two_view_name_problem(&s.id))
            {
                return Err(Error::Invalid(format!(
                    "[stage3] two_view: subject {why}; rename its folder"
                )));
            }
        }
        let mut jobs: Vec<Job> = Vec::new();
        let push = |jobs: &mut Vec<Job>, id: String, task: Task, deps: Vec<usize>, owns: Vec<&str>, cost: f64| {
            jobs.push(Job {
                id,
                task,
                deps,
                owns: owns.into_iter().map(PathBuf::from).collect(),
                cost,
                images: 0.0,
            });
            jobs.len() - 1
        };
        let synth = cfg.study.synthetic.as_ref().map(|s| {
            push(
                &mut jobs,
                "synth".into(),
                Task::Synth,
                vec![],
                vec!["input"],
                // Measured: the method's 52 trials of 40 m in 29.5 s on two cores.
                0.57 * s.trials as f64 * s.length / 40.0,
            )
        });
        let pre: Vec<usize> = synth.into_iter().collect();
        let label_setups = cfg.label_setups();
        let px = (cfg.cameras.width as f64 * cfg.cameras.height as f64) / (1920.0 * 1080.0);
        let mut fits = Vec::new();
        let mut labels = Vec::new();
        let mut selects = Vec::new();
        let mut scales = Vec::new();
        for (k, s) in subjects.iter().enumerate() {
            let id = &s.id;
            let f = s.frames as f64;
            let sc = push(
                &mut jobs,
                format!("scale-{id}"),
                Task::Scale(k),
                pre.clone(),
                vec![&format!("stage1/{id}/model")],
                1.0,
            );
            let cl = push(
                &mut jobs,
                format!("clean-{id}"),
                Task::Clean(k),
                vec![sc],
                vec![&format!("stage1/{id}/clean")],
                0.5 + f * if cfg.stage1.systematic { 7e-4 } else { 2e-4 },
            );
            let se = push(
                &mut jobs,
                format!("select-{id}"),
                Task::Select(k),
                vec![sc, cl],
                vec![&format!("stage1/{id}/ik")],
                0.5 + f * 5e-4,
            );
            let fi = push(
                &mut jobs,
                format!("fit-{id}"),
                Task::Fit(k),
                vec![sc, se],
                vec![&format!("stage2/{id}")],
                3.0 + f * 3e-3,
            );
            let la = (!label_setups.is_empty()).then(|| {
                push(
                    &mut jobs,
                    format!("labels-{id}"),
                    Task::Labels(k),
                    vec![fi],
                    vec![&format!("stage3/{id}/labels")],
                    0.5 + f * 1e-3 * label_setups.len() as f64,
                )
            });
            scales.push(sc);
            selects.push(se);
            fits.push(fi);
            labels.push(la);
        }
        let mut leaves = Vec::new();
        for (k, s) in subjects.iter().enumerate() {
            let id = &s.id;
            // Trials per subject, and the share stage 1 keeps (the synthetic
            // study's bad trials are rejected; a real study's unknown: all).
            let (trials, kept) = match &cfg.study.synthetic {
                Some(c) => (
                    c.trials.div_ceil(c.skaters.max(1)),
                    1.0 - c.bad_trials as f64 / c.trials.max(1) as f64,
                ),
                None => (s.trials.len(), 1.0),
            };
            let trials = trials.max(1) as f64;
            let per_trial = match cfg.stage3.frames {
                Some([a, b]) => (s.frames as f64 / trials).min((b - a) as f64),
                None => s.frames as f64 / trials,
            };
            for &st in &cfg.stage3.setups {
                let (per_frame, rate) = match cfg.cameras.tracking {
                    Some(_) => (cameras_in(st) as f64, TRACKING_IMAGES_PER_SECOND_1080P),
                    None => (IMAGES_PER_TRIAL_FRAME[st as usize - 1], IMAGES_PER_SECOND_1080P),
                };
                let extra = output_costs(&cfg.stage3.outputs).0 + capture_cost(&cfg.stage3.capture);
                // A blurred frame draws every instant of its exposure.
                let rate = rate / capture_draws(&cfg.stage3.capture);
                let images = per_trial * trials * kept * per_frame;
                let video = format!("stage3/{id}/video/*/setup{st}");
                // The two-view export shares one folder (the network's
                // layout) between subjects and set-ups: each job owns its
                // files by name.
                // Videos and camera_info.npy of the subject's clips of this
                // set-up, static (`-rigKK`) and tracking (`-trackKK`).
                let tv_video = format!("stage3/two_view/ODAH/video/{id}/*-setup{st}-*");
                let tv_truth =
                    format!("stage3/two_view/ODAH/ik_groundtruth_sync_final/{id}/ik_*-setup{st}-*_radians.mot");
                let mut owns = vec![video.as_str()];
                if cfg.stage3.two_view && cameras_in(st) == 2 {
                    owns.extend([tv_video.as_str(), tv_truth.as_str()]);
                }
                let j = push(
                    &mut jobs,
                    format!("render-{id}-setup{st}"),
                    Task::Render(k, st),
                    vec![fits[k]],
                    owns,
                    2.0 + images * px.max(0.05) * (1.0 / rate + extra),
                );
                jobs[j].images = images;
                leaves.push(j);
            }
        }
        let mut baselines = Vec::new();
        for (k, s) in subjects.iter().enumerate() {
            let Some(la) = labels[k] else { continue };
            for st in cfg.baseline_setups() {
                let mut deps = vec![la, selects[k], scales[k]];
                if cfg.baseline.occlusion {
                    let render = format!("render-{}-setup{st}", s.id);
                    deps.extend(jobs.iter().position(|j| j.id == render));
                }
                let j = push(
                    &mut jobs,
                    format!("baseline-{}-setup{st}", s.id),
                    Task::Baseline(k, st),
                    deps,
                    vec![&format!("stage4/baseline/{}/setup{st}", s.id)],
                    cfg.baseline.noise_px.len() as f64 * (0.5 + s.frames as f64 * 6e-4),
                );
                baselines.push(j);
            }
        }
        let mut all: Vec<usize> = (0..jobs.len()).collect();
        if !baselines.is_empty() {
            let e = push(
                &mut jobs,
                "eval".into(),
                Task::Eval,
                baselines,
                vec!["stage4/eval"],
                1.0,
            );
            all.push(e);
        }
        push(&mut jobs, "report".into(), Task::Report, all, vec!["report"], 3.0);
        let video = video_format(cfg)?;
        Ok(Plan {
            in_dataset,
            video,
            ik_setup,
            subjects,
            jobs,
        })
    }

    /// The jobs a shard runs, in plan order: every `count`-th leaf (renders,
    /// baselines) and what they need; shard 1 also takes what no leaf
    /// needs. Without a shard: everything.
    pub fn select(&self, shard: Option<Shard>) -> Vec<usize> {
        let Some(sh) = shard else {
            return (0..self.jobs.len()).collect();
        };
        let mut take = vec![false; self.jobs.len()];
        let mut needed = vec![false; self.jobs.len()];
        let leaves: Vec<usize> = (0..self.jobs.len()).filter(|&j| self.jobs[j].task.is_leaf()).collect();
        fn mark(plan: &Plan, j: usize, v: &mut [bool]) {
            if !v[j] {
                v[j] = true;
                for &d in &plan.jobs[j].deps {
                    mark(plan, d, v);
                }
            }
        }
        for (n, &l) in leaves.iter().enumerate() {
            mark(self, l, &mut needed);
            if n % sh.count == sh.index {
                mark(self, l, &mut take);
            }
        }
        if sh.index == 0 {
            for (j, &n) in needed.iter().enumerate() {
                if !n && !self.jobs[j].task.reads_all() {
                    mark(self, j, &mut take);
                }
            }
        }
        (0..self.jobs.len())
            .filter(|&j| take[j] && !self.jobs[j].task.reads_all())
            .collect()
    }

    /// `--dry-run`'s table: jobs and estimated cost per stage.
    pub fn describe(&self, cfg: &PipelineConfig, selected: &[usize], shard: Option<Shard>) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "plan: {} subjects, {} jobs{}",
            self.subjects.len(),
            self.jobs.len(),
            match shard {
                Some(sh) => format!(", shard {}/{} runs {}", sh.index + 1, sh.count, selected.len()),
                None => String::new(),
            }
        );
        let _ = writeln!(s, "{:<28} {:>6} {:>10} {:>12}", "stage", "jobs", "images", "est. time");
        let mut stages: Vec<&str> = Vec::new();
        for &j in selected {
            let st = self.jobs[j].task.stage();
            if !stages.contains(&st) {
                stages.push(st);
            }
        }
        let (mut total, mut images) = (0.0, 0.0);
        for st in stages {
            let js: Vec<&Job> = selected
                .iter()
                .map(|&j| &self.jobs[j])
                .filter(|j| j.task.stage() == st)
                .collect();
            let c: f64 = js.iter().map(|j| j.cost).sum();
            let im: f64 = js.iter().map(|j| j.images).sum();
            total += c;
            images += im;
            let _ = writeln!(s, "{:<28} {:>6} {:>10.0} {:>12}", st, js.len(), im, hms(c));
        }
        let _ = writeln!(
            s,
            "{:<28} {:>6} {:>10.0} {:>12}",
            "total",
            selected.len(),
            images,
            hms(total)
        );
        let px = cfg.cameras.width as f64 * cfg.cameras.height as f64;
        let _ = writeln!(
            s,
            "set-ups rendered: {}; {}×{} at {} fps; outputs {} (frames as {})",
            cfg.stage3.setup_list(true),
            cfg.cameras.width,
            cfg.cameras.height,
            cfg.cameras.fps,
            cfg.stage3.outputs.join(","),
            self.video
        );
        let _ = writeln!(
            s,
            "estimates assume this project's 2-core lavapipe machine ({} images/s at 1920×1080{}, \
             scaled by pixel count); a GPU host renders faster. Disk for the images: about {} as PNG, {} as MP4{}; \
             labels and stage outputs about {}.",
            match cfg.cameras.tracking {
                Some(_) => TRACKING_IMAGES_PER_SECOND_1080P,
                None => IMAGES_PER_SECOND_1080P,
            },
            if cfg.cameras.tracking.is_some() {
                " with tracking cameras, the scene drawn every frame"
            } else {
                ""
            },
            bytes(images * px * PNG_BYTES_PER_PIXEL),
            bytes(images * px * MP4_BYTES_PER_PIXEL),
            match output_costs(&cfg.stage3.outputs).1 {
                b if b > 0.0 => format!(", plus {} for depth and masks", bytes(images * px * b)),
                _ => String::new(),
            },
            bytes(
                self.subjects.iter().map(|s| s.frames as f64).sum::<f64>()
                    * cfg.label_setups().len().max(1) as f64
                    * LABEL_BYTES_PER_FRAME_AND_SETUP
            )
        );
        s
    }
}

/// Bytes per image pixel, measured at 1920×1080 on the default rink and
/// skater: 284 PNG frames of set-up 1 (8-bit RGBA, 0.038 B/px) and the 12
/// H.264 videos of a 2-trial render (1,528 frames, 7.7e-4 B/px).
const PNG_BYTES_PER_PIXEL: f64 = 0.038;
const MP4_BYTES_PER_PIXEL: f64 = 7.7e-4;

/// What each optional per-frame output adds per image at 1920×1080: seconds
/// and bytes per pixel, measured on the demo's P1 (`odah render --setup 1
/// --trial T01_normal_one_arm --rig 5 --outputs png,X`, 102 images, against
/// `png` alone in the same session): the EXRs are ZIP-compressed f32 (the
/// depth 273 KB a frame, the flow's two channels 1.4 MB), the 16-bit PNG
/// 65 KB; the mask draws the frame again at one sample; the boxes read the
/// skinned vertices back once per batch.
const OUTPUT_COSTS_1080P: [(&str, f64, f64); 5] = [
    ("depth", 0.026, 0.13),
    ("depth16", 0.011, 0.031),
    ("seg", 0.016, 0.0078),
    ("bbox", 0.000_5, 0.0),
    // `odah bench render`'s flow row.
    ("flow", 0.104, 0.70),
];

/// What vignetting and noise add per 1080p image (`odah bench render`'s
/// row, s).
const DEVELOP_SECONDS_1080P: f64 = 0.061;

/// Seconds per 1080p image the capture effects add besides the blur's
/// extra draws.
fn capture_cost(c: &crate::render::capture::Capture) -> f64 {
    if c.develops() {
        DEVELOP_SECONDS_1080P
    } else {
        0.0
    }
}

/// Frames drawn per image: the exposure's instants with motion blur.
fn capture_draws(c: &crate::render::capture::Capture) -> f64 {
    if c.blurs() {
        c.blur_samples as f64
    } else {
        1.0
    }
}

/// Seconds per 1080p image and bytes per pixel that `outputs` add.
fn output_costs(outputs: &[String]) -> (f64, f64) {
    OUTPUT_COSTS_1080P
        .iter()
        .filter(|(n, _, _)| outputs.iter().any(|o| o == n))
        .fold((0.0, 0.0), |(t, b), (_, dt, db)| (t + dt, b + db))
}
/// The method's whole study without videos came to 1,765 MB for 41,852
/// fitted frames labelled for 4 set-ups.
const LABEL_BYTES_PER_FRAME_AND_SETUP: f64 = 10.5e3;

fn bytes(b: f64) -> String {
    if b >= 1e9 {
        format!("{:.1} GB", b / 1e9)
    } else {
        format!("{:.0} MB", b / 1e6)
    }
}

/// Seconds as `1h02m03s`.
pub fn hms(s: f64) -> String {
    let s = s.round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m{:02}s", s / 3600, s / 60 % 60, s % 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

/// The subject's model for IK and the fit: stage 1's systematically
/// corrected one when the correction is on, else the scaled one.
pub fn subject_model(cfg: &PipelineConfig, out: &Path, id: &str) -> PathBuf {
    if cfg.stage1.systematic {
        out.join(format!("stage1/{id}/clean/{id}_corrected.osim"))
    } else {
        out.join(format!("stage1/{id}/model/{id}_scaled.osim"))
    }
}

/// The kept trials of a subject's selection (the IK motions, in order).
pub fn kept_motions(ik_dir: &Path) -> Result<Vec<PathBuf>> {
    let p = ik_dir.join("selection.json");
    let b = std::fs::read(&p).map_err(|e| Error::io(&p, e))?;
    let v: serde_json::Value = serde_json::from_slice(&b).map_err(|e| Error::format(&p, e.to_string()))?;
    let trials = v["trials"]
        .as_array()
        .ok_or_else(|| Error::format(&p, "no \"trials\" list"))?;
    Ok(trials
        .iter()
        .filter(|t| t["decision"]["passed"].as_bool() == Some(true))
        .filter_map(|t| t["trial"].as_str())
        .filter_map(|t| {
            Path::new(t)
                .file_stem()
                .map(|s| ik_dir.join(format!("{}.mot", s.to_string_lossy())))
        })
        .collect())
}

/// The fitted trials' names (fit.json), empty when the subject kept none.
pub fn fitted_trials(fit_dir: &Path) -> Result<Vec<String>> {
    let p = fit_dir.join("fit.json");
    if !p.exists() {
        return Ok(Vec::new());
    }
    let b = std::fs::read(&p).map_err(|e| Error::io(&p, e))?;
    let s: crate::fit::output::SubjectOutput =
        serde_json::from_slice(&b).map_err(|e| Error::format(&p, e.to_string()))?;
    // Trial names become output file names (the baseline's `<trial>.mot`).
    if let Some(t) = s.trials.iter().find(|t| !crate::formats::plain_name(&t.trial)) {
        return Err(Error::format(
            &p,
            format!("trial name '{}' is not a plain file name", t.trial),
        ));
    }
    Ok(s.trials.into_iter().map(|t| t.trial).collect())
}

/// Runs one job; returns a line for the log.
pub fn execute(plan: &Plan, job: &Job, cfg: &PipelineConfig, out: &Path, ctx: &ContextOptions) -> Result<String> {
    match &job.task {
        Task::Synth => {
            let s = cfg.study.synthetic.as_ref().expect("synthetic study");
            let st = crate::synth::study::write_study(s, &out.join("input"))?;
            Ok(format!("{} skaters, {} trials", st.skaters.len(), st.trials.len()))
        }
        Task::Scale(k) => run_scale(plan, out, *k),
        Task::Clean(k) => run_clean(plan, cfg, out, *k),
        Task::Select(k) => run_select(plan, cfg, out, ctx, *k),
        Task::Fit(k) => run_fit(plan, cfg, out, ctx, *k),
        Task::Labels(k) => run_labels(plan, cfg, out, *k),
        Task::Render(k, st) => run_render(plan, cfg, out, ctx, *k, *st),
        Task::Baseline(k, st) => run_baseline(plan, cfg, out, *k, *st),
        Task::Eval => {
            let items = eval_items(plan, cfg, out)?;
            if items.is_empty() {
                return Ok("nothing to evaluate".into());
            }
            let r = crate::evaluation::evaluate(&items)?;
            r.write(&out.join("stage4/eval"))?;
            Ok(format!("{} trial estimates scored", r.trials.len()))
        }
        Task::Report => {
            crate::pipeline::report::write(plan, cfg, out)?;
            Ok("report/report.md".into())
        }
    }
}

/// The study folder the plan's input paths live in: `input/` of the
/// dataset for a synthetic study, else the folder holding `ik_setup.xml`.
fn study_root(plan: &Plan, out: &Path) -> Option<PathBuf> {
    plan.path(out, &plan.ik_setup).parent().map(Path::to_path_buf)
}

/// The baseline outputs paired with their truths.
pub fn eval_items(plan: &Plan, cfg: &PipelineConfig, out: &Path) -> Result<Vec<crate::evaluation::EvalItem>> {
    let mut items = Vec::new();
    for s in &plan.subjects {
        let trials = fitted_trials(&out.join(format!("stage2/{}", s.id)))?;
        for st in cfg.baseline_setups() {
            for &noise in &cfg.baseline.noise_px {
                for t in &trials {
                    let pred = out.join(format!("stage4/baseline/{}/setup{st}/noise{noise}px/{t}.mot", s.id));
                    if !pred.exists() {
                        continue;
                    }
                    items.push(crate::evaluation::EvalItem {
                        pred,
                        truth: out.join(format!("stage1/{}/ik/{t}.mot", s.id)),
                        setup: Some(st),
                        variant: format!("noise {noise} px"),
                        subject: s.id.clone(),
                        trial: t.clone(),
                    });
                }
            }
        }
    }
    Ok(items)
}

/// Stage 1: the subject's ScaleTool setup, every output inside the dataset.
fn run_scale(plan: &Plan, out: &Path, k: usize) -> Result<String> {
    let s = &plan.subjects[k];
    let d = out.join(format!("stage1/{}/model", s.id));
    std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
    let r = crate::kinematics::scale::run(
        &plan.path(out, &s.scale_setup),
        &crate::kinematics::scale::ScaleConfig {
            model: None,
            static_trial: Some(plan.path(out, &s.static_trc)),
            out: Some(d.join(format!("{}_scaled.osim", s.id))),
            scale_file: Some(d.join(format!("{}_scale_set.xml", s.id))),
            static_motion: Some(d.join(format!("{}_static.mot", s.id))),
            only_these_outputs: true,
        },
    )?;
    Ok(r.headline())
}

/// Stage 1: each trial cleaned, then (when on) the systematic marker-offset correction over all of them.
fn run_clean(plan: &Plan, cfg: &PipelineConfig, out: &Path, k: usize) -> Result<String> {
    let s = &plan.subjects[k];
    let d = out.join(format!("stage1/{}/clean", s.id));
    std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
    let ccfg = match &cfg.stage1.clean {
        Some(p) => crate::kinematics::clean::CleanConfig::read(p)?,
        None => Default::default(),
    };
    let static_trc = plan.path(out, &s.static_trc);
    let trials = if plan.in_dataset {
        list_trcs(static_trc.parent().unwrap_or(out), &static_trc)?
    } else {
        s.trials.clone()
    };
    let mut cleaned = Vec::with_capacity(trials.len());
    for t in &trials {
        let name = t.file_name().unwrap_or_default();
        let dst = d.join(name);
        let mut r = crate::kinematics::clean::run(t, &dst, &ccfg)?;
        // The input as the study names it (relative to the study
        // folder), so the report does not depend on where the
        // dataset is written.
        r.input = match study_root(plan, out) {
            Some(root) => t
                .strip_prefix(&root)
                .map(Path::to_path_buf)
                .unwrap_or_else(|_| t.clone()),
            None => t.clone(),
        };
        r.output = PathBuf::from(name);
        crate::formats::write_json(&r, &dst.with_extension("json"))?;
        cleaned.push(dst);
    }
    if !cfg.stage1.systematic {
        return Ok(format!("{} trials", trials.len()));
    }
    if cleaned.is_empty() {
        // Nothing to correct over: the model stays as scaled.
        let model = out.join(format!("stage1/{}/model/{}_scaled.osim", s.id, s.id));
        let m = crate::formats::osim::read_osim(&model)?;
        crate::formats::osim::write_osim(&m, &d.join(format!("{}_corrected.osim", s.id)))?;
        return Ok("no dynamic trials".into());
    }
    let sys = match &cfg.stage1.systematic_config {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
            serde_json::from_str(&text).map_err(|e| Error::format(p, e.to_string()))?
        }
        None => crate::kinematics::clean::systematic::SystematicConfig::default(),
    };
    let model = crate::formats::osim::read_osim(&out.join(format!("stage1/{}/model/{}_scaled.osim", s.id, s.id)))?;
    let tasks = crate::kinematics::ik::setup::IkSetup::read(&plan.path(out, &plan.ik_setup))?.tasks;
    // Read back from the files, not kept from cleaning: the
    // correction must see the trials exactly as the select job's IK
    // will (as written, at the file's precision).
    let trcs = cleaned
        .iter()
        .map(|p| crate::formats::trc::read_trc(p))
        .collect::<Result<Vec<_>>>()?;
    let (corrected, report) = crate::kinematics::clean::systematic::correct_subject(
        &model,
        &trcs,
        &tasks,
        &sys,
        &crate::solve::LmSettings::default(),
    )?;
    crate::formats::osim::write_osim(&corrected, &d.join(format!("{}_corrected.osim", s.id)))?;
    crate::formats::write_json(&report, &d.join("systematic.json"))?;
    Ok(format!(
        "{} trials; systematic correction moved {}",
        trials.len(),
        if report.moved.is_empty() {
            "no marker".to_string()
        } else {
            report
                .moved
                .iter()
                .map(|m| format!("{} {:.1} mm", m.name, m.distance * 1e3))
                .collect::<Vec<_>>()
                .join(", ")
        }
    ))
}

/// Stage 1: IK and selection of the cleaned trials.
fn run_select(plan: &Plan, cfg: &PipelineConfig, out: &Path, ctx: &ContextOptions, k: usize) -> Result<String> {
    let s = &plan.subjects[k];
    let clean = out.join(format!("stage1/{}/clean", s.id));
    let mut trcs: Vec<PathBuf> = std::fs::read_dir(&clean)
        .map_err(|e| Error::io(&clean, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "trc"))
        .collect();
    trcs.sort();
    if trcs.is_empty() {
        // A subject with only a static trial: an empty selection, so
        // the later stages see "no kept trials" rather than an error.
        let d = out.join(format!("stage1/{}/ik", s.id));
        std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
        let sel = crate::kinematics::select::Selection {
            criteria: Default::default(),
            trials: Vec::new(),
        };
        crate::kinematics::select::write_outputs(&sel, &d)?;
        return Ok("no dynamic trials".into());
    }
    let criteria = match &cfg.stage1.limits {
        Some(p) => crate::kinematics::select::read_criteria(p)?,
        None => Default::default(),
    };
    let sel = crate::kinematics::select::run(
        &subject_model(cfg, out, &s.id),
        Some(&plan.path(out, &plan.ik_setup)),
        &trcs,
        &out.join(format!("stage1/{}/ik", s.id)),
        criteria,
        cfg.stage1.gpu.then_some(ctx),
    )?;
    Ok(format!("kept {} of {}", sel.kept(), sel.trials.len()))
}

/// Stage 2: the body fitted to the kept trials.
fn run_fit(plan: &Plan, cfg: &PipelineConfig, out: &Path, ctx: &ContextOptions, k: usize) -> Result<String> {
    let s = &plan.subjects[k];
    let d = out.join(format!("stage2/{}", s.id));
    let motions = kept_motions(&out.join(format!("stage1/{}/ik", s.id)))?;
    std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
    if motions.is_empty() {
        crate::formats::atomic_write(&d.join("NO_TRIALS.txt"), |w| {
            std::io::Write::write_all(w, b"stage 1 kept no trial of this subject; nothing to fit\n")
        })?;
        return Ok("no kept trials".into());
    }
    let r = crate::fit::stage::run(&crate::fit::stage::FitConfig {
        model: subject_model(cfg, out, &s.id),
        motions,
        static_trc: Some(plan.path(out, &s.static_trc)),
        body: cfg.stage2.body.clone(),
        layout: None,
        out: d,
        cpu: false,
        settings: crate::fit::FitSettings {
            iterations: cfg.stage2.iterations,
            ..Default::default()
        },
        mesh: false,
        stature: None,
        distance_from_skin: cfg.stage2.distance_from_skin,
        ik_setup: Some(plan.path(out, &plan.ik_setup)),
        joint_offsets: true,
        ctx: ctx.clone(),
    })?;
    Ok(format!(
        "{} trials, eq. 3 markers {:.1} mm, joints {:.1} mm",
        r.trials.len(),
        r.participant_marker_error_m * 1e3,
        r.participant_joint_error_m * 1e3
    ))
}

/// Stage 3: cameras and 2D labels of every set-up used.
fn run_labels(plan: &Plan, cfg: &PipelineConfig, out: &Path, k: usize) -> Result<String> {
    let s = &plan.subjects[k];
    let fit = out.join(format!("stage2/{}", s.id));
    if fitted_trials(&fit)?.is_empty() {
        return Ok("no fitted trials".into());
    }
    let r = crate::render::labels::run(&crate::render::labels::CamerasConfig {
        fit,
        setups: cfg.label_setups(),
        config: cfg.cameras.clone(),
        out: out.join(format!("stage3/{}/labels", s.id)),
    })?;
    Ok(r.videos
        .iter()
        .map(|(s, n)| format!("set-up {s}: {n} rigs"))
        .collect::<Vec<_>>()
        .join(", "))
}

/// Stage 3: the subject through one set-up's rigs.
fn run_render(plan: &Plan, cfg: &PipelineConfig, out: &Path, ctx: &ContextOptions, k: usize, st: u8) -> Result<String> {
    let s = &plan.subjects[k];
    let fit = out.join(format!("stage2/{}", s.id));
    if fitted_trials(&fit)?.is_empty() {
        return Ok("no fitted trials".into());
    }
    let o = &cfg.stage3.outputs;
    let has = |x: &str| o.iter().any(|y| y == x);
    let mp4 = plan.video.contains("mp4");
    if mp4 && !crate::render::video::ffmpeg_available() {
        return Err(Error::Invalid(
            "this dataset's plan writes MP4 (its first run had ffmpeg); install ffmpeg (apt-get install ffmpeg)".into(),
        ));
    }
    let r = crate::render::video::run(&crate::render::video::RenderConfig {
        fit,
        setup: st,
        config: cfg.cameras.clone(),
        trial: None,
        rig: None,
        frames: cfg.stage3.frames.map(|[a, b]| (a, b)),
        msaa: cfg.stage3.msaa,
        seed: cfg.stage3.seed,
        features: crate::render::Features::parse(&cfg.stage3.look)?,
        texture: cfg.stage3.texture.clone(),
        png: plan.video.contains("png"),
        mp4,
        ffmpeg: "ffmpeg".into(),
        two_view: cfg.stage3.two_view.then(|| out.join("stage3/two_view")),
        seg: has("seg"),
        depth: has("depth"),
        depth16: has("depth16"),
        bbox: has("bbox"),
        flow: has("flow"),
        capture: cfg.stage3.capture.clone(),
        out: out.join(format!("stage3/{}/video", s.id)),
        ctx: ctx.clone(),
    })?;
    Ok(format!(
        "{} videos, {} images, {:.1} s render + {:.1} s write",
        r.videos, r.images, r.render_seconds, r.write_seconds
    ))
}

/// Stage 4: the baseline estimator at every noise level.
fn run_baseline(plan: &Plan, cfg: &PipelineConfig, out: &Path, k: usize, st: u8) -> Result<String> {
    let s = &plan.subjects[k];
    let trials = fitted_trials(&out.join(format!("stage2/{}", s.id)))?;
    let model = subject_model(cfg, out, &s.id);
    // With occlusion, the rendered rigs: their labels come with the
    // depth buffer's visibility.
    let labels = if cfg.baseline.occlusion {
        out.join(format!("stage3/{}/video", s.id))
    } else {
        out.join(format!("stage3/{}/labels", s.id))
    };
    let mut n = 0;
    for &noise in &cfg.baseline.noise_px {
        let o = out.join(format!("stage4/baseline/{}/setup{st}/noise{noise}px", s.id));
        for t in &trials {
            let det = crate::evaluation::baseline::Detections {
                noise_px: noise,
                drop: cfg.baseline.drop,
                seed: cfg.baseline.seed,
            };
            if crate::evaluation::baseline::run_trial(
                &labels,
                t,
                st,
                &model,
                Some(&plan.path(out, &plan.ik_setup)),
                &det,
                &o,
            )?
            .is_some()
            {
                n += 1;
            }
        }
    }
    Ok(format!("{n} trial estimates"))
}

/// The subjects a synthetic study will have, before it is generated.
fn synthetic_subjects(s: &crate::synth::study::StudyConfig) -> Vec<SubjectInput> {
    let per = s.trials.div_ceil(s.skaters.max(1));
    let frames_per_trial = (s.length / 10.5 * s.rate).round() as usize;
    (1..=s.skaters)
        .map(|k| {
            let id = format!("P{k}");
            SubjectInput {
                scale_setup: PathBuf::from(format!("input/{id}/{id}_scale_setup.xml")),
                static_trc: PathBuf::from(format!("input/{id}/{id}_static.trc")),
                trials: Vec::new(),
                frames: per * frames_per_trial,
                id,
            }
        })
        .collect()
}

/// The subjects of a study folder (each folder S with S_scale_setup.xml
/// and S_static.trc; its other .trc files are the trials) and its IK setup.
fn study_subjects(dir: &Path) -> Result<(PathBuf, Vec<SubjectInput>)> {
    let dir = std::fs::canonicalize(dir).map_err(|e| Error::io(dir, e))?;
    let ik = dir.join("ik_setup.xml");
    if !ik.is_file() {
        return Err(Error::Invalid(format!(
            "{}: no ik_setup.xml (the study's IK task set) in the study folder",
            dir.display()
        )));
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| Error::io(&dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    entries.sort();
    let mut subjects = Vec::new();
    for d in entries {
        let id = d.file_name().unwrap_or_default().to_string_lossy().into_owned();
        let setup = d.join(format!("{id}_scale_setup.xml"));
        if !setup.is_file() {
            continue;
        }
        let static_trc = d.join(format!("{id}_static.trc"));
        if !static_trc.is_file() {
            return Err(Error::Invalid(format!(
                "{}: subject {id} has a scale setup but no {id}_static.trc",
                d.display()
            )));
        }
        let trials = list_trcs(&d, &static_trc)?;
        // Stage 1 writes each trial's cleaning report as <trial>.json
        // beside the systematic correction's systematic.json.
        if let Some(t) = trials.iter().find(|t| t.file_stem().is_some_and(|n| n == "systematic")) {
            return Err(Error::Invalid(format!(
                "{}: a trial named 'systematic' would share its report with the systematic \
                 correction's systematic.json; rename the trial",
                t.display()
            )));
        }
        let mut frames = 0;
        for t in &trials {
            frames += crate::formats::trc::read_trc(t)?.num_frames();
        }
        subjects.push(SubjectInput {
            id,
            scale_setup: setup,
            static_trc,
            trials,
            frames,
        });
    }
    if subjects.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no subject folders (a folder S with S_scale_setup.xml and S_static.trc)",
            dir.display()
        )));
    }
    Ok((ik, subjects))
}

/// How renders store their frames, decided once with the plan: `png`, or
/// `mp4` where ffmpeg runs (or is asked for, and then must run).
fn video_format(cfg: &PipelineConfig) -> Result<String> {
    let o = &cfg.stage3.outputs;
    let has = |x: &str| o.iter().any(|y| y == x);
    let ff = crate::render::video::ffmpeg_available();
    if has("mp4") && !ff && !cfg.stage3.setups.is_empty() {
        return Err(Error::Invalid(
            "[stage3] outputs asks for mp4, which needs ffmpeg (apt-get install ffmpeg)".into(),
        ));
    }
    if cfg.stage3.two_view && !ff {
        return Err(Error::Invalid(
            "[stage3] two_view writes videos and needs ffmpeg (apt-get install ffmpeg)".into(),
        ));
    }
    let video = match (has("png"), has("mp4")) {
        (true, true) => "png,mp4",
        (true, false) => "png",
        (false, true) => "mp4",
        (false, false) if ff => "mp4",
        (false, false) => "png",
    }
    .to_string();
    Ok(video)
}
