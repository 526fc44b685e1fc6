//! Stage 2: the body mesh fitted to the OpenSim skeleton.
//!
//! Per subject, on a standing frame of the scaled skeleton ([`fit_subject`]):
//!
//! 1. align: pose and shape from the joint correspondences alone, the root
//!    turned from OpenSim's axes (x forward, y up, z right) to the body's
//!    (z forward, y up, x left);
//! 2. place the markers: each OpenSim marker becomes the nearest surface
//!    point of the aligned mesh (unless a layout file gives them);
//! 3. refit pose and shape to markers and joints, and place again once.
//!
//! Per trial ([`TrialProblem`]): every frame's first guess turns each body
//! segment with the OpenSim body it follows (the rotation between the two
//! taken at the standing frame), then all frames are refined together by
//! Levenberg–Marquardt ([`solver::fit_frames`]), on the device
//! ([`gpu::GpuNormals`]) or the CPU ([`solver::CpuNormals`]).
//!
//! The errors are the method's eq. 3: the distance between each OpenSim
//! virtual marker and its point on the mesh, averaged over frames and
//! markers, and the same for the joint centres.

pub mod gaze;
pub mod gpu;
pub mod layout;
pub mod output;
pub mod points;
pub mod shape;
pub mod solver;
pub mod stage;

use crate::body::lbs::{pose_frame, Shaped};
use crate::body::BodyModel;
use crate::skeleton::fk::{KinematicProgram, Transform};
use crate::skeleton::model::Model;
use crate::solve::{self, Bounds, LmSettings};
use crate::{Error, Result};
use glam::{DMat3, DQuat, DVec3};
use layout::{default_joints, held_joints, joint_names, nearest_surface, Layout, MarkerCorr, Resolved};
use points::{joint_frames, Columns};
use shape::{ShapeProblem, VolumeTerm, BODY_DENSITY};
pub use solver::{FitSettings, FrameData, FrameFit};

/// Options of the subject (shape) fit.
#[derive(Debug, Clone)]
pub struct ShapeOptions {
    /// λ_β: metres of point error per standard deviation of shape.
    pub beta_prior: f64,
    /// λ_pose during the shape fit.
    pub pose_prior: f64,
    /// Weight of the mass (volume) term; 0 switches it off.
    pub volume_weight: f64,
    /// The subject's stature (m); `None`: estimated from the standing frame
    /// (C7 above the ankle centres, over 0.826 of stature: ANSUR II cervicale
    /// height 0.865 minus lateral malleolus height 0.039).
    pub stature: Option<f64>,
    /// Weight of the stature term; 0 switches it off.
    pub stature_weight: f64,
    /// A marker layout to use instead of placing markers automatically.
    pub layout: Option<Layout>,
    /// Marker centres' height above the skin for automatic placement (m);
    /// `None` measures it per marker on the standing frame.
    pub distance_from_skin: Option<f64>,
    /// The markers that are skin markers for the fit: those the IK task set
    /// applies with a weight above 0 ([`skin_markers`]). The others (joint
    /// centres computed in the lab, unreliable markers) are placed and
    /// reported but weigh nothing. `None`: every marker of the model.
    pub skin_markers: Option<Vec<String>>,
    /// Calibrate each joint correspondence's offset on the standing frame,
    /// as the method iterated the body's joint offsets against OpenSim's:
    /// the two skeletons put a joint centre in different places (SMPL's
    /// foot joint sits above OpenSim's toe joint), and a constant mismatch
    /// would pull every frame's pose against the markers. Not done for a
    /// `layout` that brings its own joints.
    pub joint_offsets: bool,
}

impl Default for ShapeOptions {
    fn default() -> Self {
        ShapeOptions {
            beta_prior: 0.003,
            pose_prior: 0.002,
            volume_weight: 0.02,
            stature: None,
            stature_weight: 1.0,
            layout: None,
            distance_from_skin: None,
            skin_markers: None,
            joint_offsets: true,
        }
    }
}

