//! The skater's skeletal model, written by odah as a real OpenSim model.
//!
//! Topology, coordinate names and joint conventions follow Rajagopal et al.
//! (2016), "Full-body musculoskeletal model for muscle-driven simulation of
//! human gait", IEEE TBME 63(10):2068–2079, so that every tool that reads a
//! Rajagopal motion reads a skater motion: pelvis ×6, hip ×3, knee with the
//! patellofemoral `knee_angle_*_beta` coupler, ankle, subtalar, mtp, lumbar ×3,
//! shoulder ×3, elbow, pro_sup and wrist ×2. The anatomical axes of the ankle,
//! subtalar and mtp joints (Inman's axes, via Delp et al. 1990, IEEE TBME
//! 37(8):757–767) and of the elbow, forearm and wrist (Holzbaur et al. 2005,
//! Ann Biomed Eng 33(6):829–840) are those of the Rajagopal model; segment
//! lengths, masses and inertias come from [`super::anthro`]. As in Rajagopal's
//! model, subtalar, mtp and the wrists are locked: the skate boot is stiff and
//! the method's marker set has no hand markers, so these cannot be measured.
//!
//! Two deliberate differences: the left hip's adduction and rotation axes are
//! mirrored (x → −x, y → −y), so that positive values mean anatomical
//! adduction and internal rotation on both sides, and each foot carries a
//! long-track skate (boot, bridge and blade) welded to the calcaneus.
//!
//! Frames are OpenSim's: x forward, y up, z to the right; every body frame is
//! parallel to ground in the default pose (standing, blades on the ice at
//! y = 0).

use super::anthro::{self, de_leva, harrington_hjc, Segment, Sex};
use crate::skeleton::functions::{Function, Spline};
use crate::skeleton::model::{
    Body, Coordinate, CouplerConstraint, FixedFrame, Joint, JointKind, Marker, Model, MotionType, TransformAxis,
};
use crate::skeleton::KinematicProgram;
use crate::{Error, Result};
use std::f64::consts::PI;

/// Who the model is built for.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Anthropometry {
    /// Which of de Leva's tables gives the proportions.
    pub sex: Sex,
    /// Stature (m), barefoot.
    pub stature: f64,
    /// Body mass (kg), without skates.
    pub mass: f64,
}

impl Default for Anthropometry {
    /// The generic skater: a male long-track skater of 1.80 m and 75 kg.
    fn default() -> Self {
        Anthropometry {
            sex: Sex::Male,
            stature: 1.80,
            mass: 75.0,
        }
    }
}

/// The skate as the motion generator needs it: the blade's contact line in
/// the skate body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkateGeometry {
    /// Blade length (m). Long-track blades are about 40–46 cm; 45 cm is a
    /// common adult length.
    pub blade_length: f64,
    /// Sole of the boot to the bottom of the blade (m): bridge plus blade.
    pub height: f64,
    /// Mass of one skate (boot, bridge, blade; kg).
    pub mass: f64,
}

impl Default for SkateGeometry {
    fn default() -> Self {
        SkateGeometry {
            blade_length: 0.45,
            height: 0.065,
            mass: 0.8,
        }
    }
}

impl SkateGeometry {
    /// Rear and front ends of the blade's bottom edge in the skate frame
    /// (origin at the middle of the edge, x along the blade).
    pub fn blade_ends(&self) -> [[f64; 3]; 2] {
        let h = 0.5 * self.blade_length;
        [[-h, 0.0, 0.0], [h, 0.0, 0.0]]
    }
}

/// The method's marker set (its Fig. 2 and Tables 2–3): 32 markers, of
/// which the medial knee and ankle markers and the ASISs are on the static
/// trial only (the crouched skater's thighs hide the ASISs, and medial
/// markers would strike the other leg).
pub const MARKERS: [&str; 32] = [
    "C7",
    "CLAV",
    "R_SAE",
    "L_SAE",
    "R_IAS",
    "L_IAS",
    "R_ICT",
    "L_ICT",
    "R_TROC",
    "L_TROC",
    "R_FLE",
    "L_FLE",
    "R_FME",
    "L_FME",
    "R_TTC",
    "L_TTC",
    "R_FAL",
    "L_FAL",
    "R_TAM",
    "L_TAM",
    "R_FM2",
    "L_FM2",
    "R_FM5",
    "L_FM5",
    "RLEL",
    "LLEL",
    "RMEL",
    "LMEL",
    "RFAradius",
    "LFAradius",
    "RFAulna",
    "LFAulna",
];

