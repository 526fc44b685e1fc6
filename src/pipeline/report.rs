//! The dataset report (`report/report.md` and its PNG plots): what went in,
//! what each stage measured (the method's Tables 1–4), the baseline's eq. 5
//! per set-up and noise level (Tables 5 and 6), and sample frames. It reads
//! only the dataset, so `odah merge` can write it after the shards.

use crate::formats::atomic_write;
use crate::pipeline::plan::{fitted_trials, Plan};
use crate::pipeline::PipelineConfig;
use crate::render::camera_setups::SETUP_NAMES;
use crate::{Error, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A grouped bar chart: `groups` along x, one bar per series in each.
pub struct BarChart<'a> {
    /// Title at the top.
    pub title: &'a str,
    /// Label of the y axis (units).
    pub y_label: &'a str,
    /// Group names along x.
    pub groups: Vec<String>,
    /// (series name, value per group; NaN = no bar).
    pub series: Vec<(String, Vec<f64>)>,
}

const PALETTE: [[u8; 3]; 6] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
];

fn text(img: &mut image::RgbImage, x: i64, y: i64, s: &str, color: [u8; 3], scale: i64) {
    use font8x8::UnicodeFonts;
    for (i, ch) in s.chars().enumerate() {
        let Some(g) = font8x8::BASIC_FONTS.get(ch) else {
            continue;
        };
        for (row, bits) in g.iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 1 {
                    for dy in 0..scale {
                        for dx in 0..scale {
                            let (px, py) = (x + (i as i64 * 8 + col) * scale + dx, y + row as i64 * scale + dy);
                            if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height() {
                                img.put_pixel(px as u32, py as u32, image::Rgb(color));
                            }
                        }
                    }
                }
            }
        }
    }
}

fn rect(img: &mut image::RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
    for y in y0.max(0)..y1.min(img.height() as i64) {
        for x in x0.max(0)..x1.min(img.width() as i64) {
            img.put_pixel(x as u32, y as u32, image::Rgb(c));
        }
    }
}

impl BarChart<'_> {
    /// Draws the chart (white background, value above each bar).
    pub fn draw(&self) -> image::RgbImage {
        let (w, h) = (960i64, 480i64);
        let mut img = image::RgbImage::from_pixel(w as u32, h as u32, image::Rgb([255, 255, 255]));
        let (l, r, t, b) = (80i64, 20i64, 50i64, 70i64);
        let max = self
            .series
            .iter()
            .flat_map(|s| s.1.iter().copied())
            .filter(|v| v.is_finite())
            .fold(0.0f64, f64::max);
        let top = nice_ceiling(max.max(1e-9));
        let black = [0, 0, 0];
        text(&mut img, l, 14, self.title, black, 2);
        // Axes and ticks.
        rect(&mut img, l, t, l + 1, h - b, black);
        rect(&mut img, l, h - b, w - r, h - b + 1, black);
        for k in 0..=4 {
            let v = top * k as f64 / 4.0;
            let y = h - b - ((h - b - t) as f64 * k as f64 / 4.0) as i64;
            rect(&mut img, l - 4, y, l, y + 1, black);
            if k > 0 {
                rect(&mut img, l + 1, y, w - r, y + 1, [225, 225, 225]);
            }
            let label = if top >= 10.0 {
                format!("{v:.0}")
            } else {
                format!("{v:.1}")
            };
            text(&mut img, l - 8 - 8 * label.len() as i64, y - 4, &label, black, 1);
        }
        text(&mut img, 4, t - 16, self.y_label, black, 1);
        let ng = self.groups.len().max(1) as i64;
        let ns = self.series.len().max(1) as i64;
        let gw = (w - l - r) / ng;
        let bw = ((gw - 16) / ns).clamp(2, 90);
        for (gi, g) in self.groups.iter().enumerate() {
            let gx = l + gi as i64 * gw + 8;
            for (si, (_, vals)) in self.series.iter().enumerate() {
                let v = vals.get(gi).copied().unwrap_or(f64::NAN);
                if !v.is_finite() {
                    continue;
                }
                let bh = ((h - b - t) as f64 * (v / top)).round() as i64;
                let x = gx + si as i64 * bw;
                rect(&mut img, x, h - b - bh, x + bw - 2, h - b, PALETTE[si % PALETTE.len()]);
                let s = fmt_value(v);
                if bw >= 8 * s.len() as i64 {
                    text(&mut img, x, h - b - bh - 10, &s, black, 1);
                }
            }
            let label: String = g.chars().take((gw / 8).max(1) as usize).collect();
            text(&mut img, gx, h - b + 8, &label, black, 1);
        }
        // Legend.
        let mut lx = l;
        for (si, (name, _)) in self.series.iter().enumerate() {
            rect(&mut img, lx, h - 28, lx + 12, h - 16, PALETTE[si % PALETTE.len()]);
            text(&mut img, lx + 16, h - 26, name, black, 1);
            lx += 16 + 8 * name.len() as i64 + 24;
        }
        img
    }

    /// Writes it as PNG.
    pub fn save(&self, path: &Path) -> Result<()> {
        let img = self.draw();
        atomic_write(path, |w| {
            image::DynamicImage::ImageRgb8(img)
                .write_to(w, image::ImageFormat::Png)
                .map_err(std::io::Error::other)
        })
    }
}