/// A rotation matrix as axis-angle with angle in [0, π].
pub fn log_rotation(m: DMat3) -> DVec3 {
    let q = DQuat::from_mat3(&m).normalize();
    let q = if q.w < 0.0 { -q } else { q };
    let v = DVec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s < 1e-12 {
        return 2.0 * v;
    }
    let angle = 2.0 * s.atan2(q.w);
    v / s * angle
}

fn mat(t: &Transform) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(t.r[0][0], t.r[1][0], t.r[2][0]),
        DVec3::new(t.r[0][1], t.r[1][1], t.r[2][1]),
        DVec3::new(t.r[0][2], t.r[1][2], t.r[2][2]),
    )
}

/// The body's axes in OpenSim's: body x (left) is OpenSim −z, y is y, body z
/// (forward) is OpenSim x.
fn body_to_opensim() -> DMat3 {
    DMat3::from_cols(DVec3::new(0.0, 0.0, -1.0), DVec3::Y, DVec3::X)
}

/// The OpenSim skeleton evaluated over frames: what the body is fitted to.
#[derive(Debug, Clone)]
pub struct SkeletonFrames {
    /// Marker names (model order).
    pub marker_names: Vec<String>,
    /// Joint names (model order).
    pub joint_names: Vec<String>,
    /// Body names (model order, ground first).
    pub body_names: Vec<String>,
    /// Markers per frame.
    pub markers: Vec<Vec<DVec3>>,
    /// Joint centres per frame.
    pub centres: Vec<Vec<DVec3>>,
    /// Body transforms per frame.
    pub bodies: Vec<Vec<Transform>>,
}

impl SkeletonFrames {
    /// FK of `model` at each coordinate vector.
    pub fn new(model: &Model, qs: &[Vec<f64>]) -> Result<SkeletonFrames> {
        let prog = KinematicProgram::new(model)?;
        let mut out = SkeletonFrames {
            marker_names: model.markers.iter().map(|m| m.name.clone()).collect(),
            joint_names: model.joints.iter().map(|j| j.name.clone()).collect(),
            body_names: model.bodies.iter().map(|b| b.name.clone()).collect(),
            markers: Vec::with_capacity(qs.len()),
            centres: Vec::with_capacity(qs.len()),
            bodies: Vec::with_capacity(qs.len()),
        };
        for q in qs {
            let p = prog.pose(q)?;
            out.markers.push(p.markers.iter().map(|&m| DVec3::from(m)).collect());
            out.centres
                .push(p.joint_centres.iter().map(|&m| DVec3::from(m)).collect());
            out.bodies.push(p.bodies);
        }
        Ok(out)
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.markers.len()
    }

    /// True without frames.
    pub fn is_empty(&self) -> bool {
        self.markers.is_empty()
    }

    /// Indices of a layout's points among the model's markers, then joints,
    /// resolved once for all frames.
    pub fn target_indices(&self, layout: &Layout) -> Result<Vec<(bool, usize)>> {
        let mut out = Vec::with_capacity(layout.markers.len() + layout.joints.len());
        for m in &layout.markers {
            let i = self.marker_names.iter().position(|n| n == &m.name).ok_or_else(|| {
                Error::Invalid(format!("the layout's marker '{}' is not in the OpenSim model", m.name))
            })?;
            out.push((true, i));
        }
        for j in &layout.joints {
            let i = self.joint_names.iter().position(|n| n == &j.opensim).ok_or_else(|| {
                Error::Invalid(format!(
                    "the layout's joint '{}' is not in the OpenSim model",
                    j.opensim
                ))
            })?;
            out.push((false, i));
        }
        Ok(out)
    }

    /// Targets at frame `f` for indices from [`SkeletonFrames::target_indices`].
    pub fn targets_at(&self, idx: &[(bool, usize)], f: usize) -> Vec<DVec3> {
        idx.iter()
            .map(|&(marker, i)| if marker { self.markers[f][i] } else { self.centres[f][i] })
            .collect()
    }

