//! Model scaling as OpenSim's ScaleTool does it (4.6 semantics, checked
//! against its outputs in `tests/scale_opensim.rs`):
//!
//! 1. GenericModelMaker: load the model; a marker set file replaces the
//!    model's markers of the same name and adds the others.
//! 2. ModelScaler, in `scaling_order`: `manualScale` copies the manual
//!    factors; `measurements` sets, for each listed body axis, the mean over
//!    the marker pairs of (experimental distance / model distance). The
//!    experimental distance is the mean over the frames of the time range of
//!    the per-frame distance (not the distance of mean positions); the model
//!    distance is taken in the default pose of the unscaled model. Frames are
//!    chosen as OpenSim's `MarkerData::findFrameRange` does: from the last
//!    frame at or before the start to the first at or after the end.
//! 3. The scale set is applied: mass centres, joint offset frames (by the
//!    factors of the body each frame is fixed on), marker locations (by
//!    their body's factors), CustomJoint translation functions — every one
//!    except the identity `Linear(1, 0)` is multiplied (wrapped in a
//!    `MultiplierFunction`, or its scale multiplied) by `axis · s_parent` —,
//!    inertias (exactly by s² for uniform factors, else OpenSim's cylinder
//!    approximation), masses (by s_x s_y s_z unless the mass distribution is
//!    preserved) and finally all masses by one factor so the total is the
//!    subject's mass (when given).
//! 4. MarkerPlacer: model markers absent from the static trial are deleted;
//!    the static markers are averaged over the time range; IK solves that
//!    one pose from the default pose; every marker not `fixed` is moved onto
//!    its experimental position, expressed in its frame.

mod run;
pub mod setup;

pub use run::{run, ScaleConfig, ScaleReport};

use crate::formats::setup_xml::{child, read_text, set_objects, SetupDoc};
use crate::formats::trc::Trc;
use crate::kinematics::ik::{self, FrameErrors, IkModel, IkTasks, TaskSet};
use crate::skeleton::functions::Function;
use crate::skeleton::model::{FixedFrame, JointKind, Marker, Model};
use crate::skeleton::{KinematicProgram, Transform};
use crate::solve::LmSettings;
use crate::{Error, Result};
use setup::{ManualScale, Measurement, ModelScalerSpec};
use std::path::Path;

/// Reads an OpenSim `MarkerSet` file (3.x `<body>` or 4.x
/// `<socket_parent_frame>` layout) against `model`'s bodies.
pub fn read_marker_set(path: &Path, model: &Model) -> Result<Vec<Marker>> {
    let text = read_text(path)?;
    let d = SetupDoc::parse(&text, path)?;
    let root = d.doc.root_element();
    let set = if root.tag_name().name() == "MarkerSet" {
        root
    } else {
        child(root, "MarkerSet").ok_or_else(|| d.err(root, "no <MarkerSet> element"))?
    };
    let mut out = Vec::new();
    for m in set_objects(set) {
        if m.tag_name().name() != "Marker" {
            return Err(d.err(m, "expected <Marker>"));
        }
        let name = m.attribute("name").ok_or_else(|| d.err(m, "marker has no name"))?;
        let (node, frame) = match (child(m, "socket_parent_frame"), child(m, "body")) {
            (Some(n), _) | (None, Some(n)) => (n, d.text(n)),
            _ => return Err(d.err(m, "marker has neither <body> nor <socket_parent_frame>")),
        };
        let bname = frame.trim_start_matches("/bodyset/").trim_start_matches("bodyset/");
        let bname = if bname == "/ground" { "ground" } else { bname };
        let body = model
            .body_index(bname)
            .ok_or_else(|| d.err(node, format!("'{frame}' is not a body of model '{}'", model.name)))?;
        let loc = child(m, "location").ok_or_else(|| d.err(m, "marker has no <location>"))?;
        let v = d.numbers(loc)?;
        if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
            return Err(d.err(loc, "expected three finite numbers"));
        }
        out.push(Marker {
            name: name.to_string(),
            frame: FixedFrame {
                offset_name: None,
                body,
                translation: [0.0; 3],
                orientation: [0.0; 3],
            },
            location: [v[0], v[1], v[2]],
            fixed: d.opt_bool(m, "fixed")?.unwrap_or(false),
        });
    }
    Ok(out)
}

