//! Correspondences between an OpenSim model and a body mesh: which surface
//! point is which marker, which body joint is which OpenSim joint centre,
//! and which OpenSim body turns which body joint (for the first guess of
//! every frame).
//!
//! The marker layout is built per subject from a first alignment (the
//! nearest surface point of the aligned mesh, as a triangle and barycentric
//! coordinates), or read from a JSON file, so that a hand-made layout — like
//! the method's, which picked SMPL-X vertices by hand — can replace it.

use super::points::{Influence, Tree};
use crate::body::default::DEFAULT_JOINT_NAMES;
use crate::body::lbs::Shaped;
use crate::body::BodyModel;
use crate::formats::atomic_write;
use crate::{Error, Result};
use glam::DVec3;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A marker as a point on the mesh surface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkerCorr {
    /// OpenSim marker name.
    pub name: String,
    /// Vertex indices of the triangle the point lies on (one vertex three
    /// times for a vertex marker, as SMPL-X marker layouts list them).
    pub triangle: [u32; 3],
    /// Barycentric coordinates in the triangle (sum 1).
    pub barycentric: [f64; 3],
    /// Weight of its residual.
    #[serde(default = "one")]
    pub weight: f64,
    /// Height of the marker's centre above the skin, along the surface
    /// normal (metres). A mocap marker is a sphere on a base, so its centre
    /// — what the cameras triangulate and OpenSim's marker stands for — is
    /// not on the skin; MoSh++ models it the same way and its layouts carry
    /// the same field (`distance_from_skin`, default 9.5 mm).
    #[serde(default = "skin_distance")]
    pub distance_from_skin: f64,
}

impl MarkerCorr {
    /// Whether the fit weighs it: a marker of weight 0 (one the IK task set
    /// does not apply) is placed and reported, but out of eq. 3 and eq. 4.
    pub fn is_skin(&self) -> bool {
        self.weight > 0.0
    }

    /// The barycentric blend of per-vertex vectors `a [V*3]` (positions or
    /// normals) at the marker's surface point.
    pub fn blend(&self, a: &[f64]) -> DVec3 {
        self.triangle
            .iter()
            .zip(self.barycentric)
            .map(|(&v, b)| DVec3::from_slice(&a[3 * v as usize..3 * v as usize + 3]) * b)
            .sum()
    }
}

/// MoSh++'s default marker-to-skin distance (m), for markers of about 14 mm
/// on a thin base.
pub const DEFAULT_DISTANCE_FROM_SKIN: f64 = 0.0095;

fn skin_distance() -> f64 {
    DEFAULT_DISTANCE_FROM_SKIN
}

/// An OpenSim joint centre matched to a body joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointCorr {
    /// OpenSim joint name (its child frame's origin is the centre).
    pub opensim: String,
    /// Body joint name (SMPL names for 24- and 55-joint models).
    pub body: String,
    /// Weight of its residual.
    #[serde(default = "one")]
    pub weight: f64,
    /// Offset of the matched point from the body joint, in the body's rest
    /// frame (metres), for body models whose joints sit elsewhere than
    /// OpenSim's.
    #[serde(default)]
    pub offset: [f64; 3],
}

/// The OpenSim body whose orientation the body joint's segment follows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RetargetPair {
    /// Body joint name.
    pub joint: String,
    /// OpenSim body name.
    pub opensim_body: String,
}

fn one() -> f64 {
    1.0
}

/// All correspondences of one subject.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Layout {
    /// Vertex count of the body the layout was made for (checked on load).
    pub body_vertices: usize,
    /// Marker correspondences.
    pub markers: Vec<MarkerCorr>,
    /// Joint correspondences.
    pub joints: Vec<JointCorr>,
    /// Segment orientation sources for the first guess.
    pub retarget: Vec<RetargetPair>,
}

