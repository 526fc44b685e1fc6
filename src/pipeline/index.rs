//! The dataset's index: one row per clip (one camera's video of one rig),
//! so that a user picks clips by subject, speed, arm condition, set-up,
//! camera kind, the skater's size in the image, visibility or outfit
//! without opening a clip's files. Written as CSV and as an SQLite database
//! (table `clips`, the same columns), which pandas, R, DuckDB and any SQL
//! client read.

use crate::formats::atomic_write;
use crate::formats::npy::{Array, Npz};
use crate::render::labels::arm_condition;
use crate::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// One clip: a camera of a rig over the rig's frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    /// Subject (the stage-3 folder).
    pub subject: String,
    /// Trial.
    pub trial: String,
    /// The trial's speed class where its name says it (the synthetic
    /// study's slow / normal / medium / fast), else empty.
    pub speed_class: String,
    /// The method's arm condition, from the trial's name.
    pub arm_condition: String,
    /// Camera set-up (1–4).
    pub setup: u8,
    /// The rig's folder (`rigKK` or `trackKK`).
    pub rig: String,
    /// The camera's name in the rig (L, R, F, a–d).
    pub camera: String,
    /// `static` or `tracking`.
    pub camera_kind: String,
    /// First trial frame of the clip.
    pub first_frame: usize,
    /// Frames at the camera rate.
    pub frames: usize,
    /// Frames per second.
    pub fps: f64,
    /// The skater's height in the image over the clip (px, mean and
    /// smallest): the vertical extent of the OpenSim markers and joint
    /// centres, so a little less than the body's.
    pub skater_height_px: [f64; 2],
    /// Share of the OpenSim markers the render's depth buffer shows seen
    /// over the rendered frames; absent where the rig was not rendered.
    pub visible_share: Option<f64>,
    /// The skater's suit design as rendered; absent where not rendered.
    pub outfit: Option<String>,
    /// Skin tone index as rendered.
    pub skin_tone: Option<i64>,
    /// The rig's label folder, relative to the dataset.
    pub labels: String,
    /// The rig's render folder, relative to the dataset, where rendered.
    pub video: Option<String>,
}

/// The speed class a trial's name carries, if any.
fn speed_class(trial: &str) -> &'static str {
    trial
        .split(['_', '-'])
        .find_map(|w| ["slow", "normal", "medium", "fast"].into_iter().find(|c| *c == w))
        .unwrap_or("")
}

fn json(path: &Path) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::format(path, e.to_string()))
}