/// OpenSim's `Model::updateMarkerSet`: same-named markers are replaced in
/// place, new ones appended.
pub fn update_marker_set(model: &mut Model, markers: Vec<Marker>) {
    for m in markers {
        match model.markers.iter_mut().find(|x| x.name == m.name) {
            Some(x) => *x = m,
            None => model.markers.push(m),
        }
    }
}

/// OpenSim's `MarkerData::findFrameRange`: from the last frame at or before
/// `start` to the first at or after `end` (whole trial when None).
pub fn frame_range(trc: &Trc, range: Option<[f64; 2]>) -> (usize, usize) {
    let n = trc.num_frames();
    if n == 0 {
        return (0, 0);
    }
    let Some([mut a, mut b]) = range else { return (0, n - 1) };
    if a > b {
        std::mem::swap(&mut a, &mut b);
    }
    let eps = 1e-9;
    let s = (0..n).rev().find(|&i| trc.times[i] <= a + eps).unwrap_or(0);
    let e = (s..n).find(|&i| trc.times[i] >= b - eps).unwrap_or(n - 1);
    (s, e)
}

/// A time range that starts after the trial's last frame or ends before its
/// first is an error, as in OpenSim ("Invalid time range"), not the nearest
/// single frame.
pub fn check_time_range(trc: &Trc, range: Option<[f64; 2]>) -> Result<()> {
    let (Some([a, b]), Some(&first), Some(&last)) = (range, trc.times.first(), trc.times.last()) else {
        return Ok(());
    };
    let (a, b) = (a.min(b), a.max(b));
    if a > last + 1e-9 || b < first - 1e-9 {
        return Err(Error::Invalid(format!(
            "time range {a} to {b} s lies outside the static trial's frames ({first} to {last} s)"
        )));
    }
    Ok(())
}

/// Mean position (m) of every TRC marker over the frames of `range`,
/// frames without data for a marker left out (NaN when it has none).
pub fn average_markers(trc: &Trc, range: Option<[f64; 2]>) -> Result<Vec<[f64; 3]>> {
    let to_m = trc
        .to_metres()
        .ok_or_else(|| Error::Invalid(format!("TRC units '{}' are not mm, cm or m", trc.units)))?;
    if trc.num_frames() == 0 {
        return Ok(vec![[f64::NAN; 3]; trc.markers.len()]);
    }
    check_time_range(trc, range)?;
    let (s, e) = frame_range(trc, range);
    Ok((0..trc.markers.len())
        .map(|m| {
            let mut sum = [0.0; 3];
            let mut n = 0;
            for f in s..=e.min(trc.num_frames() - 1) {
                let p = trc.position(f, m);
                if p.iter().all(|v| v.is_finite()) {
                    for k in 0..3 {
                        sum[k] += p[k];
                    }
                    n += 1;
                }
            }
            if n == 0 {
                [f64::NAN; 3]
            } else {
                sum.map(|v| v / n as f64 * to_m)
            }
        })
        .collect())
}

