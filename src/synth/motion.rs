//! Long-track skating on the straight, as joint angles over time.
//!
//! Each leg repeats one stroke per cycle of two strokes (period `2 / f` for a
//! stroke rate `f`), the left half a cycle after the right. A leg's own phase
//! ψ ∈ [0, 1) runs through the phases Allinger & van den Bogert (1997, MSSE
//! 29(2):279–286) describe for the straights: glide (single support, leg
//! length nearly constant, ψ < `glide`), sideways push-off to near full knee
//! extension (`glide` ≤ ψ < `push_end`; its start overlaps the other leg's
//! early glide, the double support) and recovery, in which the leg is
//! brought back under the body and set down again. Knee, hip, trunk and arm
//! angles follow smooth periodic curves through a few key values per phase;
//! the pelvis sways sideways (the "sinus-wave trajectory of the upper body"
//! that sideward push-offs produce) and travels forward at the trial speed.
//!
//! The blades are kept on the ice by a small least-squares solve per frame
//! (numerical Jacobians of the model's own forward kinematics, minimised by
//! the project's LM solver, [`crate::solve`]): every blade in contact has
//! both ends of its edge at y = 0 — so it neither floats nor sinks and lies
//! flat along its length — by moving the pelvis height, the ankles and
//! per-leg hip-abduction and knee corrections, with the pelvis held near
//! its mid-glide height (`TY_PULL`). A recovering blade is set
//! down over the last quarter of its recovery and lifted just after toe-off
//! by contact weights ramped on a log scale, so both are continuous.
//! Sideways slip of the blade is not modelled.

use super::model::SkateGeometry;
use super::rng::Rng;
use crate::skeleton::fk::Pose;
use crate::skeleton::model::Model;
use crate::skeleton::KinematicProgram;
use crate::solve::{self, Bounds, LmSettings, NormalEquations, NormalSource};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

const DEG: f64 = PI / 180.0;

/// The method's self-selected speed classes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SpeedClass {
    /// Slow.
    Slow,
    /// Normal.
    Normal,
    /// Medium.
    Medium,
    /// Fast.
    Fast,
}

impl SpeedClass {
    /// All four, slowest first.
    pub const ALL: [SpeedClass; 4] = [
        SpeedClass::Slow,
        SpeedClass::Normal,
        SpeedClass::Medium,
        SpeedClass::Fast,
    ];

    /// Lower-case name, as in file names.
    pub fn name(self) -> &'static str {
        match self {
            SpeedClass::Slow => "slow",
            SpeedClass::Normal => "normal",
            SpeedClass::Medium => "medium",
            SpeedClass::Fast => "fast",
        }
    }
}

/// The method's arm conditions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmCondition {
    /// Both arms locked behind the back.
    Locked,
    /// One arm swinging, the other on the back.
    OneArm,
    /// Both arms swinging.
    BothArms,
}

impl ArmCondition {
    /// Name as in file names.
    pub fn name(self) -> &'static str {
        match self {
            ArmCondition::Locked => "locked",
            ArmCondition::OneArm => "one_arm",
            ArmCondition::BothArms => "both_arms",
        }
    }
}

/// How one skater skates one trial.
///
/// Sources of the defaults ([`Technique::for_class`]):
/// * stroke rate: 1.30 strokes/s for elite skaters on maximal 400 m laps
///   (Houdijk et al. 2000, MSSE 32(3):635–641), the anchor of the fast
///   class; slower classes lower it and lengthen the glide, as slower and
///   less trained skaters do (van Ingen Schenau et al. 1983, EJAP 50:343;
///   de Boer & Nilsen 1989, Calgary). The class speeds (8.5–12.5 m/s) and
///   rates below 1.3/s are odah's choices inside that range: the method
///   gives no numbers for its self-selected speeds.
/// * glide knee angle (included angle; 180° straight) 100–115° and trunk
///   15–25° above horizontal, smaller for faster skating (Stoter et al.
///   2020, PLoS ONE; Noordhof et al. 2013, IJSPP 8:188 define θ0, θ1);
///   push-off to beyond 160° (Song 2018, KJAB).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Technique {
    /// Mean forward speed (m/s).
    pub speed: f64,
    /// Strokes per second (one leg's push-off is one stroke).
    pub stroke_rate: f64,
    /// Included knee angle in the glide (deg).
    pub glide_knee: f64,
    /// Included knee angle at the end of the push-off (deg).
    pub push_knee: f64,
    /// Trunk angle above horizontal in the glide (deg).
    pub trunk: f64,
    /// Lateral excursion of the pelvis either side of the line (m).
    pub sway: f64,
    /// Hip abduction at the end of the push-off (deg).
    pub push_abduction: f64,
    /// End of the glide, as a fraction of the leg's cycle.
    pub glide: f64,
    /// End of the push-off (toe-off), as a fraction of the leg's cycle.
    pub push_end: f64,
}