fn sorted_dirs(d: &Path) -> Result<Vec<PathBuf>> {
    if !d.is_dir() {
        return Ok(Vec::new());
    }
    let mut v: Vec<PathBuf> = std::fs::read_dir(d)
        .map_err(|e| Error::io(d, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    Ok(v)
}

/// Every clip of a dataset (`out`): the rigs under `stage3/<S>/labels`,
/// joined with their renders under `stage3/<S>/video` where present, in
/// subject, trial, set-up, rig and camera order.
pub fn clips(out: &Path) -> Result<Vec<Clip>> {
    let mut rows = Vec::new();
    let rel = |p: &Path| p.strip_prefix(out).unwrap_or(p).display().to_string();
    for subject_dir in sorted_dirs(&out.join("stage3"))? {
        let subject = subject_dir
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        for trial_dir in sorted_dirs(&subject_dir.join("labels"))? {
            let trial = trial_dir.file_name().unwrap_or_default().to_string_lossy().into_owned();
            for setup_dir in sorted_dirs(&trial_dir)? {
                let name = setup_dir.file_name().unwrap_or_default().to_string_lossy().into_owned();
                let Some(setup) = name.strip_prefix("setup").and_then(|n| n.parse::<u8>().ok()) else {
                    continue;
                };
                for rig_dir in sorted_dirs(&setup_dir)? {
                    if rig_dir.join("cameras.json").is_file() {
                        rows.extend(rig_clips(out, &rig_dir, &subject, &trial, setup, &rel)?);
                    }
                }
            }
        }
    }
    Ok(rows)
}

fn rig_clips(
    out: &Path,
    rig_dir: &Path,
    subject: &str,
    trial: &str,
    setup: u8,
    rel: &dyn Fn(&Path) -> String,
) -> Result<Vec<Clip>> {
    let rig = rig_dir.file_name().unwrap_or_default().to_string_lossy().into_owned();
    let cj_path = rig_dir.join("cameras.json");
    let cj = json(&cj_path)?;
    let first = cj["frames"][0]
        .as_u64()
        .ok_or_else(|| Error::format(&cj_path, "\"frames\": expected [first, end]"))? as usize;
    // Only the two arrays the index needs: labels.npz also holds the 3D
    // labels, the coordinates and the cameras per frame.
    let np = rig_dir.join("labels.npz");
    let mut labels = Npz::open(&np)?;
    let mut get = |n: &str| -> Result<Array> {
        match labels.array(n)? {
            Some(a) if a.shape.len() == 4 && a.shape[3] == 2 => Ok(a),
            Some(a) => Err(Error::format(
                &np,
                format!("'{n}' has shape {:?}; expected [cameras, frames, points, 2]", a.shape),
            )),
            None => Err(Error::format(&np, format!("no array '{n}'"))),
        }
    };
    let (m2, j2) = (get("opensim_markers_2d")?, get("opensim_joints_2d")?);
    let [nc, nf, nm] = [m2.shape[0], m2.shape[1], m2.shape[2]];
    if j2.shape[..2] != m2.shape[..2] {
        return Err(Error::format(
            &np,
            format!(
                "opensim_joints_2d has shape {:?}, opensim_markers_2d {:?}",
                j2.shape, m2.shape
            ),
        ));
    }
    let nj = j2.shape[2];
    let video_dir = out
        .join("stage3")
        .join(subject)
        .join("video")
        .join(trial)
        .join(format!("setup{setup}"))
        .join(&rig);
    let visible = match video_dir.join("visibility.npz") {
        p if p.is_file() => Npz::open(&p)?.array("opensim_markers_visible")?,
        _ => None,
    };
    let skater = match video_dir.join("labels.json") {
        p if p.is_file() => Some(json(&p)?["appearance"]["skater"].clone()),
        _ => None,
    };
    let cams = cj["cameras"]
        .as_array()
        .ok_or_else(|| Error::format(&cj_path, "no \"cameras\" list"))?;
    if cams.len() != nc {
        return Err(Error::format(
            &np,
            format!("{nc} cameras; cameras.json lists {}", cams.len()),
        ));
    }
    let mut rows = Vec::with_capacity(nc);
    for (ci, cam) in cams.iter().enumerate() {
        let mut heights = Vec::with_capacity(nf);
        for f in 0..nf {
            let vs = (0..nm)
                .map(|m| m2.data[((ci * nf + f) * nm + m) * 2 + 1])
                .chain((0..nj).map(|j| j2.data[((ci * nf + f) * nj + j) * 2 + 1]))
                .filter(|v| v.is_finite());
            let (lo, hi) = vs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
            if hi >= lo {
                heights.push(hi - lo);
            }
        }
        let mean = heights.iter().sum::<f64>() / heights.len().max(1) as f64;
        let min = heights.iter().cloned().fold(f64::INFINITY, f64::min);
        // Over the frames rendered (a render may keep fewer than the span).
        let visible_share = visible
            .as_ref()
            .filter(|a| a.shape.len() == 3 && a.shape[0] == nc && a.shape[2] == nm)
            .map(|a| {
                let n = a.shape[1] * nm;
                let seen = a.data[ci * n..(ci + 1) * n].iter().filter(|&&v| v != 0.0).count();
                seen as f64 / n.max(1) as f64
            });
        rows.push(Clip {
            subject: subject.to_string(),
            trial: trial.to_string(),
            speed_class: speed_class(trial).to_string(),
            arm_condition: arm_condition(trial).to_string(),
            setup,
            rig: rig.clone(),
            camera: cam["name"].as_str().unwrap_or_default().to_string(),
            camera_kind: cam["motion"].as_str().unwrap_or("static").to_string(),
            first_frame: first,
            frames: nf,
            fps: cam["fps"].as_f64().unwrap_or(f64::NAN),
            skater_height_px: [mean, if min.is_finite() { min } else { f64::NAN }],
            visible_share,
            outfit: skater
                .as_ref()
                .and_then(|s| s["design_name"].as_str().map(str::to_string)),
            skin_tone: skater.as_ref().and_then(|s| s["skin_tone"].as_i64()),
            labels: rel(rig_dir),
            video: video_dir.is_dir().then(|| rel(&video_dir)),
        });
    }
    Ok(rows)
}

/// The columns, in order, with their SQL types.
const COLUMNS: [(&str, &str); 18] = [
    ("subject", "TEXT"),
    ("trial", "TEXT"),
    ("speed_class", "TEXT"),
    ("arm_condition", "TEXT"),
    ("setup", "INTEGER"),
    ("rig", "TEXT"),
    ("camera", "TEXT"),
    ("camera_kind", "TEXT"),
    ("first_frame", "INTEGER"),
    ("frames", "INTEGER"),
    ("fps", "REAL"),
    ("skater_height_px_mean", "REAL"),
    ("skater_height_px_min", "REAL"),
    ("visible_share", "REAL"),
    ("outfit", "TEXT"),
    ("skin_tone", "INTEGER"),
    ("labels", "TEXT"),
    ("video", "TEXT"),
];

/// A clip's values in [`COLUMNS`] order (`None`: empty / NULL).
fn values(c: &Clip) -> [Option<rusqlite::types::Value>; 18] {
    use rusqlite::types::Value::{Integer, Real, Text};
    let real = |x: f64| x.is_finite().then_some(Real(x));
    [
        Some(Text(c.subject.clone())),
        Some(Text(c.trial.clone())),
        (!c.speed_class.is_empty()).then(|| Text(c.speed_class.clone())),
        Some(Text(c.arm_condition.clone())),
        Some(Integer(c.setup as i64)),
        Some(Text(c.rig.clone())),
        Some(Text(c.camera.clone())),
        Some(Text(c.camera_kind.clone())),
        Some(Integer(c.first_frame as i64)),
        Some(Integer(c.frames as i64)),
        real(c.fps),
        real(c.skater_height_px[0]),
        real(c.skater_height_px[1]),
        c.visible_share.and_then(real),
        c.outfit.clone().map(Text),
        c.skin_tone.map(Integer),
        Some(Text(c.labels.clone())),
        c.video.clone().map(Text),
    ]
}

/// `clips.csv`: RFC 4180 (a header row, fields with a comma, quote or line
/// break quoted), reals to 4 decimals, empty where unknown.
pub fn write_csv(path: &Path, rows: &[Clip]) -> Result<()> {
    use rusqlite::types::Value;
    let field = |v: &Option<Value>| -> String {
        match v {
            None | Some(Value::Null) => String::new(),
            Some(Value::Integer(i)) => i.to_string(),
            Some(Value::Real(x)) => format!("{x:.4}"),
            Some(Value::Text(s)) if s.contains([',', '"', '\n', '\r']) => format!("\"{}\"", s.replace('"', "\"\"")),
            Some(Value::Text(s)) => s.clone(),
            Some(Value::Blob(_)) => String::new(),
        }
    };
    atomic_write(path, |w| {
        writeln!(w, "{}", COLUMNS.map(|c| c.0).join(","))?;
        for r in rows {
            writeln!(w, "{}", values(r).iter().map(field).collect::<Vec<_>>().join(","))?;
        }
        Ok(())
    })
}

/// `clips.sqlite`: table `clips` with the CSV's columns, written to a temporary
/// file beside `path` and renamed when complete. The same rows give the
/// same bytes.
pub fn write_sqlite(path: &Path, rows: &[Clip]) -> Result<()> {
    let sql_err = |e: rusqlite::Error| Error::format(path, format!("SQLite: {e}"));
    let tmp = path.with_extension("sqlite.partial");
    std::fs::remove_file(&tmp).ok();
    let result = (|| -> Result<()> {
        let mut db = rusqlite::Connection::open(&tmp).map_err(sql_err)?;
        let cols: Vec<String> = COLUMNS.iter().map(|(n, t)| format!("{n} {t}")).collect();
        db.execute(&format!("CREATE TABLE clips ({})", cols.join(", ")), [])
            .map_err(sql_err)?;
        let tx = db.transaction().map_err(sql_err)?;
        {
            let marks = vec!["?"; COLUMNS.len()].join(", ");
            let mut ins = tx
                .prepare(&format!("INSERT INTO clips VALUES ({marks})"))
                .map_err(sql_err)?;
            for r in rows {
                let v = values(r);
                ins.execute(rusqlite::params_from_iter(v.iter())).map_err(sql_err)?;
            }
        }
        tx.commit().map_err(sql_err)?;
        db.close().map_err(|(_, e)| sql_err(e))?;
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
    })();
    if result.is_err() {
        std::fs::remove_file(&tmp).ok();
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trials_name_gives_its_speed_class() {
        assert_eq!(speed_class("T01_normal_one_arm"), "normal");
        assert_eq!(speed_class("T7-fast-both"), "fast");
        assert_eq!(speed_class("walk_01"), "");
        assert_eq!(speed_class("T1_fastest"), "");
    }
}