/// Mean over the frames of the distance between two TRC markers (m).
fn experimental_distance(trc: &Trc, range: Option<[f64; 2]>, a: usize, b: usize, to_m: f64) -> Option<f64> {
    let (s, e) = frame_range(trc, range);
    let mut sum = 0.0;
    let mut n = 0;
    for f in s..=e.min(trc.num_frames().checked_sub(1)?) {
        let (p, q) = (trc.position(f, a), trc.position(f, b));
        let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        if d.is_finite() {
            sum += d * to_m;
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f64)
}

/// One measurement's factor: the mean over its usable pairs of the
/// experimental / model distance ratio (None when no pair is usable: a
/// marker missing from the model or the data, or a zero model distance).
pub fn measurement_factor(
    model: &Model,
    model_markers: &[[f64; 3]],
    trc: &Trc,
    range: Option<[f64; 2]>,
    m: &Measurement,
) -> Result<Option<f64>> {
    let to_m = trc
        .to_metres()
        .ok_or_else(|| Error::Invalid(format!("TRC units '{}' are not mm, cm or m", trc.units)))?;
    check_time_range(trc, range)?;
    let mut sum = 0.0;
    let mut n = 0;
    for (a, b) in &m.pairs {
        let ia = model.markers.iter().position(|x| &x.name == a);
        let ib = model.markers.iter().position(|x| &x.name == b);
        let ea = trc.markers.iter().position(|x| x == a);
        let eb = trc.markers.iter().position(|x| x == b);
        let (Some(ia), Some(ib), Some(ea), Some(eb)) = (ia, ib, ea, eb) else {
            continue;
        };
        let (p, q) = (model_markers[ia], model_markers[ib]);
        let md = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        let Some(ed) = experimental_distance(trc, range, ea, eb, to_m) else {
            continue;
        };
        if md > 0.0 {
            sum += ed / md;
            n += 1;
        }
    }
    Ok((n > 0).then(|| sum / n as f64))
}

/// Scale factors per body (index as in `model.bodies`, ground included).
#[derive(Debug, Clone, PartialEq)]
pub struct ScaleFactors {
    /// x, y, z factors per body.
    pub bodies: Vec<[f64; 3]>,
    /// Each applied measurement's factor (None: no usable pair, axes left as they were).
    pub measurements: Vec<(String, Option<f64>)>,
}

/// Computes the scale set of a ModelScaler section (all 1 when it does not apply).
pub fn compute_scale_factors(
    model: &Model,
    spec: &ModelScalerSpec,
    static_trial: Option<&Trc>,
) -> Result<ScaleFactors> {
    let mut f = ScaleFactors {
        bodies: vec![[1.0; 3]; model.bodies.len()],
        measurements: vec![],
    };
    if !spec.apply {
        return Ok(f);
    }
    // A body the model lacks is passed over, as OpenSim's ModelScaler
    // does: it sets factors only on the model's own bodies' entries
    // (Gait2392's example scale setup names patella bodies its model lacks).
    let named = spec
        .manual
        .iter()
        .filter(|m| m.apply)
        .map(|m| m.segment.as_str())
        .chain(
            spec.measurements
                .iter()
                .filter(|m| m.apply)
                .flat_map(|m| m.bodies.iter().map(|(b, _)| b.as_str())),
        );
    let mut noted = std::collections::BTreeSet::new();
    for name in named.filter(|n| model.body_index(n).is_none()) {
        if noted.insert(name) {
            crate::progress::line(&format!(
                "note: the scale setup names body '{name}', which model '{}' lacks; passed over as OpenSim does",
                model.name
            ));
        }
    }
    let body = |name: &str| model.body_index(name);
    for step in &spec.order {
        if step == "manualScale" {
            for ManualScale { segment, scales, apply } in &spec.manual {
                if *apply {
                    if let Some(b) = body(segment).filter(|&b| b != 0) {
                        f.bodies[b] = *scales;
                    }
                }
            }
        } else {
            if !spec.needs_static_trial() {
                continue;
            }
            let trc = static_trial.ok_or_else(|| {
                Error::Invalid("measurement-based scaling needs the ModelScaler's <marker_file>".into())
            })?;
            let prog = KinematicProgram::new(model)?;
            let pose = prog.pose(&model.default_coordinates())?;
            for m in spec.measurements.iter().filter(|m| m.apply) {
                let v = measurement_factor(model, &pose.markers, trc, spec.time_range, m)?;
                if let Some(v) = v {
                    for (bn, axes) in &m.bodies {
                        let Some(b) = body(bn) else { continue };
                        for &a in axes {
                            f.bodies[b][a] = v;
                        }
                    }
                }
                f.measurements.push((m.name.clone(), v));
            }
        }
    }
    Ok(f)
}

fn is_identity(f: &Function) -> bool {
    matches!(f, Function::Linear { slope, intercept } if *slope == 1.0 && *intercept == 0.0)
}

/// `Body::scaleInertialProperties` of OpenSim: `[Ixx Iyy Izz Ixy Ixz Iyz]`
/// for scale factors `s`, with the mass already updated to `mass` and
/// `unscaled_mass` the mass before.
fn scale_inertia(i: [f64; 6], s: [f64; 3], mass: f64, unscaled_mass: f64, mass_factor: Option<f64>) -> [f64; 6] {
    let near = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1.0);
    if mass <= f64::EPSILON {
        return [0.0; 6];
    }
    if near(s[0], s[1]) && near(s[1], s[2]) {
        let k = s[0] * s[0] * mass_factor.unwrap_or(1.0);
        return i.map(|v| v * k);
    }
    // A cylinder about the axis of smallest inertia (OpenSim's approximation).
    let axis = if i[0] <= i[1] {
        if i[0] <= i[2] {
            0
        } else {
            2
        }
    } else if i[1] <= i[2] {
        1
    } else {
        2
    };
    let term = 2.0 * i[axis] / unscaled_mass;
    let radius = if term < 0.0 { 0.0 } else { term.sqrt() };
    let oa = if axis == 0 { 1 } else { 0 };
    let term = 12.0 * (i[oa] - 0.25 * unscaled_mass * radius * radius) / unscaled_mass;
    let mut length = if term < 0.0 { 0.0 } else { term.sqrt() };
    length *= s[axis];
    let (a, b) = match axis {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let r2 = radius * s[a] * radius * s[b];
    let side = mass * (length * length / 12.0 + 0.25 * r2);
    let mut d = [side; 3];
    d[axis] = 0.5 * mass * r2;
    [
        d[0],
        d[1],
        d[2],
        i[3] * (s[0] + s[1]) / 2.0,
        i[4] * (s[0] + s[2]) / 2.0,
        i[5] * (s[1] + s[2]) / 2.0,
    ]
}

/// Applies scale factors (module documentation, step 3). `final_mass` ≤ 0
/// leaves the total mass as scaling made it.
pub fn scale_model(
    model: &Model,
    factors: &[[f64; 3]],
    preserve_mass_distribution: bool,
    final_mass: f64,
) -> Result<Model> {
    if factors.len() != model.bodies.len() {
        return Err(Error::Invalid(format!(
            "{} scale factors for {} bodies",
            factors.len(),
            model.bodies.len()
        )));
    }
    if factors.iter().flatten().any(|v| !v.is_finite()) {
        return Err(Error::Invalid("scale factors must be finite".into()));
    }
    let mul = |a: [f64; 3], s: [f64; 3]| [a[0] * s[0], a[1] * s[1], a[2] * s[2]];
    let mut m = model.clone();
    for j in &mut m.joints {
        let sp = factors[j.parent.body];
        j.parent.translation = mul(j.parent.translation, sp);
        j.child.translation = mul(j.child.translation, factors[j.child.body]);
        if let JointKind::Custom(axes) = &mut j.kind {
            for ax in axes.iter_mut().skip(3) {
                if is_identity(&ax.function) {
                    continue;
                }
                let k = ax.axis[0] * sp[0] + ax.axis[1] * sp[1] + ax.axis[2] * sp[2];
                ax.function = match std::mem::replace(&mut ax.function, Function::Constant(0.0)) {
                    Function::Multiplier { scale, inner } => Function::Multiplier {
                        scale: scale * k,
                        inner,
                    },
                    f => Function::Multiplier {
                        scale: k,
                        inner: Box::new(f),
                    },
                };
            }
        }
    }
    for mk in &mut m.markers {
        let s = factors[mk.frame.body];
        mk.location = mul(mk.location, s);
        mk.frame.translation = mul(mk.frame.translation, s);
    }
    for (b, body) in m.bodies.iter_mut().enumerate().skip(1) {
        let s = factors[b];
        body.mass_center = mul(body.mass_center, s);
        let unscaled = body.mass;
        let vol = (s[0] * s[1] * s[2]).abs();
        let mf = (!preserve_mass_distribution).then_some(vol);
        if let Some(v) = mf {
            body.mass *= v;
        }
        body.inertia = scale_inertia(body.inertia, s, body.mass, unscaled, mf);
    }
    if final_mass > 0.0 {
        let total: f64 = m.bodies.iter().map(|b| b.mass).sum();
        if total > 0.0 {
            let k = final_mass / total;
            for b in &mut m.bodies {
                b.mass *= k;
                b.inertia = b.inertia.map(|v| v * k);
            }
        }
    }
    Ok(m)
}

/// What marker placement did.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// The model with markers moved (and unused markers deleted).
    pub model: Model,
    /// The static pose (all coordinates, rad / m).
    pub q: Vec<f64>,
    /// Marker errors of the static pose before the markers moved.
    pub errors: FrameErrors,
    /// (marker, distance moved in m) per moved marker.
    pub moved: Vec<(String, f64)>,
}