impl Technique {
    /// The class's typical technique.
    pub fn for_class(c: SpeedClass) -> Technique {
        let (speed, stroke_rate, glide_knee, trunk, glide) = match c {
            SpeedClass::Slow => (8.5, 0.95, 114.0, 24.0, 0.47),
            SpeedClass::Normal => (10.0, 1.07, 110.0, 21.0, 0.46),
            SpeedClass::Medium => (11.2, 1.17, 107.0, 18.5, 0.45),
            SpeedClass::Fast => (12.5, 1.30, 104.5, 16.5, 0.44),
        };
        Technique {
            speed,
            stroke_rate,
            glide_knee,
            push_knee: 163.0,
            trunk,
            sway: 0.16,
            push_abduction: 32.0,
            glide,
            push_end: glide + 0.16,
        }
    }

    /// A skater's or trial's own variant: every parameter drawn around this
    /// one with relative spread `spread` (0.03 = 3 %), kept inside the
    /// published ranges.
    pub fn vary(&self, rng: &mut Rng, spread: f64) -> Technique {
        let mut v = |x: f64| x * (1.0 + rng.normal(0.0, spread).clamp(-2.5 * spread, 2.5 * spread));
        let glide = v(self.glide).clamp(0.38, 0.49);
        Technique {
            speed: v(self.speed),
            stroke_rate: v(self.stroke_rate),
            glide_knee: v(self.glide_knee).clamp(100.0, 115.0),
            push_knee: v(self.push_knee).clamp(158.0, 172.0),
            trunk: v(self.trunk).clamp(15.0, 25.0),
            sway: v(self.sway),
            push_abduction: v(self.push_abduction),
            glide,
            push_end: glide + v(self.push_end - self.glide).clamp(0.12, 0.2),
        }
    }
}

/// One trial to generate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrialSpec {
    /// How it is skated.
    pub technique: Technique,
    /// Arms.
    pub arms: ArmCondition,
    /// With one arm swinging: whether it is the right arm.
    pub swing_right: bool,
    /// Length (s).
    pub duration: f64,
    /// Frames per second.
    pub rate: f64,
    /// The right leg's phase ψ at t = 0.
    pub phase: f64,
    /// Pelvis x at t = 0 (m along the straight).
    pub start_x: f64,
}

/// A generated trial: every model coordinate (rad, m; model order) per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    /// Frame times (s).
    pub times: Vec<f64>,
    /// Coordinates per frame, couplers applied.
    pub q: Vec<Vec<f64>>,
    /// Per frame: which blades (right, left) are on the ice.
    pub contact: Vec<[bool; 2]>,
    /// Per frame: the legs' phases (right, left).
    pub phase: Vec<[f64; 2]>,
}

/// Pull (per m) of the pelvis height towards its mid-glide value, against
/// 1 per rad on a prescribed knee angle and 0.1 on a freed one: the pelvis
/// stays within a few millimetres of it (skaters keep low through the
/// stroke), so the pushing hip abducts and the landing knee bends instead of
/// the pelvis rising into the double support. At 1 it rose 4 cm there and
/// the landing knee straightened by 15° and bent again once loaded; at 3,
/// 2 cm.
const TY_PULL: f64 = 10.0;

/// One frame before its contact solve (see [`generate`]).
struct FrameSpec {
    /// Prescribed coordinates.
    q: Vec<f64>,
    /// The legs' phases (right, left).
    psis: [f64; 2],
    /// Per leg: 0 glide, 1 push-off, 2 recovery.
    mode: [u8; 2],
    /// Per leg: the weights of its terms in the contact solve.
    legs: [LegWeights; 2],
}

/// How strongly one leg's terms count in a frame's contact solve: smooth
/// functions of the leg's phase only, so the solution is smooth in time.
#[derive(Clone, Copy)]
struct LegWeights {
    /// Blade ends on the ice (a log-scale ramp, so the solution moves
    /// smoothly as a blade lands or lifts).
    contact: f64,
    /// Height a swinging blade keeps above the ice (m), and its weight.
    clearance: Option<f64>,
    clear: f64,
    /// The blade's pitch towards `pitch_target` (rad).
    pitch: f64,
    pitch_target: f64,
    /// The pull of the hip-abduction, knee and ankle corrections to zero.
    add: f64,
    knee: f64,
    ankle: f64,
}