/// Markers present only in the static trial.
pub const STATIC_ONLY: [&str; 6] = ["R_IAS", "L_IAS", "R_FME", "L_FME", "R_TAM", "L_TAM"];

struct Builder {
    m: Model,
}

fn offset(name: Option<String>, body: usize, t: [f64; 3], o: [f64; 3]) -> FixedFrame {
    FixedFrame {
        offset_name: name,
        body,
        translation: t,
        orientation: o,
    }
}

fn lin() -> Function {
    Function::Linear {
        slope: 1.0,
        intercept: 0.0,
    }
}

fn axis(coord: Option<&str>, a: [f64; 3], f: Function) -> TransformAxis {
    TransformAxis {
        coordinates: coord.map(|c| vec![c.to_string()]).unwrap_or_default(),
        axis: a,
        function: f,
    }
}

fn fixed(a: [f64; 3]) -> TransformAxis {
    axis(None, a, Function::Constant(0.0))
}

impl Builder {
    fn body(&mut self, name: &str, mass: f64, com: [f64; 3], gyration: [f64; 3], length: f64) -> usize {
        // de Leva's radii: sagittal (about the antero-posterior axis, x),
        // transverse (medio-lateral, z), longitudinal (y).
        let i = |r: f64| mass * (r * length).powi(2);
        self.m.bodies.push(Body {
            name: name.into(),
            mass,
            mass_center: com,
            inertia: [i(gyration[0]), i(gyration[2]), i(gyration[1]), 0.0, 0.0, 0.0],
        });
        self.m.bodies.len() - 1
    }

    fn coord(&mut self, name: &str, joint: usize, range: [f64; 2], locked: bool) -> usize {
        let motion_type = if name.ends_with("_tx") || name.ends_with("_ty") || name.ends_with("_tz") {
            MotionType::Translational
        } else if name.ends_with("_beta") {
            MotionType::Coupled
        } else {
            MotionType::Rotational
        };
        self.m.coordinates.push(Coordinate {
            name: name.into(),
            joint,
            motion_type,
            default_value: 0.0,
            range,
            clamped: !name.ends_with("_beta"),
            locked,
            default_speed: 0.0,
        });
        self.m.coordinates.len() - 1
    }

    /// A joint whose parent and child offset frames share `orientation`, so
    /// the child body frame is parallel to the parent's at zero angle.
    #[allow(clippy::too_many_arguments)]
    fn joint(
        &mut self,
        name: &str,
        kind: JointKind,
        parent: usize,
        at: [f64; 3],
        child: usize,
        orientation: [f64; 3],
        coords: &[(&str, [f64; 2], bool)],
    ) -> usize {
        let j = self.m.joints.len();
        let pn = format!("{}_offset", self.m.bodies[parent].name);
        let cn = format!("{}_offset", self.m.bodies[child].name);
        let indices = coords.iter().map(|(n, r, l)| self.coord(n, j, *r, *l)).collect();
        self.m.joints.push(Joint {
            name: name.into(),
            kind,
            parent: offset(Some(pn), parent, at, orientation),
            child: offset(Some(cn), child, [0.0; 3], orientation),
            coordinates: indices,
        });
        j
    }

    fn marker(&mut self, name: &str, body: usize, location: [f64; 3]) {
        self.m.markers.push(Marker {
            name: name.into(),
            frame: offset(None, body, [0.0; 3], [0.0; 3]),
            location,
            fixed: false,
        });
    }
}

/// Three rotations (z, x, y: flexion, adduction, rotation) as a CustomJoint,
/// optionally followed by three translations.
fn rotations(names: [&str; 3], axes: [[f64; 3]; 3], translations: Option<[&str; 3]>) -> JointKind {
    let [a, b, c] = axes;
    let t = match translations {
        Some([x, y, z]) => [
            axis(Some(x), [1.0, 0.0, 0.0], lin()),
            axis(Some(y), [0.0, 1.0, 0.0], lin()),
            axis(Some(z), [0.0, 0.0, 1.0], lin()),
        ],
        None => [fixed([1.0, 0.0, 0.0]), fixed([0.0, 1.0, 0.0]), fixed([0.0, 0.0, 1.0])],
    };
    let [t1, t2, t3] = t;
    JointKind::Custom(Box::new([
        axis(Some(names[0]), a, lin()),
        axis(Some(names[1]), b, lin()),
        axis(Some(names[2]), c, lin()),
        t1,
        t2,
        t3,
    ]))
}