/// Default joint correspondences: (OpenSim joint names tried in turn, body
/// joint, weight). Hip, knee, ankle, shoulder, elbow and wrist centres are
/// anatomical in both skeletons; the toe joint is placed differently by the
/// two, so it counts less. The lumbar joints are not comparable (OpenSim's
/// is at L5/S1, SMPL's spine1 higher) and are left out.
const DEFAULT_JOINTS: [(&[&str], &str, f64); 14] = [
    (&["hip_r"], "right_hip", 1.0),
    (&["hip_l"], "left_hip", 1.0),
    (&["knee_r", "walker_knee_r"], "right_knee", 1.0),
    (&["knee_l", "walker_knee_l"], "left_knee", 1.0),
    (&["ankle_r"], "right_ankle", 1.0),
    (&["ankle_l"], "left_ankle", 1.0),
    (&["mtp_r"], "right_foot", 0.3),
    (&["mtp_l"], "left_foot", 0.3),
    (&["acromial_r", "shoulder_r"], "right_shoulder", 1.0),
    (&["acromial_l", "shoulder_l"], "left_shoulder", 1.0),
    (&["elbow_r"], "right_elbow", 1.0),
    (&["elbow_l"], "left_elbow", 1.0),
    (&["radius_hand_r", "radiocarpal_r", "wrist_r"], "right_wrist", 1.0),
    (&["radius_hand_l", "radiocarpal_l", "wrist_l"], "left_wrist", 1.0),
];

/// Default retargeting: body joint → OpenSim bodies tried in turn.
const DEFAULT_RETARGET: [(&str, &[&str]); 24] = [
    ("pelvis", &["pelvis"]),
    ("left_hip", &["femur_l"]),
    ("right_hip", &["femur_r"]),
    ("spine1", &["torso"]),
    ("left_knee", &["tibia_l"]),
    ("right_knee", &["tibia_r"]),
    ("spine2", &["torso"]),
    ("left_ankle", &["calcn_l"]),
    ("right_ankle", &["calcn_r"]),
    ("spine3", &["torso"]),
    ("left_foot", &["toes_l"]),
    ("right_foot", &["toes_r"]),
    ("neck", &["torso"]),
    ("left_collar", &["torso"]),
    ("right_collar", &["torso"]),
    ("head", &["torso", "head"]),
    ("left_shoulder", &["humerus_l"]),
    ("right_shoulder", &["humerus_r"]),
    ("left_elbow", &["radius_l", "ulna_l"]),
    ("right_elbow", &["radius_r", "ulna_r"]),
    ("left_wrist", &["hand_l"]),
    ("right_wrist", &["hand_r"]),
    ("left_hand", &["hand_l"]),
    ("right_hand", &["hand_r"]),
];

/// SMPL-X joints after SMPL's first 22 (then 15 per hand, named generically).
const SMPLX_EXTRA: [&str; 3] = ["jaw", "left_eye_smplx", "right_eye_smplx"];

/// Joint names of a body model: the file's own (`joint_names`) when it has
/// them, else SMPL's for 24 joints, SMPL-X's for 55, else `joint_<i>` (a
/// layout file must then name joints that way).
pub fn joint_names(model: &BodyModel) -> Vec<String> {
    if let Some(names) = &model.joint_names {
        return names.clone();
    }
    match model.num_joints {
        24 => DEFAULT_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        55 => {
            let mut v: Vec<String> = DEFAULT_JOINT_NAMES[..22].iter().map(|s| s.to_string()).collect();
            v.extend(SMPLX_EXTRA.iter().map(|s| s.to_string()));
            for side in ["left", "right"] {
                for i in 0..15 {
                    v.push(format!("{side}_hand_{i}"));
                }
            }
            v
        }
        n => (0..n).map(|i| format!("joint_{i}")).collect(),
    }
}

/// Joints the fit holds at their rest rotation: the hands (fingers) and the
/// face, which OpenSim models do not animate, and the neck: OpenSim's torso
/// carries the head rigidly and no marker measures the neck, so a free neck
/// only bent (by up to 3 rad) to pull the skin under C7 and CLAV a few mm,
/// throwing the head about. The head is turned afterwards by
/// [`super::gaze::level_head`].
pub fn held_joints(names: &[String]) -> Vec<bool> {
    names
        .iter()
        .map(|n| {
            n == "left_hand"
                || n == "right_hand"
                || n.starts_with("left_hand_")
                || n.starts_with("right_hand_")
                || n == "jaw"
                || n == "neck"
                || n.ends_with("_eye_smplx")
        })
        .collect()
}