/// The static-pose problem of marker placement: the model without the
/// markers absent from the trial, the IK tasks and the averaged targets.
pub fn static_problem(model: &Model, tasks: &TaskSet, trial: &Trc, range: Option<[f64; 2]>) -> Result<StaticProblem> {
    let mut model = model.clone();
    model.markers.retain(|m| trial.markers.contains(&m.name));
    let averaged = average_markers(trial, range)?;
    let ik = IkModel::new(model)?;
    let tasks = IkTasks::resolve(&ik, tasks, &trial.markers)?;
    let targets = tasks
        .markers
        .iter()
        .map(|t| averaged[trial.markers.iter().position(|n| n == &t.name).unwrap_or(0)])
        .collect::<Vec<[f64; 3]>>();
    // Without one target the pose is the solver's start and no marker moves:
    // the model would come out as it went in, as if placed.
    if !targets.iter().any(|t| t.iter().all(|v| v.is_finite())) {
        return Err(Error::Invalid(format!(
            "none of the {} markers the IK tasks name has data in the static trial's time range: \
             nothing to place the markers by",
            tasks.markers.len()
        )));
    }
    Ok(StaticProblem {
        ik,
        tasks,
        targets,
        names: trial.markers.clone(),
        averaged,
    })
}

/// See [`static_problem`].
#[derive(Debug, Clone)]
pub struct StaticProblem {
    /// Model (unused markers deleted) prepared for IK.
    pub ik: IkModel,
    /// Resolved tasks.
    pub tasks: IkTasks,
    /// Averaged experimental position per marker task (m).
    pub targets: Vec<[f64; 3]>,
    /// Trial marker names.
    pub names: Vec<String>,
    /// Averaged position per trial marker (m).
    pub averaged: Vec<[f64; 3]>,
}