    /// Targets of a layout's points in frame `f`: markers, then joints.
    pub fn targets(&self, layout: &Layout, f: usize) -> Result<Vec<DVec3>> {
        Ok(self.targets_at(&self.target_indices(layout)?, f))
    }

    fn body(&self, name: &str) -> Option<usize> {
        self.body_names.iter().position(|n| n == name)
    }
}

/// A subject's fitted shape and what its trials start from.
#[derive(Debug, Clone)]
pub struct SubjectFit {
    /// Shape coefficients.
    pub betas: Vec<f64>,
    /// Marker and joint correspondences.
    pub layout: Layout,
    /// Pose at the standing frame `[J]`.
    pub static_theta: Vec<DVec3>,
    /// Translation at the standing frame.
    pub static_t: DVec3,
    /// Per body joint: the OpenSim body it follows and the rotation from that
    /// body's frame to the joint's (world) frame at the standing frame.
    pub calib: Vec<Option<(usize, DMat3)>>,
    /// The body's root joint in the OpenSim pelvis frame.
    pub root_in_pelvis: DVec3,
    /// Distance of every point to its target at the standing frame.
    pub static_errors: Vec<f64>,
    /// Length of each joint correspondence's calibrated offset (layout
    /// order; zero when offsets were not calibrated).
    pub joint_offsets: Vec<f64>,
}

/// The markers an IK task set makes skin markers for stage 2: tasks with
/// `apply` true and a weight above 0, in task order. OpenSim's IK ignores a
/// marker without a task, so such a marker is not one either.
pub fn skin_markers(tasks: &crate::kinematics::ik::setup::TaskSet) -> Vec<String> {
    tasks
        .markers
        .iter()
        .filter(|t| t.apply && t.weight > 0.0)
        .map(|t| t.name.clone())
        .collect()
}

/// Which joints a set of points depends on, excluding held ones.
fn effective(res: &Resolved, held: &[bool]) -> Vec<bool> {
    let mut mask = 0u64;
    for m in &res.layout.markers {
        for (&v, &b) in m.triangle.iter().zip(&m.barycentric) {
            if b != 0.0 {
                for &(j, _) in &res.infl[v as usize] {
                    mask |= res.tree.anc[j];
                }
            }
        }
    }
    for (jc, &j) in res.layout.joints.iter().zip(&res.joint_index) {
        let own = if jc.offset == [0.0; 3] { 1u64 << j } else { 0 };
        mask |= res.tree.anc[j] & !own;
    }
    (0..held.len()).map(|j| (mask >> j) & 1 == 1 && !held[j]).collect()
}

fn skate_mask(model: &BodyModel) -> Vec<bool> {
    let skates = crate::body::model::PART_NAMES.iter().position(|&p| p == "skates");
    match (&model.part_labels, skates) {
        (Some(l), Some(s)) => l.iter().map(|&x| x as usize == s).collect(),
        _ => vec![false; model.num_verts],
    }
}

/// The skeleton's mass without skates (bodies named `skate*` are equipment).
fn body_mass(model: &Model) -> f64 {
    model
        .bodies
        .iter()
        .filter(|b| !b.name.starts_with("skate"))
        .map(|b| b.mass)
        .sum()
}