impl Layout {
    /// Reads a layout written by [`Layout::save`] (or by hand) and checks it
    /// against the body model and the OpenSim names it will be used with.
    pub fn load(path: &Path, model: &BodyModel) -> Result<Layout> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let l: Layout = serde_json::from_str(&text)
            .map_err(|e| Error::format(path, format!("not a marker layout (line {}): {e}", e.line())))?;
        l.check(model).map_err(|m| Error::format(path, m))?;
        Ok(l)
    }

    /// Writes the layout as pretty JSON (atomically).
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(|e| Error::Invalid(e.to_string()))?;
        atomic_write(path, |w| std::io::Write::write_all(w, text.as_bytes()))
    }

    fn check(&self, model: &BodyModel) -> std::result::Result<(), String> {
        if self.body_vertices != model.num_verts {
            return Err(format!(
                "made for a body of {} vertices; this body has {}",
                self.body_vertices, model.num_verts
            ));
        }
        let names = joint_names(model);
        for m in &self.markers {
            if let Some(v) = m.triangle.iter().find(|&&v| v as usize >= model.num_verts) {
                return Err(format!(
                    "marker '{}': vertex {v} is not in 0..{}",
                    m.name, model.num_verts
                ));
            }
            let s: f64 = m.barycentric.iter().sum();
            if (s - 1.0).abs() > 1e-6 || m.barycentric.iter().any(|b| !b.is_finite()) {
                return Err(format!(
                    "marker '{}': barycentric coordinates sum to {s}, expected 1",
                    m.name
                ));
            }
            if !(m.weight >= 0.0 && m.weight.is_finite()) {
                return Err(format!("marker '{}': weight {} is not ≥ 0", m.name, m.weight));
            }
            if !(0.0..=MAX_DISTANCE_FROM_SKIN).contains(&m.distance_from_skin) {
                return Err(format!(
                    "marker '{}': distance_from_skin {} m is not within 0..{MAX_DISTANCE_FROM_SKIN} m",
                    m.name, m.distance_from_skin
                ));
            }
        }
        for j in &self.joints {
            if !names.contains(&j.body) {
                return Err(format!("joint '{}': the body has no joint '{}'", j.opensim, j.body));
            }
            if !(j.weight >= 0.0 && j.weight.is_finite()) || j.offset.iter().any(|x| !x.is_finite()) {
                return Err(format!(
                    "joint '{}': weight or offset is not a finite number",
                    j.opensim
                ));
            }
        }
        for r in &self.retarget {
            if !names.contains(&r.joint) {
                return Err(format!("retarget: the body has no joint '{}'", r.joint));
            }
        }
        Ok(())
    }
}

/// Largest accepted marker-to-skin distance (m): markers on sticks or wands
/// (MoSh++'s wrist bars are at 39 mm) stay well below it, a value in
/// millimetres by mistake does not.
pub const MAX_DISTANCE_FROM_SKIN: f64 = 0.1;

/// Largest lift [`measure_lifts`] gives a marker (m). A 14 mm skin marker
/// on its base sits about 10 mm off the skin (MoSh++'s 9.5 mm); the rigid
/// clusters of lab gait data hold theirs on plates strapped to thigh and
/// shank, further out (with a 20 mm limit, the thigh cluster of OpenSim's
/// Rajagopal walking trial stayed up to 26 mm out and inflated the thighs
/// by 3.5 SD). A target further out than this is a shape or placement error.
pub const MAX_MEASURED_LIFT: f64 = 0.04;