impl StaticProblem {
    /// Solves the static pose (cold start, [`ik::solve_cold`]).
    pub fn solve(&self) -> Result<(Vec<f64>, FrameErrors)> {
        let (rep, errors, _) = ik::solve_cold(&self.ik, &self.tasks, &self.targets, &LmSettings::default())?;
        Ok((self.ik.coordinates(&rep.x), errors))
    }

    /// Moves every marker that is not `fixed` onto its averaged experimental
    /// position at pose `q`, expressed in the marker's frame. Returns the
    /// model and (marker, distance moved).
    pub fn move_markers(&self, q: &[f64], max_marker_movement: f64) -> Result<(Model, Vec<(String, f64)>)> {
        let pose = self.ik.prog.pose(q)?;
        let mut model = self.ik.model.clone();
        let mut moved = Vec::new();
        for mk in model.markers.iter_mut().filter(|m| !m.fixed) {
            let Some(e) = self.names.iter().position(|n| n == &mk.name) else {
                continue;
            };
            let g = self.averaged[e];
            if !g.iter().all(|v| v.is_finite()) {
                continue;
            }
            let frame = pose.bodies[mk.frame.body].compose(&Transform::from_translation_xyz(
                mk.frame.translation,
                mk.frame.orientation,
            ));
            let old = frame.apply(mk.location);
            let d = ((old[0] - g[0]).powi(2) + (old[1] - g[1]).powi(2) + (old[2] - g[2]).powi(2)).sqrt();
            if max_marker_movement >= 0.0 && d > max_marker_movement {
                return Err(Error::Invalid(format!(
                    "marker '{}' would move {d:.4} m, more than max_marker_movement {max_marker_movement} m",
                    mk.name
                )));
            }
            mk.location = frame.inverse().apply(g);
            moved.push((mk.name.clone(), d));
        }
        Ok((model, moved))
    }
}

/// MarkerPlacer (module documentation, step 4) on a static trial.
pub fn place_markers(
    model: &Model,
    tasks: &TaskSet,
    trial: &Trc,
    range: Option<[f64; 2]>,
    max_marker_movement: f64,
) -> Result<Placement> {
    let sp = static_problem(model, tasks, trial, range)?;
    let (q, errors) = sp.solve()?;
    let (model, moved) = sp.move_markers(&q, max_marker_movement)?;
    Ok(Placement {
        model,
        q,
        errors,
        moved,
    })
}