impl LegWeights {
    /// The weights of a leg at phase `psi` in `mode` (0 glide, 1 push-off,
    /// 2 recovery) of a stroke whose glide ends at `g` and push-off at `p`.
    fn at(psi: f64, mode: u8, g: f64, p: f64) -> LegWeights {
        let mut w = LegWeights {
            contact: 0.0,
            clearance: None,
            clear: 1.0,
            pitch: 0.0,
            pitch_target: 0.0,
            add: 1.0,
            knee: 1.0,
            ankle: 1e-4,
        };
        let log_ramp = |rho: f64| {
            if rho <= 0.0 {
                0.0
            } else {
                10f64.powf(-14.0 * (1.0 - rho))
            }
        };
        match mode {
            0 => {
                w.contact = 1.0;
                w.knee = 0.01 + 0.99 * smoothstep(psi / (0.3 * g));
                // From the late recovery's hold on the hip down to the
                // glide's, smoothly.
                w.add = 1.0 + 99.0 * (1.0 - smoothstep(psi / (0.3 * g)));
            }
            1 => {
                w.contact = 1.0;
                // The hip is freed over the whole push-off, so the abduction
                // the extending knee needs grows as smoothly as the knee.
                w.add = 1.0 - 0.99 * smoothstep((psi - g) / (p - g));
            }
            _ => {
                let u = (psi - p) / (1.0 - p);
                let lift = 1.0 - smoothstep(u / 0.08);
                let land = smoothstep((u - 0.75) / 0.25);
                w.contact = log_ramp(lift.max(land));
                // Late in the recovery the hip stays as prescribed: the
                // knee alone sets the blade down.
                w.add = 0.01 + 0.99 * smoothstep(u / 0.4) + 99.0 * smoothstep((u - 0.5) / 0.25);
                w.knee = 1.0 - 0.99 * smoothstep((u - 0.6) / 0.25);
                w.clearance = Some(0.02 * (PI * u).sin() * (1.0 - land));
                // Engaged from zero: the softplus is not zero at contact.
                w.clear = smoothstep(u / 0.1) * (1.0 - land);
                // Toes a little down once the blade is clear (de Boer &
                // Nilsen: all skaters plantar-flex at the end of the
                // stroke), level again for the touch-down.
                let bump = (PI * ((u - 0.1) / 0.6).clamp(0.0, 1.0)).sin();
                w.pitch_target = -12.0 * DEG * bump;
                w.pitch = 0.2 * smoothstep(u / 0.1) * (1.0 - land);
                w.ankle = 1e-4 + 0.02 * smoothstep(u / 0.3) * (1.0 - land);
            }
        }
        w
    }
}

/// Periodic smooth curve through `(ψ, value)` keys (ψ increasing in [0, 1),
/// the last key wrapping to the first): cubic Hermite with Catmull-Rom
/// tangents, C¹ everywhere including the wrap.
fn periodic(keys: &[(f64, f64)], psi: f64) -> f64 {
    periodic_flat(keys, &[], psi)
}