fn nice_ceiling(x: f64) -> f64 {
    let e = 10f64.powf(x.log10().floor());
    for m in [1.0, 2.0, 2.5, 5.0, 10.0] {
        if m * e >= x {
            return m * e;
        }
    }
    10.0 * e
}

fn fmt_value(v: f64) -> String {
    if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn read_text(p: &Path) -> Option<String> {
    std::fs::read_to_string(p).ok()
}

/// Tab-separated file → Markdown table (the first `cols` columns).
fn tsv_to_md(text: &str, cols: usize) -> String {
    let mut md = String::new();
    for (i, line) in text.lines().enumerate() {
        let cells: Vec<&str> = line.split('\t').take(cols).collect();
        let _ = writeln!(md, "| {} |", cells.join(" | "));
        if i == 0 {
            let _ = writeln!(md, "|{}", "---|".repeat(cells.len()));
        }
    }
    md
}

/// Writes `report/` for the dataset in `out`.
pub fn write(plan: &Plan, cfg: &PipelineConfig, out: &Path) -> Result<()> {
    let dir = out.join("report");
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let mut md = String::new();
    let _ = writeln!(md, "# ODAH-SpeedSkater dataset report\n");
    let _ = writeln!(
        md,
        "{} subjects; set-ups rendered: {}; cameras {}×{} at {} fps. Made by odah {} from `config.toml`; \
         every file is listed with its SHA-256 in `manifest.json`.\n",
        plan.subjects.len(),
        cfg.stage3.setup_list(false),
        cfg.cameras.width,
        cfg.cameras.height,
        cfg.cameras.fps,
        env!("CARGO_PKG_VERSION")
    );
    // Each subject's fitted trials, read once for the counts and the videos.
    let fitted_of = plan
        .subjects
        .iter()
        .map(|s| fitted_trials(&out.join(format!("stage2/{}", s.id))))
        .collect::<Result<Vec<_>>>()?;
    trials_section(&mut md, plan, out, &fitted_of)?;

    // Stage 1: Table 2 per subject.
    let _ = writeln!(md, "## Stage 1: marker RMSE and selection (the method's Table 2)\n");
    for s in &plan.subjects {
        if let Some(t) = read_text(&out.join(format!("stage1/{}/ik/selection.tsv", s.id))) {
            let _ = writeln!(md, "**{}** (RMSE in cm)\n\n{}", s.id, tsv_to_md(&t, 3));
        }
    }
    let mut plots = Vec::new();
    stage2_section(&mut md, &mut plots, plan, out, &dir)?;
    stage3_section(&mut md, &mut plots, (plan, cfg), out, &dir, &fitted_of)?;
    stage4_section(&mut md, &mut plots, cfg, out, &dir)?;
    // Sample frames: the first rendered PNG of each set-up, else the first
    // frame of its first MP4 (decoded by ffmpeg, bit-exact).
    let mut samples = Vec::new();
    for &st in &cfg.stage3.setups {
        let name = format!("sample_setup{st}.png");
        let dirs: Vec<PathBuf> = plan
            .subjects
            .iter()
            .zip(&fitted_of)
            .flat_map(|(s, fitted)| {
                let mut ts = fitted.clone();
                ts.sort();
                ts.into_iter()
                    .map(move |t| out.join(format!("stage3/{}/video/{t}/setup{st}", s.id)))
            })
            .collect();
        if let Some(p) = dirs.iter().find_map(|d| first_file(d, "png")) {
            let bytes = std::fs::read(&p).map_err(|e| Error::io(&p, e))?;
            atomic_write(&dir.join(&name), |w| std::io::Write::write_all(w, &bytes))?;
            samples.push((st, name, p.strip_prefix(out).unwrap_or(&p).display().to_string()));
        } else if let Some(p) = dirs.iter().find_map(|d| first_file(d, "mp4")) {
            // The same report on every host: no silent "no samples" where
            // ffmpeg happens to be missing.
            if !mp4_frame(&p, &dir.join(&name))? {
                return Err(Error::Invalid(
                    "the report's sample frames are decoded from the MP4 videos: install ffmpeg (apt-get install ffmpeg)"
                        .into(),
                ));
            }
            samples.push((st, name, p.strip_prefix(out).unwrap_or(&p).display().to_string()));
        }
    }
    // The index of every clip, for filtering the dataset.
    let clips = crate::pipeline::index::clips(out)?;
    crate::pipeline::index::write_csv(&dir.join("clips.csv"), &clips)?;
    crate::pipeline::index::write_sqlite(&dir.join("clips.sqlite"), &clips)?;
    let _ = writeln!(
        md,
        "## The clips\n\n{} clips (a camera of a rig each) in `clips.csv` and `clips.sqlite` (table `clips`): \
         subject, trial, speed class, arm condition, set-up, rig, camera and its kind, frames, the skater's \
         height in pixels, the share of markers seen, outfit and folders.\n",
        clips.len()
    );
    let _ = writeln!(md, "## Plots\n");
    for (f, caption) in &plots {
        let _ = writeln!(md, "![{caption}]({f})\n");
    }
    if !samples.is_empty() {
        let _ = writeln!(md, "## Sample frames\n");
        for (st, name, src) in &samples {
            let _ = writeln!(
                md,
                "Set-up {st} ({}), `{src}`:\n\n![set-up {st}]({name})\n",
                SETUP_NAMES[*st as usize - 1]
            );
        }
    } else if !cfg.stage3.setups.is_empty() {
        let _ = writeln!(md, "No sample frames: no rig saw a rendered frame.\n");
    }
    atomic_write(&dir.join("report.md"), |w| std::io::Write::write_all(w, md.as_bytes()))
}

/// The trials table: per subject the trials in, kept by stage 1 and fitted,
/// by speed and arm condition.
fn trials_section(md: &mut String, plan: &Plan, out: &Path, fitted_of: &[Vec<String>]) -> Result<()> {
    // Counts by speed and arm condition (the synthetic study records speed).
    let study: Option<serde_json::Value> =
        read_text(&out.join("input/study.json")).and_then(|t| serde_json::from_str(&t).ok());
    let _ = writeln!(md, "## Trials\n");
    let _ = writeln!(
        md,
        "| subject | trials in | kept (stage 1) | fitted | by speed | by arm condition |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|");
    let mut totals = (0, 0, 0);
    for (s, fitted) in plan.subjects.iter().zip(fitted_of) {
        let ik = out.join(format!("stage1/{}/ik", s.id));
        let sel: Option<serde_json::Value> =
            read_text(&ik.join("selection.json")).and_then(|t| serde_json::from_str(&t).ok());
        let n_in = sel
            .as_ref()
            .and_then(|v| v["trials"].as_array().map(|a| a.len()))
            .unwrap_or(0);
        let kept = crate::pipeline::plan::kept_motions(&ik).map(|v| v.len()).unwrap_or(0);
        let mut speed: Vec<(String, usize)> = Vec::new();
        let mut arms: Vec<(String, usize)> = Vec::new();
        for t in fitted {
            let sp = study
                .as_ref()
                .and_then(|st| {
                    st["trials"].as_array()?.iter().find(|r| {
                        r["skater"].as_str() == Some(&s.id)
                            && r["trc"].as_str().is_some_and(|p| p.ends_with(&format!("{t}.trc")))
                    })
                })
                .and_then(|r| r["speed"].as_str().map(str::to_string))
                .unwrap_or_else(|| "unknown".into());
            bump(&mut speed, sp);
            bump(&mut arms, crate::render::labels::arm_condition(t).to_string());
        }
        totals.0 += n_in;
        totals.1 += kept;
        totals.2 += fitted.len();
        let _ = writeln!(
            md,
            "| {} | {n_in} | {kept} | {} | {} | {} |",
            s.id,
            fitted.len(),
            counts(&speed),
            counts(&arms)
        );
    }
    let _ = writeln!(md, "| all | {} | {} | {} | | |\n", totals.0, totals.1, totals.2);
    Ok(())
}

/// Stage 2: eq. 3 per participant (Table 4) and per point (Table 3), and its chart.
fn stage2_section(
    md: &mut String,
    plots: &mut Vec<(&'static str, &'static str)>,
    plan: &Plan,
    out: &Path,
    dir: &Path,
) -> Result<()> {
    // Stage 2: Table 4 (eq. 3 per participant).
    let _ = writeln!(
        md,
        "## Stage 2: mesh spatial error, eq. 3 (the method's Tables 3 and 4)\n"
    );
    let _ = writeln!(
        md,
        "| subject | trials | markers (mm) | joint centres (mm) |\n|---|---|---|---|"
    );
    let mut fit_groups = Vec::new();
    let (mut fm, mut fj) = (Vec::new(), Vec::new());
    for s in &plan.subjects {
        let p = out.join(format!("stage2/{}/fit.json", s.id));
        let Some(t) = read_text(&p) else { continue };
        let f: crate::fit::output::SubjectOutput =
            serde_json::from_str(&t).map_err(|e| Error::format(&p, e.to_string()))?;
        let _ = writeln!(
            md,
            "| {} | {} | {:.1} | {:.1} |",
            s.id,
            f.trials.len(),
            f.participant_marker_error_m * 1e3,
            f.participant_joint_error_m * 1e3
        );
        fit_groups.push(s.id.clone());
        fm.push(f.participant_marker_error_m * 1e3);
        fj.push(f.participant_joint_error_m * 1e3);
    }
    // Table 3, compact: each point's error averaged over a subject's trials.
    let mut points: Vec<(String, Vec<Option<f64>>)> = Vec::new();
    let mut subjects_t3 = Vec::new();
    for s in &plan.subjects {
        let Some(t) = read_text(&out.join(format!("stage2/{}/spatial_errors.csv", s.id))) else {
            continue;
        };
        let col = subjects_t3.len();
        subjects_t3.push(s.id.clone());
        for line in t.lines().skip(1) {
            let cells: Vec<&str> = line.split(',').collect();
            let (Some(name), Some(kind), Some(mean)) = (cells.first(), cells.get(1), cells.last()) else {
                continue;
            };
            let key = format!("{name} ({kind})");
            let i = match points.iter().position(|p| p.0 == key) {
                Some(i) => i,
                None => {
                    points.push((key, Vec::new()));
                    points.len() - 1
                }
            };
            points[i].1.resize(col + 1, None);
            points[i].1[col] = mean.parse::<f64>().ok();
        }
    }
    if !subjects_t3.is_empty() {
        let _ = writeln!(
            md,
            "\nPer point, mean over each subject's trials (mm; the method's Table 3; per trial in \
             `stage2/<subject>/spatial_errors.csv`):\n"
        );
        let _ = writeln!(md, "| point | {} |", subjects_t3.join(" | "));
        let _ = writeln!(md, "|---|{}", "---|".repeat(subjects_t3.len()));
        for (name, v) in &points {
            let _ = write!(md, "| {name} |");
            for k in 0..subjects_t3.len() {
                match v.get(k).copied().flatten() {
                    Some(x) => {
                        let _ = write!(md, " {:.1} |", x * 1e3);
                    }
                    None => md.push_str(" - |"),
                }
            }
            md.push('\n');
        }
        md.push('\n');
    }
    if !fit_groups.is_empty() {
        BarChart {
            title: "Stage 2: eq. 3 per subject",
            y_label: "mm",
            groups: fit_groups,
            series: vec![("markers".into(), fm), ("joint centres".into(), fj)],
        }
        .save(&dir.join("fit_error.png"))?;
        plots.push(("fit_error.png", "eq. 3 per subject"));
    }
    Ok(())
}

/// Stage 3: eq. 4 per subject and set-up (Table 1), its chart, and the videos per set-up.
fn stage3_section(
    md: &mut String,
    plots: &mut Vec<(&'static str, &'static str)>,
    (plan, cfg): (&Plan, &PipelineConfig),
    out: &Path,
    dir: &Path,
    fitted_of: &[Vec<String>],
) -> Result<()> {
    // Stage 3: Table 1 per subject and the videos.
    let _ = writeln!(md, "## Stage 3: pixel error, eq. 4 (the method's Table 1)\n");
    let label_setups = cfg.label_setups();
    let mut px_series: Vec<(String, Vec<f64>)> = Vec::new();
    for s in &plan.subjects {
        let Some(t) = read_text(&out.join(format!("stage3/{}/labels/pixel_errors.tsv", s.id))) else {
            continue;
        };
        let _ = writeln!(md, "**{}** (px)\n\n{}", s.id, tsv_to_md(&t, 1 + label_setups.len()));
        if let Some(mean) = t.lines().find(|l| l.starts_with("mean")) {
            let v: Vec<f64> = mean
                .split('\t')
                .skip(1)
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect();
            px_series.push((s.id.clone(), v));
        }
    }
    if !px_series.is_empty() {
        BarChart {
            title: "Stage 3: eq. 4 per set-up",
            y_label: "px",
            groups: label_setups.iter().map(|s| format!("set-up {s}")).collect(),
            series: px_series,
        }
        .save(&dir.join("pixel_error.png"))?;
        plots.push(("pixel_error.png", "eq. 4 per set-up and subject"));
    }
    let _ = writeln!(md, "| set-up | videos (rig spans) | camera videos |\n|---|---|---|");
    for &st in &cfg.stage3.setups {
        let mut rigs = 0;
        for (s, fitted) in plan.subjects.iter().zip(fitted_of) {
            for t in fitted {
                rigs +=
                    crate::evaluation::baseline::rig_dirs(&out.join(format!("stage3/{}/video", s.id)), t, st)?.len();
            }
        }
        let _ = writeln!(
            md,
            "| {st}: {} | {rigs} | {} |",
            SETUP_NAMES[st as usize - 1],
            rigs * crate::pipeline::plan::cameras_in(st)
        );
    }
    md.push('\n');
    Ok(())
}

/// Stage 4: the baseline's eq. 5 tables (Tables 5 and 6) and its chart.
fn stage4_section(
    md: &mut String,
    plots: &mut Vec<(&'static str, &'static str)>,
    cfg: &PipelineConfig,
    out: &Path,
    dir: &Path,
) -> Result<()> {
    // Stage 4.
    if let Some(t) = read_text(&out.join("stage4/eval/mae.md")) {
        let _ = writeln!(
            md,
            "## Stage 4: the baseline estimator, eq. 5 (the method's Tables 5 and 6)\n\n\
             Annotated 2D markers with Gaussian noise (σ per column){}, triangulated over each set-up's views and \
             solved with stage 1's IK; scored against stage 1's angles.\n\n{t}",
            if cfg.baseline.drop > 0.0 {
                format!(", {:.0}% of detections dropped", cfg.baseline.drop * 100.0)
            } else {
                String::new()
            }
        );
        let p = out.join("stage4/eval/mae.json");
        if let Some(j) = read_text(&p).and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok()) {
            let setups = cfg.baseline_setups();
            let mut series = Vec::new();
            for &n in &cfg.baseline.noise_px {
                let v = setups
                    .iter()
                    .map(|&s| {
                        j["groups"]
                            .as_array()
                            .and_then(|g| {
                                g.iter().find(|x| {
                                    x["setup"].as_u64() == Some(s as u64)
                                        && x["condition"] == "all"
                                        && x["variant"].as_str() == Some(&format!("noise {n} px"))
                                })
                            })
                            .and_then(|x| x["mean_deg"].as_f64())
                            .unwrap_or(f64::NAN)
                    })
                    .collect();
                series.push((format!("{n} px"), v));
            }
            BarChart {
                title: "Stage 4: baseline MAE per set-up",
                y_label: "degrees",
                groups: setups.iter().map(|s| format!("set-up {s}")).collect(),
                series,
            }
            .save(&dir.join("baseline_mae.png"))?;
            plots.push(("baseline_mae.png", "baseline MAE per set-up and noise"));
        }
    }
    Ok(())
}