/// `%g` with 6 significant digits, as OpenSim writes scale factors.
pub fn fmt_g6(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return if v == 0.0 { "0".into() } else { format!("{v}") };
    }
    let e = v.abs().log10().floor() as i32;
    let s = if (-5..6).contains(&e) {
        let dec = (5 - e).max(0) as usize;
        let t = format!("{v:.dec$}");
        if t.contains('.') {
            t.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            t
        }
    } else {
        let t = format!("{v:.5e}");
        let (m, x) = t.split_once('e').unwrap_or((&t, "0"));
        let m = if m.contains('.') {
            m.trim_end_matches('0').trim_end_matches('.')
        } else {
            m
        };
        let x: i32 = x.parse().unwrap_or(0);
        format!("{m}e{}{:02}", if x < 0 { '-' } else { '+' }, x.abs())
    };
    s
}

/// Writes the applied scale set as OpenSim's `output_scale_file`: one entry
/// per body (ground first), then, as OpenSim 4.6 does, one per joint offset
/// frame (parent, child, in joint order) at 1 1 1 — OpenSim lists every
/// physical frame but scales only bodies.
pub fn write_scale_set(path: &Path, model: &Model, factors: &[[f64; 3]]) -> Result<()> {
    use std::io::Write;
    crate::formats::atomic_write(path, |w| {
        writeln!(w, "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>")?;
        writeln!(w, "<OpenSimDocument Version=\"40600\">")?;
        writeln!(w, "\t<ScaleSet name=\"ScaleSet\">")?;
        writeln!(w, "\t\t<objects>")?;
        for (b, s) in model.bodies.iter().zip(factors) {
            writeln!(w, "\t\t\t<Scale>")?;
            writeln!(
                w,
                "\t\t\t\t<scales> {} {} {}</scales>",
                fmt_g6(s[0]),
                fmt_g6(s[1]),
                fmt_g6(s[2])
            )?;
            writeln!(w, "\t\t\t\t<segment>{}</segment>", b.name)?;
            writeln!(w, "\t\t\t\t<apply>true</apply>")?;
            writeln!(w, "\t\t\t</Scale>")?;
        }
        for j in &model.joints {
            for name in [&j.parent.offset_name, &j.child.offset_name].into_iter().flatten() {
                writeln!(w, "\t\t\t<Scale>")?;
                writeln!(w, "\t\t\t\t<scales> 1 1 1</scales>")?;
                writeln!(w, "\t\t\t\t<segment>{name}</segment>")?;
                writeln!(w, "\t\t\t\t<apply>true</apply>")?;
                writeln!(w, "\t\t\t</Scale>")?;
            }
        }
        writeln!(w, "\t\t</objects>")?;
        writeln!(w, "\t\t<groups />")?;
        writeln!(w, "\t</ScaleSet>")?;
        writeln!(w, "</OpenSimDocument>")?;
        Ok(())
    })
}