/// [`periodic`] with a zero tangent at the keys listed in `flat` (turning
/// points, and the ends of a segment that must start and stop smoothly).
fn periodic_flat(keys: &[(f64, f64)], flat: &[usize], psi: f64) -> f64 {
    let n = keys.len();
    let psi = psi.rem_euclid(1.0);
    let at = |i: isize| -> (f64, f64) {
        let k = i.rem_euclid(n as isize) as usize;
        let wraps = i.div_euclid(n as isize) as f64;
        (keys[k].0 + wraps, keys[k].1)
    };
    let mut i = n as isize - 1;
    for (j, k) in keys.iter().enumerate() {
        if k.0 <= psi {
            i = j as isize;
        }
    }
    if psi < keys[0].0 {
        i = -1;
    }
    let (x0, y0) = at(i);
    let (x1, y1) = at(i + 1);
    let (xm, ym) = at(i - 1);
    let (xp, yp) = at(i + 2);
    let is_flat = |i: isize| flat.contains(&(i.rem_euclid(n as isize) as usize));
    let m0 = if is_flat(i) { 0.0 } else { (y1 - ym) / (x1 - xm) };
    let m1 = if is_flat(i + 1) { 0.0 } else { (yp - y0) / (xp - x0) };
    let h = x1 - x0;
    let t = (psi - x0) / h;
    let (t2, t3) = (t * t, t * t * t);
    (2.0 * t3 - 3.0 * t2 + 1.0) * y0 + (t3 - 2.0 * t2 + t) * h * m0 + (-2.0 * t3 + 3.0 * t2) * y1 + (t3 - t2) * h * m1
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Indices of the coordinates the generator drives.
struct Idx {
    pelvis: [usize; 6],
    hip: [[usize; 3]; 2],
    knee: [usize; 2],
    ankle: [usize; 2],
    lumbar: [usize; 3],
    arm: [[usize; 5]; 2],
    skate: [usize; 2],
}

fn idx(model: &Model) -> Result<Idx> {
    let c = |n: &str| {
        model.coordinate_index(n).ok_or_else(|| {
            Error::Invalid(format!(
                "model '{}' has no coordinate '{n}' (a skater model needs Rajagopal's names)",
                model.name
            ))
        })
    };
    let b = |n: &str| {
        model.body_index(n).ok_or_else(|| {
            Error::Invalid(format!(
                "model '{}' has no body '{n}' (made by odah synth?)",
                model.name
            ))
        })
    };
    let side = |s: &str| -> Result<([usize; 3], usize, usize, [usize; 5])> {
        Ok((
            [
                c(&format!("hip_flexion_{s}"))?,
                c(&format!("hip_adduction_{s}"))?,
                c(&format!("hip_rotation_{s}"))?,
            ],
            c(&format!("knee_angle_{s}"))?,
            c(&format!("ankle_angle_{s}"))?,
            [
                c(&format!("arm_flex_{s}"))?,
                c(&format!("arm_add_{s}"))?,
                c(&format!("arm_rot_{s}"))?,
                c(&format!("elbow_flex_{s}"))?,
                c(&format!("pro_sup_{s}"))?,
            ],
        ))
    };
    let (hr, kr, ar, armr) = side("r")?;
    let (hl, kl, al, arml) = side("l")?;
    Ok(Idx {
        pelvis: [
            c("pelvis_tilt")?,
            c("pelvis_list")?,
            c("pelvis_rotation")?,
            c("pelvis_tx")?,
            c("pelvis_ty")?,
            c("pelvis_tz")?,
        ],
        hip: [hr, hl],
        knee: [kr, kl],
        ankle: [ar, al],
        lumbar: [c("lumbar_extension")?, c("lumbar_bending")?, c("lumbar_rotation")?],
        arm: [armr, arml],
        skate: [b("skate_r")?, b("skate_l")?],
    })
}

/// A small least-squares problem given by its residual function, with a
/// central-difference Jacobian, for the project's bounded LM solver.
struct Numeric<F> {
    r: F,
    n: usize,
    /// The last point whose cost was asked for and its residuals: the solver
    /// asks for the normal equations at the point it just accepted.
    last: Option<(Vec<f64>, Vec<f64>)>,
}

impl<F: Fn(&[f64]) -> Result<Vec<f64>>> NormalSource for Numeric<F> {
    fn n_params(&self) -> usize {
        self.n
    }

    fn cost(&mut self, x: &[f64]) -> Result<f64> {
        let r = (self.r)(x)?;
        let c = r.iter().map(|v| v * v).sum();
        self.last = Some((x.to_vec(), r));
        Ok(c)
    }

    fn normal_equations(&mut self, x: &[f64]) -> Result<NormalEquations> {
        let (n, h) = (self.n, 1e-7);
        let r0 = match self.last.take() {
            Some((lx, r)) if lx == x => r,
            _ => (self.r)(x)?,
        };
        let m = r0.len();
        let mut jac = vec![0.0; m * n];
        let mut xp = x.to_vec();
        // Forward differences: the solution is set by the residuals, the
        // Jacobian only steers the steps, and each difference costs a full FK.
        for k in 0..n {
            xp[k] = x[k] + h;
            let rp = (self.r)(&xp)?;
            xp[k] = x[k];
            for i in 0..m {
                jac[i * n + k] = (rp[i] - r0[i]) / h;
            }
        }
        let mut ne = NormalEquations::from_residuals(&r0, &jac, n);
        ne.symmetrize();
        Ok(ne)
    }
}

/// Minimises `|r(x)|²` from `x` (unbounded) with [`crate::solve::solve`].
fn least_squares(x: Vec<f64>, r: impl Fn(&[f64]) -> Result<Vec<f64>>) -> Result<Vec<f64>> {
    let n = x.len();
    // Tolerances of their own (the IK defaults' earlier values), so that a
    // change to those never changes the generated study.
    let settings = LmSettings {
        max_iterations: 60,
        initial_lambda: 1e-3,
        step_tolerance: 1e-11,
        cost_tolerance: 1e-15,
        gradient_tolerance: 1e-14,
        max_step: f64::INFINITY,
    };
    Ok(solve::solve(&mut Numeric { r, n, last: None }, x, &Bounds::unbounded(n), &settings)?.x)
}

/// The arms-behind-the-back posture: wrists resting on the lower back, one
/// above the other side's, found by least squares on the arm coordinates
/// (flex, add, rot, elbow, pro_sup) from a typical starting posture.
/// Returns per side the five values (rad).
pub fn locked_arms(model: &Model) -> Result<[[f64; 5]; 2]> {
    let ix = idx(model)?;
    let prog = KinematicProgram::new(model)?;
    let torso = model
        .body_index("torso")
        .ok_or_else(|| Error::Invalid("model has no body 'torso'".into()))?;
    let mut out = [[0.0; 5]; 2];
    for (s, side) in ["r", "l"].iter().enumerate() {
        let hand = model
            .body_index(&format!("hand_{side}"))
            .ok_or_else(|| Error::Invalid(format!("model has no body 'hand_{side}'")))?;
        let sign = if s == 0 { 1.0 } else { -1.0 };
        let q0 = model.default_coordinates();
        // Target in the torso frame: behind the lumbar region, near the midline.
        let prior = [-45.0 * DEG, -10.0 * DEG, 70.0 * DEG, 95.0 * DEG, 20.0 * DEG];
        let target = [-0.16, 0.06 + 0.03 * sign, 0.04 * sign];
        let r = |x: &[f64]| -> Result<Vec<f64>> {
            let mut q = q0.clone();
            for k in 0..5 {
                q[ix.arm[s][k]] = x[k];
            }
            let p = prog.pose(&q)?;
            let w = p.bodies[torso].inverse().apply(p.bodies[hand].p);
            let mut v: Vec<f64> = (0..3).map(|k| 10.0 * (w[k] - target[k])).collect();
            v.extend((0..5).map(|k| 0.05 * (x[k] - prior[k])));
            Ok(v)
        };
        let x = least_squares(prior.to_vec(), r)?;
        out[s].copy_from_slice(&x);
    }
    Ok(out)
}

/// One stroke cycle of a technique: each leg's curves as keys over its
/// phase ψ, and the trunk's inclination.
struct Stroke {
    /// Seconds per cycle of one leg (two strokes).
    period: f64,
    /// Ends of the glide and of the push-off (fractions of the cycle).
    g: f64,
    p: f64,
    /// Pelvis forward tilt and lumbar flexion (deg), which share the
    /// trunk's inclination.
    tilt: f64,
    lumbar_flex: f64,
    /// Knee flexion (deg) over ψ; flat at `KNEE_FLAT`.
    knee: [(f64, f64); 8],
    /// Hip flexion (deg); flat at `HIP_FLAT`.
    hip: [(f64, f64); 4],
    /// Hip adduction and rotation (deg).
    add: [(f64, f64); 6],
    rot: [(f64, f64); 4],
}

/// The knee keys with a zero tangent: the touch-down, the glide's deepest
/// flexion, toe-off and the recovery's deepest flexion.
const KNEE_FLAT: [usize; 5] = [0, 1, 2, 4, 6];
/// The hip keys with a zero tangent: the glide's end, toe-off and the
/// recovery's deepest flexion (with Catmull-Rom tangents there the glide
/// overshot upwards after the touch-down and looked like a corner).
const HIP_FLAT: [usize; 3] = [1, 2, 3];

impl Stroke {
    fn new(t: &Technique) -> Stroke {
        let (g, p) = (t.glide, t.push_end);
        let rec = |u: f64| p + u * (1.0 - p);
        let kg = 180.0 - t.glide_knee;
        let kp = 180.0 - t.push_knee;
        let incline = 90.0 - t.trunk;
        let lumbar_flex = 0.3 * incline;
        let tilt = incline - lumbar_flex;
        // Shank leans forward about a third of the knee flexion when the blade
        // is flat, so the thigh takes the rest.
        let hip_glide = 0.65 * kg + tilt;
        let a = t.push_abduction;
        Stroke {
            period: 2.0 / t.stroke_rate,
            g,
            p,
            tilt,
            lumbar_flex,
            // The push-off extends the knee slowly at first and fastest late
            // (de Boer et al. 1986: better skaters extend faster and in less
            // time; Houdijk et al. 2000: the gain comes in the last 50 ms),
            // starting and ending at rest.
            knee: [
                (0.0, kg),
                (0.5 * g, kg + 4.0),
                (g, kg + 3.0),
                (g + 0.55 * (p - g), kg + 3.0 + 0.3 * (kp - kg - 3.0)),
                (p, kp),
                (rec(0.12), 55.0),
                (rec(0.35), 105.0),
                (rec(0.75), kg + 15.0),
            ],
            hip: [
                (0.0, hip_glide),
                (g, hip_glide - 3.0),
                (p, hip_glide - 35.0),
                (rec(0.55), hip_glide + 8.0),
            ],
            add: [
                (0.0, 2.0),
                (g, -8.0),
                (p, -a),
                (rec(0.2), -0.8 * a),
                (rec(0.5), -10.0),
                (rec(0.8), 5.0),
            ],
            rot: [(0.0, -5.0), (g, -8.0), (p, -15.0), (rec(0.5), 0.0)],
        }
    }
}

/// What a trial prescribes at every instant: the stroke, the arms, and the
/// coordinates they start from.
struct Prescription<'a> {
    spec: &'a TrialSpec,
    stroke: Stroke,
    ix: &'a Idx,
    q_default: Vec<f64>,
    /// The arms-behind-the-back posture per side.
    locked: [[f64; 5]; 2],
}