/// The body joints (as a bit mask) whose segments may carry a marker of
/// OpenSim body `b`: the joints that follow b (or, for a body nothing follows,
/// like the ulna or the patella, those following its nearest relative), their
/// parents and their children.
fn segment_joints(body: &BodyModel, names: &[String], osim: &Model, l: &Layout, b: usize) -> u64 {
    let follows = |b: usize| -> u64 {
        let name = &osim.bodies[b].name;
        l.retarget
            .iter()
            .filter(|r| &r.opensim_body == name)
            .filter_map(|r| names.iter().position(|n| n == &r.joint))
            .fold(0u64, |m, j| m | 1 << j)
    };
    let mut m = follows(b);
    if m == 0 {
        for j in osim.joints.iter().filter(|j| j.parent.body == b) {
            m |= follows(j.child.body);
        }
    }
    if m == 0 {
        if let Some(j) = osim.joints.iter().find(|j| j.child.body == b) {
            m = follows(j.parent.body);
        }
    }
    let mut out = m;
    for j in 0..body.num_joints {
        if let Some(p) = body.parents[j] {
            if m >> j & 1 == 1 {
                out |= 1 << p;
            }
            if m >> p & 1 == 1 {
                out |= 1 << j;
            }
        }
    }
    out
}

/// Stature from a standing frame: the C7 marker's height above the ankle
/// centres over 0.826 (ANSUR II: cervicale 0.865, lateral malleolus 0.039 of
/// stature). `None` without a C7 marker or ankle joints.
pub fn estimate_stature(sk: &SkeletonFrames, f: usize) -> Option<f64> {
    let c7 = sk.marker_names.iter().position(|n| n == "C7")?;
    let ankles: Vec<f64> = ["ankle_r", "ankle_l"]
        .iter()
        .filter_map(|a| sk.joint_names.iter().position(|n| n == a))
        .map(|i| sk.centres[f][i].y)
        .collect();
    if ankles.is_empty() {
        return None;
    }
    let ankle = ankles.iter().sum::<f64>() / ankles.len() as f64;
    let h = (sk.markers[f][c7].y - ankle) / 0.826;
    (h > 0.5 && h < 2.6).then_some(h)
}

/// λ_pose of the joints-only alignment (m per radian).
const ALIGN_POSE_PRIOR: f64 = 0.03;

/// Limb bones whose direction the first guess takes from the OpenSim joint
/// centres: (joint, the joint at the bone's far end).
const SWING: [(&str, &str); 8] = [
    ("right_hip", "right_knee"),
    ("left_hip", "left_knee"),
    ("right_knee", "right_ankle"),
    ("left_knee", "left_ankle"),
    ("right_shoulder", "right_elbow"),
    ("left_shoulder", "left_elbow"),
    ("right_elbow", "right_wrist"),
    ("left_elbow", "left_wrist"),
];

/// Turns the limbs of the first guess (rest pose, root aligned) along the
/// OpenSim bones by the smallest rotations. From the T-pose the arms must
/// come down about 80°; left to the solver, the collar and shoulder can
/// share that in a twisted minimum (observed: collars −100°, shoulders
/// +120°), which the pose prior is too weak to prevent.
fn swing_limbs(
    body: &BodyModel,
    names: &[String],
    l: &Layout,
    sk: &SkeletonFrames,
    f: usize,
    rest: &Shaped,
    theta: &mut [DVec3],
) {
    let centre = |body_joint: &str| -> Option<DVec3> {
        let jc = l.joints.iter().find(|j| j.body == body_joint)?;
        let i = sk.joint_names.iter().position(|n| n == &jc.opensim)?;
        Some(sk.centres[f][i])
    };
    let index = |n: &str| names.iter().position(|x| x == n);
    for (a, b) in SWING {
        let (Some(ja), Some(jb), Some(ca), Some(cb)) = (index(a), index(b), centre(a), centre(b)) else {
            continue;
        };
        let tree = match points::Tree::new(&body.parents) {
            Ok(t) => t,
            Err(_) => return,
        };
        let fr = joint_frames(&tree, &rest.joints, theta);
        let parent_rot = body.parents[ja].map_or(DMat3::IDENTITY, |p| fr.rot[p]);
        let bone = (rest.joints[jb] - rest.joints[ja]).normalize_or_zero();
        let want = (parent_rot.transpose() * (cb - ca)).normalize_or_zero();
        if bone == DVec3::ZERO || want == DVec3::ZERO {
            continue;
        }
        theta[ja] = log_rotation(DMat3::from_quat(DQuat::from_rotation_arc(bone, want)));
    }
}