/// Reads a scale set file (OpenSim's `output_scale_file` layout): (segment, factors).
pub fn read_scale_set(path: &Path) -> Result<Vec<(String, [f64; 3])>> {
    let text = read_text(path)?;
    let d = SetupDoc::parse(&text, path)?;
    let root = d.doc.root_element();
    let set = if root.tag_name().name() == "ScaleSet" {
        root
    } else {
        child(root, "ScaleSet").ok_or_else(|| d.err(root, "no <ScaleSet> element"))?
    };
    let mut out = Vec::new();
    for s in set_objects(set) {
        let sc = child(s, "scales").ok_or_else(|| d.err(s, "Scale has no <scales>"))?;
        let v = d.numbers(sc)?;
        if v.len() != 3 {
            return Err(d.err(sc, "expected three numbers"));
        }
        let seg = child(s, "segment").ok_or_else(|| d.err(s, "Scale has no <segment>"))?;
        out.push((d.text(seg), [v[0], v[1], v[2]]));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_range_and_averages_follow_opensim() {
        let mut t = Trc::new(vec!["A".into()], 10.0, "mm", "t.trc");
        for (i, x) in [1.0, 2.0, f64::NAN, 4.0, 5.0].iter().enumerate() {
            t.push_frame(i as f64 * 0.1, &[[*x, 0.0, 0.0]]).unwrap();
        }
        // Last frame at or before 0.15 is 0.1; first at or after 0.35 is 0.4.
        assert_eq!(frame_range(&t, Some([0.15, 0.35])), (1, 4));
        assert_eq!(frame_range(&t, None), (0, 4));
        // Frames 1..=4 without the missing one: (2 + 4 + 5) / 3 mm.
        let a = average_markers(&t, Some([0.15, 0.35])).unwrap();
        assert!((a[0][0] - 11.0 / 3.0 * 1e-3).abs() < 1e-15);
        let empty = Trc::new(vec!["A".into()], 10.0, "mm", "t.trc");
        assert!(average_markers(&empty, None).unwrap()[0][0].is_nan());
        // Outside the trial (0 to 0.4 s): an error, as OpenSim's "Invalid time range".
        for r in [[50.0, 60.0], [-2.0, -1.0]] {
            let e = average_markers(&t, Some(r)).unwrap_err().to_string();
            assert!(e.contains("lies outside the static trial's frames (0 to 0.4 s)"), "{e}");
        }
        assert!(
            average_markers(&t, Some([0.3, 9.0])).is_ok(),
            "overlapping the end is fine"
        );
    }

    /// Pose2Sim's scaling setups keep "measurements" in the order with every
    /// measurement off and no marker file; OpenSim's ModelScaler then
    /// scales by the manual factors alone, and needs the static trial only
    /// once a measurement applies.
    #[test]
    fn measurements_all_off_need_no_static_trial() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/pose2sim/Model_Pose2Sim_simple.osim");
        let model = crate::formats::osim::read_osim(&path).unwrap();
        let mut spec = ModelScalerSpec {
            apply: true,
            order: vec!["manualScale".into(), "measurements".into()],
            measurements: vec![setup::Measurement {
                name: "thigh".into(),
                apply: false,
                pairs: vec![("RHip".into(), "RKnee".into())],
                bodies: vec![("femur_r".into(), vec![0, 1, 2])],
            }],
            manual: vec![ManualScale {
                segment: "femur_r".into(),
                scales: [1.1, 1.2, 1.3],
                apply: true,
            }],
            marker_file: None,
            time_range: None,
            preserve_mass_distribution: true,
            output_model_file: None,
            output_scale_file: None,
        };
        let f = compute_scale_factors(&model, &spec, None).unwrap();
        assert_eq!(f.bodies[model.body_index("femur_r").unwrap()], [1.1, 1.2, 1.3]);
        assert!(f.measurements.is_empty());
        spec.measurements[0].apply = true;
        let e = compute_scale_factors(&model, &spec, None).unwrap_err().to_string();
        assert!(e.contains("marker_file"), "{e}");
    }

    #[test]
    fn g6_matches_printf() {
        for (v, s) in [
            (1.0, "1"),
            (1.2446319356391389, "1.24463"),
            (0.958, "0.958"),
            (1.66076123, "1.66076"),
            (123456.7, "123457"),
            (1234567.0, "1.23457e+06"),
            (0.0001234567, "0.000123457"),
            (-2.5, "-2.5"),
        ] {
            assert_eq!(fmt_g6(v), s, "{v}");
        }
    }

    #[test]
    fn uniform_inertia_scales_by_square_and_cylinder_keeps_axis() {
        let i = [1.0, 2.0, 3.0, 0.1, 0.0, 0.0];
        let u = scale_inertia(i, [2.0; 3], 8.0, 1.0, Some(8.0));
        assert!((u[0] - 32.0).abs() < 1e-12 && (u[3] - 3.2).abs() < 1e-12);
        // Scaling a cylinder only along its axis leaves the axial inertia.
        let (m, r, l) = (2.0f64, 0.1f64, 1.0f64);
        let side = m * (l * l / 12.0 + 0.25 * r * r);
        let cyl = [side, 0.5 * m * r * r, side, 0.0, 0.0, 0.0];
        let s = scale_inertia(cyl, [1.0, 2.0, 1.0], m, m, None);
        assert!((s[1] - cyl[1]).abs() < 1e-12);
        assert!((s[0] - m * (4.0 * l * l / 12.0 + 0.25 * r * r)).abs() < 1e-12);
    }
}
