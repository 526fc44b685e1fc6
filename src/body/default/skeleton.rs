//! The rest-pose skeleton of the built-in body: SMPL's 24 joints plus five
//! virtual end points (head top, finger tips, toe tips) that give leaf segments a
//! length, so every segment can be stretched or thickened by the shape directions.

use glam::DVec3;

/// SMPL's joint names in SMPL's order, so that joint indices mean the same thing
/// for the built-in body and for a licensed SMPL / SMPL-X file.
pub const DEFAULT_JOINT_NAMES: [&str; 24] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
];

/// SMPL's kinematic tree (parent of each joint), so poses written for SMPL drive
/// the built-in body unchanged.
pub const DEFAULT_PARENTS: [Option<usize>; 24] = [
    None,
    Some(0),
    Some(0),
    Some(0),
    Some(1),
    Some(2),
    Some(3),
    Some(4),
    Some(5),
    Some(6),
    Some(7),
    Some(8),
    Some(9),
    Some(9),
    Some(9),
    Some(12),
    Some(13),
    Some(14),
    Some(16),
    Some(17),
    Some(18),
    Some(19),
    Some(20),
    Some(21),
];

pub(crate) const PELVIS: usize = 0;
pub(crate) const L_HIP: usize = 1;
pub(crate) const R_HIP: usize = 2;
pub(crate) const SPINE1: usize = 3;
pub(crate) const L_KNEE: usize = 4;
pub(crate) const R_KNEE: usize = 5;
pub(crate) const SPINE2: usize = 6;
pub(crate) const L_ANKLE: usize = 7;
pub(crate) const R_ANKLE: usize = 8;
pub(crate) const SPINE3: usize = 9;
pub(crate) const L_FOOT: usize = 10;
pub(crate) const R_FOOT: usize = 11;
pub(crate) const NECK: usize = 12;
pub(crate) const L_COLLAR: usize = 13;
pub(crate) const R_COLLAR: usize = 14;
pub(crate) const HEAD: usize = 15;
pub(crate) const L_SHOULDER: usize = 16;
pub(crate) const R_SHOULDER: usize = 17;
pub(crate) const L_ELBOW: usize = 18;
pub(crate) const R_ELBOW: usize = 19;
pub(crate) const L_WRIST: usize = 20;
pub(crate) const R_WRIST: usize = 21;
pub(crate) const L_HAND: usize = 22;
pub(crate) const R_HAND: usize = 23;
/// Virtual end points (indices into [`Skeleton::points`] after the 24 joints).
pub(crate) const HEAD_TOP: usize = 24;
pub(crate) const L_FINGERTIP: usize = 25;
pub(crate) const R_FINGERTIP: usize = 26;
pub(crate) const L_TOE: usize = 27;
pub(crate) const R_TOE: usize = 28;
/// Joints plus virtual end points.
pub(crate) const NUM_POINTS: usize = 29;

/// A rigid segment from `start` to `end` (indices into the skeleton points),
/// moved by joint `joint`. Branching joints (pelvis, spine3) own several.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Bone {
    pub joint: usize,
    pub start: usize,
    pub end: usize,
}

/// Every segment of the body. Index order is fixed: primitives and shape
/// directions refer to bones by these indices.
pub(crate) const BONES: [Bone; 28] = {
    const fn b(joint: usize, end: usize) -> Bone {
        Bone {
            joint,
            start: joint,
            end,
        }
    }
    [
        b(PELVIS, SPINE1),
        b(PELVIS, L_HIP),
        b(PELVIS, R_HIP),
        b(L_HIP, L_KNEE),
        b(R_HIP, R_KNEE),
        b(SPINE1, SPINE2),
        b(L_KNEE, L_ANKLE),
        b(R_KNEE, R_ANKLE),
        b(SPINE2, SPINE3),
        b(L_ANKLE, L_FOOT),
        b(R_ANKLE, R_FOOT),
        b(SPINE3, NECK),
        b(SPINE3, L_COLLAR),
        b(SPINE3, R_COLLAR),
        b(L_FOOT, L_TOE),
        b(R_FOOT, R_TOE),
        b(NECK, HEAD),
        b(L_COLLAR, L_SHOULDER),
        b(R_COLLAR, R_SHOULDER),
        b(HEAD, HEAD_TOP),
        b(L_SHOULDER, L_ELBOW),
        b(R_SHOULDER, R_ELBOW),
        b(L_ELBOW, L_WRIST),
        b(R_ELBOW, R_WRIST),
        b(L_WRIST, L_HAND),
        b(R_WRIST, R_HAND),
        b(L_HAND, L_FINGERTIP),
        b(R_HAND, R_FINGERTIP),
    ]
};