/// The shape fit's first guess: the rest pose with the root turned into
/// OpenSim's axes and placed at the middle of the hip centres (or the
/// pelvis origin), the limbs swung towards the skeleton's.
fn first_guess(
    body: &BodyModel,
    names: &[String],
    base: &Layout,
    sk: &SkeletonFrames,
    f: usize,
    (pelvis, root): (usize, usize),
) -> (Vec<DVec3>, DVec3) {
    // First guess: rest pose, root turned into OpenSim's axes, root joint at
    // the middle of the hip centres (or the pelvis origin).
    let rest = Shaped::new(body, &[]);
    let mut theta = vec![DVec3::ZERO; body.num_joints];
    theta[root] = log_rotation(mat(&sk.bodies[f][pelvis]) * body_to_opensim());
    let hips: Vec<DVec3> = ["hip_r", "hip_l"]
        .iter()
        .filter_map(|h| sk.joint_names.iter().position(|n| n == h))
        .map(|i| sk.centres[f][i])
        .collect();
    let anchor = if hips.len() == 2 {
        (hips[0] + hips[1]) * 0.5
    } else {
        DVec3::from(sk.bodies[f][pelvis].p)
    };
    let t = anchor - rest.joints[root];
    swing_limbs(body, names, base, sk, f, &rest, &mut theta);
    (theta, t)
}