impl Prescription<'_> {
    /// The frame at `time`: the prescribed coordinates (before the contact
    /// solve), the legs' phases and modes, and the solve's weights, all
    /// functions of the phases only.
    fn frame_at(&self, time: f64) -> FrameSpec {
        let (spec, ix, st) = (self.spec, self.ix, &self.stroke);
        let t = &spec.technique;
        let (g, p) = (st.g, st.p);
        let psi_r = (spec.phase + time / st.period).rem_euclid(1.0);
        let psis = [psi_r, (psi_r + 0.5).rem_euclid(1.0)];
        let mut q = self.q_default.clone();
        let cyc = TAU * psi_r;
        q[ix.pelvis[0]] = (-st.tilt + 1.0 * (2.0 * cyc).sin()) * DEG;
        q[ix.pelvis[1]] = 6.0 * (TAU * (psi_r - g)).cos() * DEG;
        q[ix.pelvis[2]] = 4.0 * (cyc + 0.6).sin() * DEG;
        q[ix.pelvis[3]] = spec.start_x + t.speed * time + 0.04 * (2.0 * cyc).sin();
        q[ix.pelvis[5]] = t.sway * (TAU * (psi_r - g)).cos();
        q[ix.lumbar[0]] = (-st.lumbar_flex + 1.0 * (2.0 * cyc + 2.4).sin()) * DEG;
        q[ix.lumbar[1]] = 3.0 * (TAU * (psi_r - g)).cos() * DEG;
        q[ix.lumbar[2]] = -5.0 * (cyc + 0.6).sin() * DEG;
        // Modes: 0 glide, 1 push-off, 2 recovery.
        let mut mode = [0u8; 2];
        for s in 0..2 {
            let psi = psis[s];
            mode[s] = if psi < g {
                0
            } else if psi < p {
                1
            } else {
                2
            };
            q[ix.knee[s]] = periodic_flat(&st.knee, &KNEE_FLAT, psi) * DEG;
            q[ix.hip[s][0]] = periodic_flat(&st.hip, &HIP_FLAT, psi) * DEG;
            q[ix.hip[s][1]] = periodic(&st.add, psi) * DEG;
            q[ix.hip[s][2]] = periodic(&st.rot, psi) * DEG;
            let arm = self.arm(s, psi);
            for k in 0..5 {
                q[ix.arm[s][k]] = arm[k];
            }
        }
        let legs = [0, 1].map(|s| LegWeights::at(psis[s], mode[s], g, p));
        FrameSpec { q, psis, mode, legs }
    }

    /// Side `s`'s arm coordinates at its leg's phase `psi`: swinging ones
    /// sweep forward-and-in then back-and-out, the same-side arm out with
    /// its leg's push-off.
    fn arm(&self, s: usize, psi: f64) -> [f64; 5] {
        let swinging = match self.spec.arms {
            ArmCondition::Locked => false,
            ArmCondition::OneArm => (s == 0) == self.spec.swing_right,
            ArmCondition::BothArms => true,
        };
        if !swinging {
            return self.locked[s];
        }
        let c = (TAU * (psi - self.stroke.p)).cos();
        [
            (10.0 - 60.0 * c) * DEG,
            (-25.0 - 15.0 * c) * DEG,
            10.0 * DEG,
            (30.0 + 12.0 * c) * DEG,
            30.0 * DEG,
        ]
    }
}