/// Index of the bone from `start` to `end`; panics if there is none (a
/// programming error in the tables above).
pub(crate) fn bone(start: usize, end: usize) -> usize {
    BONES
        .iter()
        .position(|b| b.start == start && b.end == end)
        .expect("bone exists")
}

/// Rest-pose joint and end-point positions, metres, Y up, facing +Z, the
/// subject's left at +X, pelvis at the origin (as in SMPL's T-pose).
#[derive(Debug, Clone)]
pub(crate) struct Skeleton {
    pub points: [DVec3; NUM_POINTS],
    /// Uniform size factor relative to the 1.75 m reference body.
    pub scale: f64,
}

impl Skeleton {
    /// The reference body is 1.75 m tall (between ANSUR II's male mean 1.756 m and
    /// female mean 1.629 m, nearer the male one as elite skaters are tall-ish);
    /// segment proportions follow Drillis & Contini's stature fractions,
    /// adjusted to SMPL's joint placement (pelvis joint above the hip joints,
    /// three spine joints, collar joints).
    pub fn new(stature_m: f64) -> Skeleton {
        let s = stature_m / 1.75;
        let mut p = [DVec3::ZERO; NUM_POINTS];
        let mut both = |l: usize, r: usize, v: DVec3| {
            p[l] = v;
            p[r] = DVec3::new(-v.x, v.y, v.z);
        };
        // Heights are relative to the pelvis joint, which sits 0.945 m above the
        // soles (0.54 of stature).
        both(L_HIP, R_HIP, DVec3::new(0.085, -0.075, 0.0));
        both(L_KNEE, R_KNEE, DVec3::new(0.095, -0.45, 0.005));
        both(L_ANKLE, R_ANKLE, DVec3::new(0.10, -0.865, -0.02));
        both(L_FOOT, R_FOOT, DVec3::new(0.11, -0.918, 0.105));
        both(L_TOE, R_TOE, DVec3::new(0.115, -0.925, 0.19));
        both(L_COLLAR, R_COLLAR, DVec3::new(0.075, 0.425, -0.02));
        both(L_SHOULDER, R_SHOULDER, DVec3::new(0.185, 0.445, -0.025));
        both(L_ELBOW, R_ELBOW, DVec3::new(0.465, 0.445, -0.035));
        both(L_WRIST, R_WRIST, DVec3::new(0.72, 0.445, -0.03));
        both(L_HAND, R_HAND, DVec3::new(0.805, 0.445, -0.025));
        both(L_FINGERTIP, R_FINGERTIP, DVec3::new(0.905, 0.44, -0.02));
        p[PELVIS] = DVec3::ZERO;
        p[SPINE1] = DVec3::new(0.0, 0.11, -0.015);
        p[SPINE2] = DVec3::new(0.0, 0.24, -0.02);
        p[SPINE3] = DVec3::new(0.0, 0.295, -0.02);
        p[NECK] = DVec3::new(0.0, 0.51, -0.025);
        p[HEAD] = DVec3::new(0.0, 0.60, 0.0);
        p[HEAD_TOP] = DVec3::new(0.0, 0.805, -0.01);
        for q in &mut p {
            *q *= s;
        }
        Skeleton { points: p, scale: s }
    }

    /// The height of the soles (the floor of the bare foot).
    pub fn sole_y(&self) -> f64 {
        -0.945 * self.scale
    }
}