fn spline(x: &[f64], f: impl Fn(f64) -> f64) -> Result<Function> {
    let y = x.iter().map(|&v| f(v)).collect();
    Spline::simm(x.to_vec(), y)
        .map(Function::SimmSpline)
        .map_err(|e| Error::Invalid(format!("skater model spline: {e}")))
}

const DEG: f64 = PI / 180.0;

/// The sizes every part of the model is built from.
struct Proportions {
    sex: Sex,
    /// Stature over de Leva's reference stature.
    h: f64,
    /// Stature (m).
    stature: f64,
    /// Body mass (kg).
    body_mass: f64,
    /// Small landmark offsets scale with stature (k) or foot length (kf),
    /// relative to the adult male the Rajagopal landmarks were taken from.
    k: f64,
    kf: f64,
    /// Inter-ASIS width and pelvis depth (m). Inter-ASIS width ≈ 0.72 of
    /// the Drillis–Contini hip width (≈ 24 cm at 1.8 m) and pelvis depth
    /// ≈ 0.63 of that width are odah's assumptions, not table values.
    pw: f64,
    pd: f64,
}

impl Proportions {
    fn new(a: &Anthropometry) -> Proportions {
        let h = a.stature / anthro::reference_stature(a.sex);
        let pw = 0.72 * anthro::HIP_WIDTH * a.stature;
        Proportions {
            sex: a.sex,
            h,
            stature: a.stature,
            body_mass: a.mass,
            k: a.stature / 1.741,
            kf: de_leva(a.sex, Segment::Foot).length * h / 0.2581,
            pw,
            pd: 0.63 * pw,
        }
    }

    /// A segment's length (m).
    fn len(&self, s: Segment) -> f64 {
        de_leva(self.sex, s).length * self.h
    }

    /// A segment's mass (kg).
    fn mass(&self, s: Segment) -> f64 {
        de_leva(self.sex, s).mass * self.body_mass
    }
}

const R90: f64 = 90.0 * DEG;
const R120: f64 = 120.0 * DEG;

/// Builds the generic skater model for `a` with `skate` on both feet.
pub fn skater_model(a: &Anthropometry, skate: &SkateGeometry) -> Result<Model> {
    if !(1.2..=2.3).contains(&a.stature) || !(30.0..=150.0).contains(&a.mass) {
        return Err(Error::Invalid(format!(
            "skater anthropometry out of range: stature {} m (expected 1.2–2.3), mass {} kg (expected 30–150)",
            a.stature, a.mass
        )));
    }
    let p = Proportions::new(a);
    let mut b = Builder {
        m: Model {
            name: "odah_skater".into(),
            document_version: 40000,
            gravity: [0.0, -9.80665, 0.0],
            bodies: vec![Body {
                name: "ground".into(),
                mass: 0.0,
                mass_center: [0.0; 3],
                inertia: [0.0; 6],
            }],
            joints: vec![],
            coordinates: vec![],
            couplers: vec![],
            markers: vec![],
            skipped: vec![],
        },
    };
    let pelvis = b.pelvis(&p);
    for (side, s) in [("r", 1.0), ("l", -1.0)] {
        let tibia = b.thigh_and_shank(&p, pelvis, side, s)?;
        b.foot_and_skate(&p, skate, tibia, side, s);
    }
    let (torso, c7) = b.torso(&p, pelvis);
    for (side, s) in [("r", 1.0), ("l", -1.0)] {
        b.arm(&p, torso, c7, side, s);
    }
    let mut model = b.m;
    stand_on_blades(&mut model, skate)?;
    // Markers in the method's order, whatever order the builder made them in.
    let mut ordered = Vec::with_capacity(MARKERS.len());
    for name in MARKERS {
        let m = model.markers.iter().find(|m| m.name == name).cloned();
        ordered.push(m.ok_or_else(|| Error::Invalid(format!("skater model lacks marker {name}")))?);
    }
    model.markers = ordered;
    Ok(model)
}

