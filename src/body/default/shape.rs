//! Linear shape directions of the built-in body.
//!
//! Each direction is defined on the skeleton first: a displacement of every
//! joint and end point, and a girth change (a linear map of the offset from the
//! bone's axis) per bone. Every bone then carries an affine map that moves its
//! two end points exactly as specified, stretches linearly in between and
//! scales its cross-section; a vertex moves by the blend of its bones' maps
//! with its skinning weights (bone-level). Because each map is affine and
//! agrees with the skeleton at its ends, the joint regressor's rings follow the
//! joints. β = ±1 is about one within-sex standard deviation of adult
//! anthropometry; the figures are the US Army ANSUR II survey (Gordon et al.
//! 2014; men / women means and SDs), rounded.

use super::skeleton::*;
use glam::{DMat3, DVec3};

/// Names of the shape directions, in `shapedirs` order, so tools can expose
/// meaningful sliders instead of anonymous β indices.
pub const DEFAULT_SHAPE_NAMES: [&str; 13] = [
    "stature",
    "mass",
    "trunk_length",
    "leg_length",
    "arm_length",
    "shoulder_width",
    "hip_width",
    "thigh_girth",
    "calf_girth",
    "upper_arm_girth",
    "chest_depth",
    "head_size",
    "knee_height",
];

/// One direction: point displacements and per-bone cross-section maps.
pub(crate) struct ShapeDir {
    pub d: [DVec3; NUM_POINTS],
    pub g: [DMat3; 28],
}

impl ShapeDir {
    fn zero() -> ShapeDir {
        ShapeDir {
            d: [DVec3::ZERO; NUM_POINTS],
            g: [DMat3::ZERO; 28],
        }
    }

    /// Displacement of a point `v` under bone `b`'s affine map.
    pub fn bone_map(&self, sk: &Skeleton, b: usize, v: DVec3) -> DVec3 {
        let bn = BONES[b];
        let (ps, pe) = (sk.points[bn.start], sk.points[bn.end]);
        let u = pe - ps;
        let t = (v - ps).dot(u) / u.length_squared();
        let radial = v - ps - u * t;
        self.d[bn.start] + (self.d[bn.end] - self.d[bn.start]) * t + self.g[b] * radial
    }
}

/// Radial girth change `g` (fraction) about bone `b`'s axis.
fn radial(sk: &Skeleton, b: usize, g: f64) -> DMat3 {
    let bn = BONES[b];
    let u = (sk.points[bn.end] - sk.points[bn.start]).normalize();
    (DMat3::IDENTITY - DMat3::from_cols(u * u.x, u * u.y, u * u.z)) * g
}

fn is_left(p: usize) -> bool {
    matches!(
        p,
        L_HIP | L_KNEE | L_ANKLE | L_FOOT | L_TOE | L_COLLAR | L_SHOULDER | L_ELBOW | L_WRIST | L_HAND | L_FINGERTIP
    )
}
fn is_right(p: usize) -> bool {
    matches!(
        p,
        R_HIP | R_KNEE | R_ANKLE | R_FOOT | R_TOE | R_COLLAR | R_SHOULDER | R_ELBOW | R_WRIST | R_HAND | R_FINGERTIP
    )
}
fn side(p: usize) -> f64 {
    if is_left(p) {
        1.0
    } else if is_right(p) {
        -1.0
    } else {
        0.0
    }
}
fn arm_points(p: usize) -> bool {
    [
        L_SHOULDER,
        L_ELBOW,
        L_WRIST,
        L_HAND,
        L_FINGERTIP,
        R_SHOULDER,
        R_ELBOW,
        R_WRIST,
        R_HAND,
        R_FINGERTIP,
    ]
    .contains(&p)
}
fn leg_points(p: usize) -> bool {
    [
        L_HIP, L_KNEE, L_ANKLE, L_FOOT, L_TOE, R_HIP, R_KNEE, R_ANKLE, R_FOOT, R_TOE,
    ]
    .contains(&p)
}