/// Fits shape and places markers on the standing frame `f` of `sk`.
pub fn fit_subject(
    body: &BodyModel,
    osim: &Model,
    sk: &SkeletonFrames,
    f: usize,
    opts: &ShapeOptions,
) -> Result<SubjectFit> {
    let names = joint_names(body);
    let held = held_joints(&names);
    let base = default_joints(body, &sk.joint_names, &sk.body_names);
    if base.joints.len() < 4 {
        return Err(Error::Invalid(format!(
            "only {} joints of the OpenSim model match the body's ({}); a layout file must name the joint correspondences",
            base.joints.len(),
            base.joints.iter().map(|j| j.opensim.as_str()).collect::<Vec<_>>().join(", ")
        )));
    }
    let skate = skate_mask(body);
    let faces: Vec<[u32; 3]> = body
        .faces
        .chunks_exact(3)
        .filter(|t| !t.iter().all(|&v| skate[v as usize]))
        .map(|t| [t[0], t[1], t[2]])
        .collect();
    let mass = body_mass(osim);
    let volume = (opts.volume_weight > 0.0 && mass > 0.0).then(|| VolumeTerm {
        target: mass / BODY_DENSITY,
        weight: opts.volume_weight,
        faces: faces.clone(),
    });
    let stature = opts.stature.or_else(|| estimate_stature(sk, f));
    let stature_term = (opts.stature_weight > 0.0)
        .then_some(())
        .and(stature)
        .map(|h| shape::StatureTerm {
            target: h,
            weight: opts.stature_weight,
            verts: (0..body.num_verts).filter(|&v| !skate[v]).collect(),
        });
    let pelvis = sk
        .body("pelvis")
        .ok_or_else(|| Error::Invalid("the OpenSim model has no body 'pelvis'".into()))?;
    let root = body.parents.iter().position(|p| p.is_none()).unwrap_or(0);
    let (mut theta, mut t) = first_guess(body, &names, &base, sk, f, (pelvis, root));
    let mut betas = vec![0.0; body.num_betas];

    // Unweighted distance of every point to its target at a solution.
    let distances = |res: &Resolved, targets: &[DVec3], theta: &[DVec3], t: DVec3, betas: &[f64]| -> Vec<f64> {
        let subj = Shaped::new(body, betas);
        let pts = res.subject_points(&subj);
        let fr = joint_frames(&res.tree, &subj.joints, theta);
        let (p, _) = points::posed_points(&res.tree, &fr, &pts, t, None);
        p.iter().zip(targets).map(|(a, b)| (*a - *b).length()).collect()
    };
    let solve_stage = |layout: &Layout,
                       pose_prior: f64,
                       theta: &mut Vec<DVec3>,
                       t: &mut DVec3,
                       betas: &mut Vec<f64>|
     -> Result<Vec<f64>> {
        let res = Resolved::new(body, layout.clone())?;
        let free = effective(&res, &held);
        let cols = Columns::new(body.num_joints, &free);
        let targets = sk.targets(layout, f)?;
        let weights = res.weights();
        let mut prob = ShapeProblem::new(
            body,
            &res,
            cols.clone(),
            targets,
            weights,
            opts.beta_prior,
            pose_prior,
            volume.clone(),
        );
        prob.held = theta.clone();
        prob.stature = stature_term.clone();
        let mut x0 = cols.pack(theta, *t);
        x0.extend_from_slice(betas);
        let n = x0.len();
        let st = LmSettings {
            max_iterations: 200,
            initial_lambda: 1e-2,
            step_tolerance: 1e-10,
            cost_tolerance: 1e-12,
            gradient_tolerance: 1e-14,
            max_step: f64::INFINITY,
        };
        let rep = solve::solve(&mut prob, x0, &Bounds::unbounded(n), &st)?;
        let nc = cols.len();
        let (th, tt) = cols.unpack(&rep.x[..nc], theta);
        *theta = th;
        *t = tt;
        betas.copy_from_slice(&rep.x[nc..]);
        Ok(distances(&res, &prob.targets, theta, *t, betas))
    };

    // Where each marker may land: vertices whose strongest joint is one of
    // those that follow the marker's OpenSim body, or their neighbours. The
    // boots count: on a skater the malleolus and metatarsal markers sit on
    // them (the boot is bound to the ankle, so only shank and foot markers
    // can reach it).
    let dominant: Vec<usize> = layout::vertex_influences(body)
        .iter()
        .map(|v| {
            v.iter()
                .fold((0, f64::MIN), |b, &(j, w)| if w > b.1 { (j, w) } else { b })
                .0
        })
        .collect();
    let marker_joints: Vec<u64> = osim
        .markers
        .iter()
        .map(|m| segment_joints(body, &names, osim, &base, m.frame.body))
        .collect();
    // 1. Joints only.
    // The joints alone leave the spine and collars free to twist (two
    // shoulder centres for five joints), so the alignment holds them close
    // to the rest pose with a strong prior; the markers then decide.
    solve_stage(&base, ALIGN_POSE_PRIOR, &mut theta, &mut t, &mut betas)?;
    // 2–4. Markers placed on the aligned surface, refit; placed again with
    // their lifts measured, refit; once more (the lifts moved the shape).
    let marker_targets: Vec<DVec3> = sk.markers[f].clone();
    let place = |theta: &[DVec3], t: DVec3, betas: &[f64], lift: Option<f64>| {
        let subj = Shaped::new(body, betas);
        let mut verts = vec![0.0; body.num_verts * 3];
        let mut joints = vec![0.0; body.num_joints * 3];
        let pose: Vec<[f64; 3]> = theta.iter().map(|v| v.to_array()).collect();
        pose_frame(body, &subj, &pose, t.to_array(), false, &mut verts, &mut joints);
        let mut m = nearest_surface(
            &sk.marker_names,
            &marker_targets,
            &verts,
            &body.faces,
            lift.unwrap_or(0.0),
            &|m, v| marker_joints[m] >> dominant[v as usize] & 1 == 1,
        );
        if lift.is_none() {
            layout::measure_lifts(&mut m, &marker_targets, &verts, &body.faces, layout::MAX_MEASURED_LIFT);
        }
        m
    };
    let unweight = |markers: &mut Vec<MarkerCorr>| {
        if let Some(skin) = &opts.skin_markers {
            for m in markers.iter_mut().filter(|m| !skin.contains(&m.name)) {
                m.weight = 0.0;
            }
        }
    };
    let mut layout = base.clone();
    let mut errors = Vec::new();
    let own_joints = opts.layout.as_ref().is_some_and(|l| !l.joints.is_empty());
    match &opts.layout {
        Some(l) => {
            layout.markers = l.markers.clone();
            unweight(&mut layout.markers);
            if own_joints {
                layout.joints = l.joints.clone();
            }
            if !l.retarget.is_empty() {
                layout.retarget = l.retarget.clone();
            }
            errors = solve_stage(&layout, opts.pose_prior, &mut theta, &mut t, &mut betas)?;
        }
        None => {
            for _ in 0..3 {
                // Lifts are measured from the first placement on, on the
                // joints-only alignment too: a marker that body does not
                // reach yet (a cluster plate's, far off the thigh) then
                // floats instead of inflating the limb under it. Girth is
                // the mass term's to set; a marker under the skin (lift 0)
                // still pulls the surface in.
                layout.markers = place(&theta, t, &betas, opts.distance_from_skin);
                unweight(&mut layout.markers);
                errors = solve_stage(&layout, opts.pose_prior, &mut theta, &mut t, &mut betas)?;
            }
        }
    }
    let mut joint_offsets = vec![0.0; layout.joints.len()];
    if opts.joint_offsets && !own_joints {
        // Each offset is the standing frame's mismatch in the body joint's
        // rest frame. The shape and pose are fitted once more with the
        // markers deciding what the joints no longer pull at, and the
        // offsets measured again at that solution.
        let calibrate = |layout: &mut Layout, theta: &[DVec3], t: DVec3, betas: &[f64]| -> Result<Vec<f64>> {
            let subj = Shaped::new(body, betas);
            let tree = points::Tree::new(&body.parents)?;
            let fr = joint_frames(&tree, &subj.joints, theta);
            let targets = sk.targets(layout, f)?;
            let nm = layout.markers.len();
            let mut lengths = vec![0.0; layout.joints.len()];
            for (k, jc) in layout.joints.iter_mut().enumerate() {
                let Some(j) = names.iter().position(|n| n == &jc.body) else {
                    continue;
                };
                let off = fr.rot[j].transpose() * (targets[nm + k] - (fr.centre[j] + t));
                jc.offset = off.to_array();
                lengths[k] = off.length();
            }
            Ok(lengths)
        };
        calibrate(&mut layout, &theta, t, &betas)?;
        solve_stage(&layout, opts.pose_prior, &mut theta, &mut t, &mut betas)?;
        joint_offsets = calibrate(&mut layout, &theta, t, &betas)?;
        let res = Resolved::new(body, layout.clone())?;
        errors = distances(&res, &sk.targets(&layout, f)?, &theta, t, &betas);
    }
    // Calibration of the first guess.
    let subj = Shaped::new(body, &betas);
    let tree = points::Tree::new(&body.parents)?;
    let fr = joint_frames(&tree, &subj.joints, &theta);
    let mut calib = vec![None; body.num_joints];
    for r in &layout.retarget {
        let (Some(j), Some(b)) = (names.iter().position(|n| n == &r.joint), sk.body(&r.opensim_body)) else {
            continue;
        };
        calib[j] = Some((b, mat(&sk.bodies[f][b]).transpose() * fr.rot[j]));
    }
    let root_world = subj.joints[root] + t;
    let root_in_pelvis = DVec3::from(sk.bodies[f][pelvis].inverse().apply(root_world.to_array()));
    Ok(SubjectFit {
        betas,
        layout,
        static_theta: theta,
        static_t: t,
        calib,
        root_in_pelvis,
        static_errors: errors,
        joint_offsets,
    })
}