/// Each frame's contact problem: the pelvis height, the ankles and small
/// corrections to hip abduction and knee (per side) that put blades in
/// contact on the ice and keep swinging ones above it.
struct Contact<'a> {
    prog: &'a KinematicProgram,
    ix: &'a Idx,
    /// Rear and front blade ends in the skate frame.
    ends: [[f64; 3]; 2],
    blade_length: f64,
}

impl Contact<'_> {
    /// `fr`'s coordinates with the unknowns `v` applied.
    fn apply(&self, fr_q: &[f64], v: &[f64]) -> Vec<f64> {
        let ix = self.ix;
        let mut q = fr_q.to_vec();
        q[ix.pelvis[4]] = v[0];
        for s in 0..2 {
            q[ix.ankle[s]] = v[1 + s];
            q[ix.hip[s][1]] += v[3 + s];
            q[ix.knee[s]] += v[5 + s];
        }
        q
    }

    /// Solves frame `fr`'s contact problem from `start`, pulling the pelvis
    /// towards height `ty_pull.0` with weight `ty_pull.1` (per m).
    fn solve(&self, fr: &FrameSpec, start: Vec<f64>, ty_pull: (f64, f64), cold: bool) -> Result<Vec<f64>> {
        let residual = |v: &[f64]| -> Result<Vec<f64>> {
            let pose = self.prog.pose(&self.apply(&fr.q, v))?;
            let mut r = Vec::with_capacity(18);
            for s in 0..2 {
                let w = &fr.legs[s];
                let wc = 1e4 * w.contact.sqrt();
                let mut ys = [0.0; 2];
                for (i, e) in self.ends.iter().enumerate() {
                    ys[i] = pose.bodies[self.ix.skate[s]].apply(*e)[1];
                    r.push(wc * ys[i]);
                    // A swinging blade keeps above its clearance (one-sided),
                    // smoothly (softplus) so the solution cannot jump where
                    // it engages.
                    r.push(w.clearance.map_or(0.0, |c| {
                        let (d, eps) = (ys[i] - c, 0.003);
                        -1e3 * w.clear * eps * (1.0 + (-d / eps).exp()).ln()
                    }));
                }
                let pitch = ((ys[1] - ys[0]) / self.blade_length).clamp(-1.0, 1.0).asin();
                r.push(w.pitch.sqrt() * (pitch - w.pitch_target));
                r.push(w.add.sqrt() * v[3 + s]);
                r.push(w.knee.sqrt() * v[5 + s]);
                r.push(w.ankle.sqrt() * (v[1 + s] - 0.3));
            }
            r.push(ty_pull.1 * (v[0] - ty_pull.0));
            Ok(r)
        };
        let mut sol = least_squares(start, residual)?;
        if cold {
            // A cold start may stall short of contact; restart from there.
            for _ in 0..4 {
                sol = least_squares(sol, residual)?;
            }
        }
        Ok(sol)
    }

    /// Which blades are on the ice in frame `f` (at `time`) of `pose`: those
    /// gliding or pushing, which must touch it; a recovering blade must not
    /// pass below it.
    fn check(&self, pose: &Pose, mode: [u8; 2], f: usize, time: f64) -> Result<[bool; 2]> {
        let mut contact = [false; 2];
        for s in 0..2 {
            let side = if s == 0 { "right" } else { "left" };
            let ys: Vec<f64> = self
                .ends
                .iter()
                .map(|e| pose.bodies[self.ix.skate[s]].apply(*e)[1])
                .collect();
            if mode[s] < 2 {
                contact[s] = true;
                if ys.iter().any(|y| y.abs() > 1e-4) {
                    return Err(Error::Invalid(format!(
                        "frame {f} (t = {time:.4} s): {side} blade cannot reach the ice (ends at {:.1} / {:.1} mm); \
                         the technique's angles do not fit this model",
                        ys[0] * 1e3,
                        ys[1] * 1e3
                    )));
                }
            } else if ys.iter().any(|&y| y < -1e-3) {
                return Err(Error::Invalid(format!(
                    "frame {f} (t = {time:.4} s): the recovering {side} blade passes {:.1} mm below the ice",
                    ys.iter().cloned().fold(f64::INFINITY, f64::min) * -1e3
                )));
            }
        }
        Ok(contact)
    }
}