/// Default joint correspondences and retargeting for a body and the OpenSim
/// joint/body names present.
pub fn default_joints(model: &BodyModel, osim_joints: &[String], osim_bodies: &[String]) -> Layout {
    let names = joint_names(model);
    let has = |n: &str| names.iter().any(|x| x == n);
    let mut joints = Vec::new();
    for (cands, body, w) in DEFAULT_JOINTS {
        if !has(body) {
            continue;
        }
        if let Some(o) = cands.iter().find(|c| osim_joints.iter().any(|x| x == *c)) {
            joints.push(JointCorr {
                opensim: o.to_string(),
                body: body.to_string(),
                weight: w,
                offset: [0.0; 3],
            });
        }
    }
    let mut retarget = Vec::new();
    for (joint, cands) in DEFAULT_RETARGET {
        if !has(joint) {
            continue;
        }
        if let Some(b) = cands.iter().find(|c| osim_bodies.iter().any(|x| x == *c)) {
            retarget.push(RetargetPair {
                joint: joint.to_string(),
                opensim_body: b.to_string(),
            });
        }
    }
    Layout {
        body_vertices: model.num_verts,
        markers: Vec::new(),
        joints,
        retarget,
    }
}

/// Closest point of triangle (a, b, c) to p, as barycentric coordinates
/// (Ericson, Real-Time Collision Detection, 5.1.5).
pub fn closest_on_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> [f64; 3] {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return [1.0, 0.0, 0.0];
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return [0.0, 1.0, 0.0];
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return [1.0 - v, v, 0.0];
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return [0.0, 0.0, 1.0];
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return [1.0 - w, 0.0, w];
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return [0.0, 1.0 - w, w];
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    [1.0 - v - w, v, w]
}

/// Markers as their nearest surface points on a posed mesh `verts [V*3]`,
/// each among the triangles `allowed(marker, vertex)` accepts for all three
/// corners — so that a pelvis marker does not land on the hanging hand
/// beside it, nor a foot marker on the skate. A marker `distance_from_skin`
/// outside the skin has the same nearest surface point as its foot on the
/// skin, so the distance only enters the layout.
pub fn nearest_surface(
    names: &[String],
    targets: &[DVec3],
    verts: &[f64],
    faces: &[u32],
    distance_from_skin: f64,
    allowed: &dyn Fn(usize, u32) -> bool,
) -> Vec<MarkerCorr> {
    let vtx = |i: u32| {
        DVec3::new(
            verts[3 * i as usize],
            verts[3 * i as usize + 1],
            verts[3 * i as usize + 2],
        )
    };
    names
        .iter()
        .zip(targets)
        .enumerate()
        .map(|(mi, (name, &p))| {
            let mut best = (f64::INFINITY, [0u32; 3], [1.0, 0.0, 0.0]);
            for t in faces.chunks_exact(3) {
                if !t.iter().all(|&v| allowed(mi, v)) {
                    continue;
                }
                let (a, b, c) = (vtx(t[0]), vtx(t[1]), vtx(t[2]));
                // Cheap reject on the bounding box before the exact test.
                let lo = a.min(b).min(c);
                let hi = a.max(b).max(c);
                let q = p.clamp(lo, hi);
                if (q - p).length_squared() >= best.0 {
                    continue;
                }
                let bc = closest_on_triangle(p, a, b, c);
                let d = (a * bc[0] + b * bc[1] + c * bc[2] - p).length_squared();
                if d < best.0 {
                    best = (d, [t[0], t[1], t[2]], bc);
                }
            }
            MarkerCorr {
                name: name.clone(),
                triangle: best.1,
                barycentric: best.2,
                weight: 1.0,
                distance_from_skin,
            }
        })
        .collect()
}

/// Sets each marker's `distance_from_skin` to its target's height above its
/// surface point on the posed mesh `verts`, along the surface normal, within
/// `0..=max`: MoSh's latent marker, whose tangential place is the nearest
/// surface point and whose lift is measured rather than assumed. A marker
/// under the skin keeps lift 0 — that is the shape's error, not the marker's.
pub fn measure_lifts(markers: &mut [MarkerCorr], targets: &[DVec3], verts: &[f64], faces: &[u32], max: f64) {
    let normals = crate::body::lbs::vertex_normals(verts, faces);
    for (m, &p) in markers.iter_mut().zip(targets) {
        let n = m.blend(&normals).normalize_or_zero();
        m.distance_from_skin = n.dot(p - m.blend(verts)).clamp(0.0, max);
    }
}