fn bump(v: &mut Vec<(String, usize)>, k: String) {
    match v.iter_mut().find(|x| x.0 == k) {
        Some(x) => x.1 += 1,
        None => v.push((k, 1)),
    }
}

fn counts(v: &[(String, usize)]) -> String {
    v.iter().map(|(k, n)| format!("{k} {n}")).collect::<Vec<_>>().join(", ")
}

fn first_file(dir: &Path, ext: &str) -> Option<PathBuf> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    for e in entries {
        if e.is_dir() {
            if let Some(p) = first_file(&e, ext) {
                return Some(p);
            }
        } else if e.extension().is_some_and(|x| x == ext)
            && !e.file_name().is_some_and(|n| n.to_string_lossy().ends_with("_seg.png"))
        {
            return Some(e);
        }
    }
    None
}

/// The first frame of a video as PNG (like the first PNG of a PNG render), through ffmpeg; false without ffmpeg.
fn mp4_frame(video: &Path, png: &Path) -> Result<bool> {
    if !crate::render::video::ffmpeg_available() {
        return Ok(false);
    }
    let tmp = png.with_file_name(format!(
        ".{}.tmp{}.png",
        png.file_name().unwrap_or_default().to_string_lossy(),
        std::process::id()
    ));
    let status = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-i"])
        .arg(video)
        .args(["-frames:v", "1", "-fflags", "+bitexact", "-flags:v", "+bitexact"])
        .arg(&tmp)
        .status()
        .map_err(|e| Error::io(video, e))?;
    if !status.success() || !tmp.exists() {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::Invalid(format!(
            "ffmpeg could not decode a frame of {}",
            video.display()
        )));
    }
    std::fs::rename(&tmp, png).map_err(|e| Error::io(png, e))?;
    Ok(true)
}