/// One trial set up for the pose fit.
pub struct TrialProblem {
    /// Frame data (targets shifted to each frame's origin).
    pub data: FrameData,
    /// First guess per frame.
    pub x0: Vec<Vec<f64>>,
    /// Origin subtracted from frame f's targets and translation (the OpenSim
    /// pelvis origin), so that f32 device arithmetic works near zero.
    pub origins: Vec<DVec3>,
    /// The root joint.
    pub root: usize,
    /// Number of marker points (the first points).
    pub num_markers: usize,
}

impl TrialProblem {
    /// Targets, parameter layout and first guesses for every frame of `sk`.
    pub fn new(body: &BodyModel, subject: &SubjectFit, sk: &SkeletonFrames) -> Result<TrialProblem> {
        let names = joint_names(body);
        let held = held_joints(&names);
        let res = Resolved::new(body, subject.layout.clone())?;
        let free = effective(&res, &held);
        let cols = Columns::new(body.num_joints, &free);
        let subj = Shaped::new(body, &subject.betas);
        let root = body.parents.iter().position(|p| p.is_none()).unwrap_or(0);
        let pelvis = sk
            .body("pelvis")
            .ok_or_else(|| Error::Invalid("the OpenSim model has no body 'pelvis'".into()))?;
        let idx = sk.target_indices(&subject.layout)?;
        let mut targets = Vec::with_capacity(sk.len());
        let mut origins = Vec::with_capacity(sk.len());
        let mut x0 = Vec::with_capacity(sk.len());
        for f in 0..sk.len() {
            let o = DVec3::from(sk.bodies[f][pelvis].p);
            origins.push(o);
            targets.push(sk.targets_at(&idx, f).into_iter().map(|p| p - o).collect());
            // Segment rotations from the OpenSim bodies, local rotations from them.
            let mut rot = vec![DMat3::IDENTITY; body.num_joints];
            let mut theta = subject.static_theta.clone();
            for j in 0..body.num_joints {
                let parent = body.parents[j].map_or(DMat3::IDENTITY, |p| rot[p]);
                match (subject.calib[j], free[j]) {
                    (Some((b, c)), true) => {
                        rot[j] = mat(&sk.bodies[f][b]) * c;
                        theta[j] = log_rotation(parent.transpose() * rot[j]);
                    }
                    _ => rot[j] = parent * crate::body::lbs::rodrigues(theta[j].to_array()),
                }
            }
            let root_world = DVec3::from(sk.bodies[f][pelvis].apply(subject.root_in_pelvis.to_array()));
            let t = root_world - subj.joints[root] - o;
            x0.push(cols.pack(&theta, t));
        }
        let data = FrameData {
            tree: res.tree.clone(),
            rest_joints: subj.joints.clone(),
            points: res.subject_points(&subj),
            weights: res.weights(),
            cols,
            held: subject.static_theta.clone(),
            targets,
        };
        Ok(TrialProblem {
            data,
            x0,
            origins,
            root,
            num_markers: subject.layout.markers.len(),
        })
    }

    /// Poses `[F][J]` and translations `[F]` (origin restored) from solutions.
    pub fn unpack(&self, xs: &[Vec<f64>]) -> (Vec<Vec<DVec3>>, Vec<DVec3>) {
        xs.iter()
            .zip(&self.origins)
            .map(|(x, o)| {
                let (th, t) = self.data.cols.unpack(x, &self.data.held);
                (th, t + *o)
            })
            .unzip()
    }

    /// Distances of every point in every frame at solutions `xs`.
    pub fn distances(&self, xs: &[Vec<f64>]) -> Vec<Vec<f64>> {
        xs.iter().enumerate().map(|(f, x)| self.data.distances(f, x)).collect()
    }
}

/// Eq. 3 per point: mean distance over frames.
pub fn mean_per_point(d: &[Vec<f64>]) -> Vec<f64> {
    if d.is_empty() {
        return Vec::new();
    }
    let np = d[0].len();
    (0..np)
        .map(|p| d.iter().map(|r| r[p]).sum::<f64>() / d.len() as f64)
        .collect()
}

/// Mean of a slice (0 when empty).
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}