/// Skin weights per vertex as (joint, weight) lists, the non-zero ones.
pub fn vertex_influences(model: &BodyModel) -> Vec<Vec<(usize, f64)>> {
    let nj = model.num_joints;
    model
        .weights
        .chunks(nj)
        .map(|row| {
            row.iter()
                .enumerate()
                .filter(|(_, &w)| w != 0.0)
                .map(|(j, &w)| (j, w))
                .collect()
        })
        .collect()
}

/// A layout resolved against one body model: joint indices and skin
/// influences, ready to build residual points for any shape.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// The layout.
    pub layout: Layout,
    /// Body joint index per joint correspondence.
    pub joint_index: Vec<usize>,
    /// Body joint tree.
    pub tree: Tree,
    /// Skin influences per vertex.
    pub infl: Vec<Vec<(usize, f64)>>,
    /// Per marker: its lift off the skin in the rest pose, the distance along
    /// the template's surface normal at its point. Taken from the template
    /// (β = 0) so that it does not change with shape: the marker stays linear
    /// in β and the shape Jacobian exact; a girth change barely turns a
    /// normal.
    pub lift: Vec<DVec3>,
}

impl Resolved {
    /// Resolves names to indices (the layout was checked on load or built
    /// from this model's names).
    pub fn new(model: &BodyModel, layout: Layout) -> Result<Resolved> {
        let names = joint_names(model);
        let joint_index = layout
            .joints
            .iter()
            .map(|j| {
                names
                    .iter()
                    .position(|n| n == &j.body)
                    .ok_or_else(|| Error::Invalid(format!("the body has no joint '{}'", j.body)))
            })
            .collect::<Result<Vec<_>>>()?;
        let normals = crate::body::lbs::vertex_normals(&model.v_template, &model.faces);
        let lift = layout
            .markers
            .iter()
            .map(|m| m.blend(&normals).normalize_or_zero() * m.distance_from_skin)
            .collect();
        Ok(Resolved {
            tree: Tree::new(&model.parents)?,
            infl: vertex_influences(model),
            lift,
            layout,
            joint_index,
        })
    }

    /// Number of residual points: markers, then joints.
    pub fn num_points(&self) -> usize {
        self.layout.markers.len() + self.layout.joints.len()
    }

    /// Residual weight per point.
    pub fn weights(&self) -> Vec<f64> {
        self.layout
            .markers
            .iter()
            .map(|m| m.weight)
            .chain(self.layout.joints.iter().map(|j| j.weight))
            .collect()
    }

    /// Influences of every point for vertex positions `verts [V*3]` and rest
    /// joints `joints`, both either a shaped subject or one shape direction
    /// (then `offsets` is false: joint offsets and marker lifts do not change
    /// with shape). A marker's lift is added to every corner's rest position:
    /// the weights sum to one, so the marker is its skinned surface point
    /// plus the lift turned by the blended rotation, as MoSh++ skins its
    /// latent markers.
    pub fn influences(&self, verts: &[f64], joints: &[DVec3], offsets: bool) -> Vec<Vec<Influence>> {
        let vtx = |i: u32| {
            DVec3::new(
                verts[3 * i as usize],
                verts[3 * i as usize + 1],
                verts[3 * i as usize + 2],
            )
        };
        let mut out = Vec::with_capacity(self.num_points());
        for (m, &lift) in self.layout.markers.iter().zip(&self.lift) {
            let lift = if offsets { lift } else { DVec3::ZERO };
            let mut pt = Vec::new();
            for (c, &v) in m.triangle.iter().enumerate() {
                let b = m.barycentric[c];
                if b == 0.0 {
                    continue;
                }
                for &(j, w) in &self.infl[v as usize] {
                    pt.push(Influence {
                        x: vtx(v) + lift - joints[j],
                        joint: j,
                        w: b * w,
                    });
                }
            }
            out.push(pt);
        }
        for (jc, &j) in self.layout.joints.iter().zip(&self.joint_index) {
            out.push(vec![Influence {
                x: if offsets { DVec3::from(jc.offset) } else { DVec3::ZERO },
                joint: j,
                w: 1.0,
            }]);
        }
        out
    }

    /// Influences for a shaped subject.
    pub fn subject_points(&self, s: &Shaped) -> Vec<Vec<Influence>> {
        self.influences(&s.verts, &s.joints, true)
    }
}