/// The directions, in [`DEFAULT_SHAPE_NAMES`] order, for skeleton `sk`.
pub(crate) fn shape_dirs(sk: &Skeleton) -> Vec<ShapeDir> {
    let s = sk.scale;
    let p = sk.points;
    let mut out = Vec::new();

    // stature: uniform scaling about the pelvis by 3.9 % (ANSUR II stature SD
    // 68.6 mm on 1756 mm for men, 64.3 mm on 1629 mm for women). Everything,
    // girths included, scales: taller adults are proportionally bigger.
    let mut sd = ShapeDir::zero();
    let c = 0.039;
    for (d, q) in sd.d.iter_mut().zip(&p) {
        *d = *q * c;
    }
    sd.g = [DMat3::IDENTITY * c; 28];
    out.push(sd);

    // mass: girth everywhere, no skeleton change. Radial fractions are the
    // circumference SD over the mean: waist ~11 % (941 ± 111 mm men), buttock /
    // hip ~7 %, chest ~8 % (1063 ± 85), neck ~6 % (398 ± 25), biceps ~10 %,
    // forearm ~6 %, thigh ~9 % (625 ± 55), calf ~7 % (391 ± 26). Hands, feet and
    // head barely change with mass and are left alone. At the branching pelvis
    // and upper chest the sideways part is damped so that the hip and collar
    // joints stay put.
    let mut sd = ShapeDir::zero();
    for (b, bn) in BONES.iter().enumerate() {
        sd.g[b] = match bn.joint {
            PELVIS => DMat3::from_diagonal(DVec3::new(0.3, 0.0, 1.0) * 0.07),
            SPINE1 => radial(sk, b, 0.11),
            SPINE2 => radial(sk, b, 0.08),
            SPINE3 if bn.end == NECK => DMat3::from_diagonal(DVec3::new(0.0, 0.0, 0.07)),
            SPINE3 => radial(sk, b, 0.05),
            NECK => radial(sk, b, 0.06),
            L_COLLAR | R_COLLAR => radial(sk, b, 0.06),
            L_SHOULDER | R_SHOULDER => radial(sk, b, 0.10),
            L_ELBOW | R_ELBOW => radial(sk, b, 0.06),
            L_HIP | R_HIP => radial(sk, b, 0.09),
            L_KNEE | R_KNEE => radial(sk, b, 0.07),
            _ => DMat3::ZERO,
        };
    }
    out.push(sd);

    // trunk_length: 25 mm more between the lumbar spine and the shoulders
    // (ANSUR II sitting height SD ~35 mm, of which the head and pelvis take
    // about a third). The stretch ramps from spine1 (0) to the collar height
    // (1); everything above moves up rigidly.
    let mut sd = ShapeDir::zero();
    let dt = 0.025 * s;
    let (y0, y1) = (p[SPINE1].y, p[L_COLLAR].y);
    for (i, q) in p.iter().enumerate() {
        if leg_points(i) || i == PELVIS {
            continue;
        }
        let f = ((q.y - y0) / (y1 - y0)).clamp(0.0, 1.0);
        sd.d[i] = DVec3::Y * dt * if arm_points(i) { 1.0 } else { f };
    }
    out.push(sd);

    // leg_length: 45 mm longer legs (ANSUR II crotch height SD ≈ 45 mm men,
    // 42 mm women), shared by thigh (47 %) and shank; the pelvis stays at the
    // origin and the feet go down, as in SMPL.
    let mut sd = ShapeDir::zero();
    let dl = 0.045 * s;
    for i in [L_KNEE, R_KNEE] {
        sd.d[i] = DVec3::NEG_Y * dl * 0.47;
    }
    for i in [L_ANKLE, R_ANKLE, L_FOOT, R_FOOT, L_TOE, R_TOE] {
        sd.d[i] = DVec3::NEG_Y * dl;
    }
    out.push(sd);

    // arm_length: 30 mm longer arms, shoulder to wrist (ANSUR II
    // acromion–radiale SD ≈ 17 mm plus radiale–stylion SD ≈ 15 mm, strongly
    // correlated); the upper arm takes 52 %, the hand moves rigidly.
    let mut sd = ShapeDir::zero();
    let da = 0.03 * s;
    for i in [L_ELBOW, R_ELBOW] {
        sd.d[i] = DVec3::X * side(i) * da * 0.52;
    }
    for i in [L_WRIST, R_WRIST, L_HAND, R_HAND, L_FINGERTIP, R_FINGERTIP] {
        sd.d[i] = DVec3::X * side(i) * da;
    }
    out.push(sd);

    // shoulder_width: biacromial breadth +19 mm (ANSUR II SD ≈ 19 mm men,
    // 17 mm women), 9.5 mm per side; the collar joints take 40 % of it and the
    // upper chest widens with them.
    let mut sd = ShapeDir::zero();
    let dw = 0.0095 * s;
    for i in 0..NUM_POINTS {
        if i == L_COLLAR || i == R_COLLAR {
            sd.d[i] = DVec3::X * side(i) * dw * 0.4;
        } else if arm_points(i) {
            sd.d[i] = DVec3::X * side(i) * dw;
        }
    }
    let gx = dw * 0.4 / p[L_COLLAR].x;
    sd.g[bone(SPINE3, NECK)] = DMat3::from_diagonal(DVec3::new(gx, 0.0, 0.0));
    out.push(sd);

    // hip_width: hip breadth +20 mm (ANSUR II SD ≈ 20 mm men, 24 mm women):
    // the pelvis widens by 10 mm a side over its 15 cm half-width, the hip
    // joints spread in proportion and the legs move out with them.
    let mut sd = ShapeDir::zero();
    let gxh = 0.010 / 0.15;
    sd.g[bone(PELVIS, SPINE1)] = DMat3::from_diagonal(DVec3::new(gxh, 0.0, 0.0));
    for i in 0..NUM_POINTS {
        if leg_points(i) {
            sd.d[i] = DVec3::X * side(i) * gxh * p[L_HIP].x;
        }
    }
    out.push(sd);

    // thigh_girth: thigh circumference +8.8 % (ANSUR II 625 ± 55 mm men).
    let mut sd = ShapeDir::zero();
    for b in [bone(L_HIP, L_KNEE), bone(R_HIP, R_KNEE)] {
        sd.g[b] = radial(sk, b, 0.088);
    }
    out.push(sd);

    // calf_girth: calf circumference +6.7 % (ANSUR II 391 ± 26 mm men).
    let mut sd = ShapeDir::zero();
    for b in [bone(L_KNEE, L_ANKLE), bone(R_KNEE, R_ANKLE)] {
        sd.g[b] = radial(sk, b, 0.067);
    }
    out.push(sd);

    // upper_arm_girth: biceps circumference +10 % (ANSUR II ≈ 330 ± 32 mm men).
    let mut sd = ShapeDir::zero();
    for b in [bone(L_SHOULDER, L_ELBOW), bone(R_SHOULDER, R_ELBOW)] {
        sd.g[b] = radial(sk, b, 0.10);
    }
    out.push(sd);

    // chest_depth: chest depth +8 % front to back (ANSUR II ≈ 250 ± 20 mm),
    // tapering to half on the waist.
    let mut sd = ShapeDir::zero();
    sd.g[bone(SPINE2, SPINE3)] = DMat3::from_diagonal(DVec3::new(0.0, 0.0, 0.08));
    sd.g[bone(SPINE3, NECK)] = DMat3::from_diagonal(DVec3::new(0.0, 0.0, 0.08));
    sd.g[bone(SPINE1, SPINE2)] = DMat3::from_diagonal(DVec3::new(0.0, 0.0, 0.04));
    out.push(sd);

    // head_size: the head scales by 3 % about the head joint (ANSUR II head
    // circumference 570 ± 16 mm, 2.8 %; head length 197 ± 7 mm, 3.6 %).
    let mut sd = ShapeDir::zero();
    let ch = 0.03;
    sd.d[HEAD_TOP] = (p[HEAD_TOP] - p[HEAD]) * ch;
    sd.g[bone(HEAD, HEAD_TOP)] = DMat3::IDENTITY * ch;
    out.push(sd);

    // knee_height: the knee 15 mm higher for the same leg, thigh shorter and
    // shank longer (ANSUR II knee height SD ≈ 28 mm in men, correlated ≈ 0.85
    // with crotch height, leaves ≈ 15 mm of thigh/shank split not explained
    // by leg_length). Without it a skater whose shank is long for the leg
    // gets a knee 15 mm off OpenSim's and knee markers that drift with flexion.
    let mut sd = ShapeDir::zero();
    for i in [L_KNEE, R_KNEE] {
        sd.d[i] = DVec3::Y * 0.015 * s;
    }
    out.push(sd);

    debug_assert_eq!(out.len(), DEFAULT_SHAPE_NAMES.len());
    out
}