impl Builder {
    /// The pelvis (origin midway between the ASISs) on its free joint.
    fn pelvis(&mut self, p: &Proportions) -> usize {
        let (sex, k, pw, pd) = (p.sex, p.k, p.pw, p.pd);
        let lt = de_leva(sex, Segment::LowerTrunk);
        let pelvis = self.body(
            "pelvis",
            p.mass(Segment::LowerTrunk),
            [-0.45 * pd, -0.2 * pw, 0.0],
            lt.gyration,
            p.len(Segment::LowerTrunk),
        );
        self.joint(
            "ground_pelvis",
            rotations(
                ["pelvis_tilt", "pelvis_list", "pelvis_rotation"],
                [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
                Some(["pelvis_tx", "pelvis_ty", "pelvis_tz"]),
            ),
            0,
            [0.0; 3],
            pelvis,
            [0.0; 3],
            &[
                ("pelvis_tilt", [-R90, R90], false),
                ("pelvis_list", [-R90, R90], false),
                ("pelvis_rotation", [-R90, R90], false),
                ("pelvis_tx", [-1000.0, 1000.0], false),
                ("pelvis_ty", [-1.0, 3.0], false),
                ("pelvis_tz", [-100.0, 100.0], false),
            ],
        );
        self.marker("R_IAS", pelvis, [0.0, 0.0, 0.5 * pw]);
        self.marker("L_IAS", pelvis, [0.0, 0.0, -0.5 * pw]);
        self.marker("R_ICT", pelvis, [-0.055 * k, 0.06 * k, 0.5 * pw + 0.015 * k]);
        self.marker("L_ICT", pelvis, [-0.055 * k, 0.06 * k, -0.5 * pw - 0.015 * k]);
        pelvis
    }

    /// Femur, tibia and patella of one side (`s` = 1 right, −1 left), with
    /// the hip, the knee and its patellofemoral coupler; returns the tibia.
    fn thigh_and_shank(&mut self, p: &Proportions, pelvis: usize, side: &str, s: f64) -> Result<usize> {
        let (sex, k, pw, pd) = (p.sex, p.k, p.pw, p.pd);
        let n = |base: &str| format!("{base}_{side}");
        let up = |base: &str| format!("{}_{base}", side.to_uppercase());
        let thigh = de_leva(sex, Segment::Thigh);
        let lth = p.len(Segment::Thigh);
        let femur = self.body(
            &n("femur"),
            p.mass(Segment::Thigh),
            [0.0, -thigh.com * lth, 0.0],
            thigh.gyration,
            lth,
        );
        let hjc = harrington_hjc(pw, pd, s);
        self.joint(
            &n("hip"),
            rotations(
                [&n("hip_flexion"), &n("hip_adduction"), &n("hip_rotation")],
                [[0.0, 0.0, 1.0], [s, 0.0, 0.0], [0.0, s, 0.0]],
                None,
            ),
            pelvis,
            hjc,
            femur,
            [0.0; 3],
            &[
                (&n("hip_flexion"), [-30.0 * DEG, R120 + 20.0 * DEG], false),
                (&n("hip_adduction"), [-60.0 * DEG, 30.0 * DEG], false),
                (&n("hip_rotation"), [-50.0 * DEG, 50.0 * DEG], false),
            ],
        );
        self.marker(&up("TROC"), femur, [-0.005 * k, -0.035 * k, s * 0.08 * k]);
        self.marker(&up("FLE"), femur, [0.0, -lth + 0.004 * k, s * 0.05 * k]);
        self.marker(&up("FME"), femur, [0.0, -lth + 0.004 * k, -s * 0.05 * k]);

        let shank = de_leva(sex, Segment::Shank);
        let lsh = p.len(Segment::Shank);
        let tibia = self.body(
            &n("tibia"),
            p.mass(Segment::Shank) - 0.0862 * k.powi(3),
            [0.0, -shank.com * lsh, 0.0],
            shank.gyration,
            lsh,
        );
        let knee_name = n("knee_angle");
        self.joint(
            &n("knee"),
            JointKind::Custom(Box::new([
                axis(Some(&knee_name), [0.0, 0.0, -1.0], lin()),
                fixed([1.0, 0.0, 0.0]),
                fixed([0.0, 1.0, 0.0]),
                fixed([1.0, 0.0, 0.0]),
                fixed([0.0, 1.0, 0.0]),
                fixed([0.0, 0.0, 1.0]),
            ])),
            femur,
            [0.0, -lth, 0.0],
            tibia,
            [0.0; 3],
            &[(&knee_name, [-10.0 * DEG, 150.0 * DEG], false)],
        );
        self.marker(&up("TTC"), tibia, [0.032 * k, -0.06 * k, 0.0]);
        self.marker(&up("FAL"), tibia, [-0.005 * k, -lsh + 0.011 * k, s * 0.053 * k]);
        self.marker(&up("TAM"), tibia, [0.006 * k, -lsh + 0.011 * k, -s * 0.038 * k]);

        // The patella follows the knee through the beta coupler, as in
        // Rajagopal's model; its path (a 5 cm arc in the trochlear groove)
        // is odah's simplification of that model's splines.
        let patella = self.body(
            &n("patella"),
            0.0862 * k.powi(3),
            [0.0018 * k, 0.0264 * k, 0.0],
            [0.3, 0.3, 0.3],
            0.05 * k,
        );
        let beta = format!("{knee_name}_beta");
        let knots: Vec<f64> = (0..=10).map(|i| i as f64 * 15.0 * DEG).collect();
        let pf = self.joint(
            &n("patellofemoral"),
            JointKind::Custom(Box::new([
                axis(Some(&beta), [0.0, 0.0, 1.0], spline(&knots, |x| -0.85 * x)?),
                fixed([0.0, 1.0, 0.0]),
                fixed([1.0, 0.0, 0.0]),
                axis(
                    Some(&beta),
                    [1.0, 0.0, 0.0],
                    spline(&knots, |x| 0.052 * k * (0.9 * x).cos())?,
                ),
                axis(
                    Some(&beta),
                    [0.0, 1.0, 0.0],
                    spline(&knots, |x| -0.011 * k - 0.03 * k * (0.9 * x).sin())?,
                ),
                fixed([0.0, 0.0, 1.0]),
            ])),
            femur,
            [0.0, -lth, 0.0],
            patella,
            [0.0; 3],
            &[(&beta, [-99999.9, 99999.9], false)],
        );
        let (ki, bi) = (
            self.m.coordinate_index(&knee_name).unwrap_or(0),
            self.m.joints[pf].coordinates[0],
        );
        self.m.couplers.push(CouplerConstraint {
            name: format!("patellofemoral_{knee_name}_con"),
            independent: ki,
            dependent: bi,
            function: lin(),
            scale_factor: 1.0,
            enforced: true,
        });
        Ok(tibia)
    }

    /// Talus, calcaneus, toes and the skate welded to the calcaneus.
    fn foot_and_skate(&mut self, p: &Proportions, skate: &SkateGeometry, tibia: usize, side: &str, s: f64) {
        let (sex, k, kf) = (p.sex, p.k, p.kf);
        let n = |base: &str| format!("{base}_{side}");
        let up = |base: &str| format!("{}_{base}", side.to_uppercase());
        let foot = de_leva(sex, Segment::Foot);
        let lf = p.len(Segment::Foot);
        let lsh = p.len(Segment::Shank);
        let talus = self.body(&n("talus"), 0.1 * kf.powi(3), [0.0; 3], [0.3, 0.3, 0.3], 0.05 * kf);
        self.joint(
            &n("ankle"),
            JointKind::Pin,
            tibia,
            [-0.01 * k, -lsh, 0.0],
            talus,
            [s * 0.175895, -s * 0.105208, 0.0186622],
            &[(&n("ankle_angle"), [-50.0 * DEG, 50.0 * DEG], false)],
        );
        let foot_mass = p.mass(Segment::Foot) - 0.1 * kf.powi(3);
        let calcn = self.body(
            &n("calcn"),
            0.85 * foot_mass,
            [foot.com * lf, 0.03 * kf, 0.0],
            foot.gyration,
            lf,
        );
        self.joint(
            &n("subtalar"),
            JointKind::Pin,
            talus,
            [-0.04877 * kf, -0.04195 * kf, s * 0.00792 * kf],
            calcn,
            [-s * 1.76819, s * 0.906223, 1.8196],
            &[(&n("subtalar_angle"), [-20.0 * DEG, 20.0 * DEG], true)],
        );
        self.marker(&up("FM2"), calcn, [0.170 * kf, 0.025 * kf, -s * 0.015 * kf]);
        self.marker(&up("FM5"), calcn, [0.145 * kf, 0.020 * kf, s * 0.050 * kf]);
        let toes = self.body(
            &n("toes"),
            0.15 * foot_mass,
            [0.0346 * kf, 0.006 * kf, -s * 0.0175 * kf],
            [0.3, 0.3, 0.3],
            0.06 * kf,
        );
        self.joint(
            &n("mtp"),
            JointKind::Pin,
            calcn,
            [0.1788 * kf, -0.002 * kf, s * 0.00108 * kf],
            toes,
            [-PI, s * 0.619901, 0.0],
            &[(&n("mtp_angle"), [-30.0 * DEG, 30.0 * DEG], true)],
        );
        // The skate frame's origin is the middle of the blade's bottom edge;
        // the blade runs from 5 cm behind the heel forwards.
        let skate_body = self.body(
            &n("skate"),
            skate.mass,
            [0.0, 0.5 * skate.height, 0.0],
            [0.3, 0.05, 0.3],
            skate.blade_length,
        );
        let sole = -0.02 * kf;
        self.joint(
            &n("skate_weld"),
            JointKind::Weld,
            calcn,
            [0.5 * skate.blade_length - 0.05, sole - skate.height, 0.0],
            skate_body,
            [0.0; 3],
            &[],
        );
    }

    /// Head, neck, thorax and abdomen as one body above the lumbar joint;
    /// returns it and the C7 landmark the shoulders hang from.
    fn torso(&mut self, p: &Proportions, pelvis: usize) -> (usize, [f64; 3]) {
        let (sex, k, pw, pd) = (p.sex, p.k, p.pw, p.pd);
        let lumbar = [-0.65 * pd, 0.33 * pw, 0.0];
        let mid_hip_below = lumbar[1] - harrington_hjc(pw, pd, 1.0)[1];
        let c7_y = p.len(Segment::Trunk) - mid_hip_below;
        let trunk = de_leva(sex, Segment::Trunk);
        let torso_mass = p.mass(Segment::Trunk) - p.mass(Segment::LowerTrunk) + p.mass(Segment::Head);
        let torso = self.body(
            "torso",
            torso_mass,
            [-0.03 * k, 0.55 * c7_y, 0.0],
            trunk.gyration,
            p.len(Segment::Trunk),
        );
        self.joint(
            "back",
            rotations(
                ["lumbar_extension", "lumbar_bending", "lumbar_rotation"],
                [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
                None,
            ),
            pelvis,
            lumbar,
            torso,
            [0.0; 3],
            &[
                ("lumbar_extension", [-R90, R90], false),
                ("lumbar_bending", [-R90, R90], false),
                ("lumbar_rotation", [-R90, R90], false),
            ],
        );
        let c7 = [-0.06 * k, c7_y, 0.0];
        self.marker("C7", torso, c7);
        self.marker("CLAV", torso, [c7[0] + 0.125 * k, c7_y - 0.055 * k, 0.0]);
        (torso, c7)
    }

    /// Humerus, ulna, radius and hand of one side.
    fn arm(&mut self, p: &Proportions, torso: usize, c7: [f64; 3], side: &str, s: f64) {
        let (sex, k) = (p.sex, p.k);
        let shoulder_half = 0.5 * anthro::SHOULDER_WIDTH * p.stature - 0.063 * k;
        let c7_y = c7[1];
        let n = |base: &str| format!("{base}_{side}");
        let up = side.to_uppercase();
        let gh = [c7[0] + 0.088 * k, c7_y - 0.0635 * k, s * shoulder_half];
        self.marker(
            &format!("{up}_SAE"),
            torso,
            [gh[0] - 0.006 * k, gh[1] + 0.0535 * k, s * (shoulder_half - 0.04 * k)],
        );
        let ua = de_leva(sex, Segment::UpperArm);
        let lua = p.len(Segment::UpperArm);
        let humerus = self.body(
            &n("humerus"),
            p.mass(Segment::UpperArm),
            [0.0, -ua.com * lua, 0.0],
            ua.gyration,
            lua,
        );
        self.joint(
            &n("acromial"),
            rotations(
                [&n("arm_flex"), &n("arm_add"), &n("arm_rot")],
                [[0.0, 0.0, 1.0], [s, 0.0, 0.0], [0.0, s, 0.0]],
                None,
            ),
            torso,
            gh,
            humerus,
            [0.0; 3],
            &[
                (&n("arm_flex"), [-R90 - 30.0 * DEG, R90 + 60.0 * DEG], false),
                (&n("arm_add"), [-R120, R90], false),
                (&n("arm_rot"), [-R90 - 30.0 * DEG, R90 + 30.0 * DEG], false),
            ],
        );
        let elbow = [0.0131 * k, -lua, -s * 0.0096 * k];
        self.marker(
            &format!("{up}LEL"),
            humerus,
            [elbow[0] + 0.002 * k, elbow[1] + 0.006 * k, elbow[2] + s * 0.0496 * k],
        );
        self.marker(
            &format!("{up}MEL"),
            humerus,
            [elbow[0] - 0.011 * k, elbow[1], elbow[2] - s * 0.036 * k],
        );
        let fa = de_leva(sex, Segment::Forearm);
        let lfa = p.len(Segment::Forearm);
        let half = 0.5 * p.mass(Segment::Forearm);
        let ulna = self.body(&n("ulna"), half, [0.0, -fa.com * lfa, 0.0], fa.gyration, lfa);
        self.joint(
            &n("elbow"),
            JointKind::Pin,
            humerus,
            elbow,
            ulna,
            [-s * 0.0228627, s * 0.228018, 0.0051689],
            &[(&n("elbow_flex"), [-5.0 * DEG, 150.0 * DEG], false)],
        );
        let radioulnar = [-0.0067 * k, -0.013 * k, s * 0.026 * k];
        let radius = self.body(&n("radius"), half, [0.0, -fa.com * lfa, 0.0], fa.gyration, lfa);
        self.joint(
            &n("radioulnar"),
            JointKind::Pin,
            ulna,
            radioulnar,
            radius,
            [-s * 1.56884, s * 0.056428, 1.53614],
            &[(&n("pro_sup"), [-R90, R90 + 10.0 * DEG], false)],
        );
        let wrist = [-0.0088 * k, -(lfa - 0.013 * k), s * 0.0136 * k];
        self.marker(
            &format!("{up}FAradius"),
            radius,
            [wrist[0] + 0.0093 * k, wrist[1] + 0.0108 * k, wrist[2] + s * 0.0364 * k],
        );
        self.marker(
            &format!("{up}FAulna"),
            radius,
            [wrist[0] - 0.0132 * k, wrist[1] + 0.0108 * k, wrist[2] - s * 0.0356 * k],
        );
        let hd = de_leva(sex, Segment::Hand);
        let lh = p.len(Segment::Hand);
        let hand = self.body(
            &n("hand"),
            p.mass(Segment::Hand),
            [0.0, -hd.com * lh, 0.0],
            hd.gyration,
            lh,
        );
        self.joint(
            &n("radius_hand"),
            JointKind::Universal,
            radius,
            wrist,
            hand,
            [-s * R90, 0.0, -s * R90],
            &[
                (&n("wrist_flex"), [-70.0 * DEG, 70.0 * DEG], true),
                (&n("wrist_dev"), [-25.0 * DEG, 35.0 * DEG], true),
            ],
        );
    }
}

/// Raises (or lowers) the default pelvis height so that the lowest blade
/// end is on the ice (y = 0) in the default pose — after building a model
/// and again after scaling one.
pub fn stand_on_blades(model: &mut Model, skate: &SkateGeometry) -> Result<()> {
    let pose = KinematicProgram::new(model)?.pose(&model.default_coordinates())?;
    let mut lowest = f64::INFINITY;
    for side in ["skate_r", "skate_l"] {
        let b = model
            .body_index(side)
            .ok_or_else(|| Error::Invalid(format!("model '{}' has no body '{side}'", model.name)))?;
        for e in skate.blade_ends() {
            lowest = lowest.min(pose.bodies[b].apply(e)[1]);
        }
    }
    let ty = model
        .coordinate_index("pelvis_ty")
        .ok_or_else(|| Error::Invalid(format!("model '{}' has no coordinate 'pelvis_ty'", model.name)))?;
    model.coordinates[ty].default_value -= lowest;
    Ok(())
}