/// Generates one trial on `model` (a skater model made by
/// [`super::model::skater_model`], scaled or not): each frame's prescribed
/// coordinates, then the contact solve that puts the blades on the ice.
pub fn generate(model: &Model, skate: &SkateGeometry, spec: &TrialSpec) -> Result<Motion> {
    let ix = idx(model)?;
    let prog = KinematicProgram::new(model)?;
    let t = &spec.technique;
    if !(spec.rate > 0.0 && spec.duration > 0.0 && t.stroke_rate > 0.0 && t.glide < t.push_end && t.push_end < 0.95) {
        return Err(Error::Invalid(format!(
            "trial spec: rate {} Hz, duration {} s, stroke rate {} /s, glide {} < push end {} < 0.95 expected",
            spec.rate, spec.duration, t.stroke_rate, t.glide, t.push_end
        )));
    }
    let frames = (spec.duration * spec.rate).round() as usize + 1;
    let plan = Prescription {
        spec,
        stroke: Stroke::new(t),
        ix: &ix,
        q_default: model.default_coordinates(),
        locked: locked_arms(model)?,
    };
    let (period, g) = (plan.stroke.period, plan.stroke.g);
    let contact = Contact {
        prog: &prog,
        ix: &ix,
        ends: skate.blade_ends(),
        blade_length: skate.blade_length,
    };
    let mut out = Motion {
        times: Vec::with_capacity(frames),
        q: Vec::with_capacity(frames),
        contact: Vec::with_capacity(frames),
        phase: Vec::with_capacity(frames),
    };
    // Unknowns per frame: pelvis height, ankles (r, l), hip-abduction
    // corrections (r, l) and knee corrections (r, l). Their priors and
    // weights are smooth functions of the legs' phases only, so the solution
    // is smooth in time; the previous frame only warm-starts the solve.
    let ty0 = plan.q_default[ix.pelvis[4]];
    let mut x = vec![ty0 * 0.9, 10.0 * DEG, 10.0 * DEG, 0.0, 0.0, 0.0, 0.0];
    // One stroke cycle of spin-up before t = 0, so the first written frame
    // is already on the smooth trajectory the warm-started solves follow.
    let warm = (period * spec.rate).ceil() as i64;
    let cold_start = |x: &[f64]| {
        let mut s = x.to_vec();
        s[1] = 0.3;
        s[2] = 0.3;
        s
    };
    // The pelvis height of single support in mid-glide. Around the double
    // support the legs alone leave the height nearly free (the pushing hip
    // may abduct, the landing knee may bend): held near this height, the
    // pushing leg abducts and the landing knee bends as much as the blade
    // needs, instead of the pelvis rising and the landing leg straightening
    // and bending again once it carries the skater.
    let mid_glide = plan.frame_at((0.5 * g - spec.phase).rem_euclid(1.0) * period);
    let ty_glide = contact.solve(&mid_glide, cold_start(&x), (ty0, 1e-3), true)?[0];
    for fi in -warm..frames as i64 {
        let time = fi as f64 / spec.rate;
        let f = fi.max(0) as usize;
        let spin_up = fi < 0;
        let first = fi == -warm;
        let fr = plan.frame_at(time);
        let start = if first { cold_start(&x) } else { x.clone() };
        let sol = contact.solve(&fr, start, (ty_glide, TY_PULL), first)?;
        // A blade in contact must end on the ice.
        let mut q = contact.apply(&fr.q, &sol);
        prog.apply_couplers(&mut q);
        let pose = prog.pose(&q)?;
        x = sol;
        if spin_up {
            continue;
        }
        let on_ice = contact.check(&pose, fr.mode, f, time)?;
        out.times.push(time);
        out.q.push(q);
        out.contact.push(on_ice);
        out.phase.push(fr.psis);
    }
    Ok(out)
}

/// Included knee angle (deg; 180 = straight) of a knee coordinate (rad).
pub fn included_knee(knee: f64) -> f64 {
    180.0 - knee / DEG
}

/// Trunk angle above horizontal (deg) from the torso's orientation in ground
/// in `pose` (of `model`): the elevation of its long (y) axis.
pub fn trunk_angle(model: &Model, pose: &Pose) -> Result<f64> {
    let torso = model
        .body_index("torso")
        .ok_or_else(|| Error::Invalid("model has no body 'torso'".into()))?;
    let r = pose.bodies[torso].r;
    Ok(r[1][1].clamp(-1.0, 1.0).asin() / DEG)
}
