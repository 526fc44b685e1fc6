//! How the skater looks: the suit design, skin tone, hair, lane armband and
//! start number drawn per trial from the seed, which of the look's features
//! are on, and the surface coordinates the shaders paint them in.
//!
//! Everything here is paint: it changes colours, never geometry, so labels,
//! masks, depth and visibility are the same for every look
//! (tests/render_body.rs checks it). glsl/body.frag holds the designs; the
//! numbers here only pick among them.

use crate::body::BodyModel;
use crate::{Error, Result};

/// Suit designs in glsl/body.frag (pattern and colours of each).
pub const DESIGN_NAMES: [&str; 6] = [
    "blue, orange side panels",
    "red, white chest band",
    "orange, navy lower body",
    "black, yellow shoulder yoke",
    "white, red and blue chest stripes",
    "green, yellow side panels",
];
/// Skin tones in glsl/body.frag, light to dark.
pub const SKIN_TONES: usize = 6;
/// Hair colours in glsl/body.frag: black, dark brown, brown, blond.
pub const HAIR_COLOURS: usize = 4;

/// The lane a skater starts in, shown by the armband: white for the inner
/// lane, red for the outer (ISU long-track rules).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Lane {
    /// White armband.
    Inner,
    /// Red armband.
    Outer,
}

/// One skater's appearance in one trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Appearance {
    /// Index into [`DESIGN_NAMES`].
    pub design: u8,
    /// Index of the skin tone (0 lightest).
    pub skin: u8,
    /// Index of the hair colour.
    pub hair: u8,
    /// Armband colour.
    pub lane: Lane,
    /// Start number on both thighs, 1–99.
    pub number: u8,
}

impl Appearance {
    /// The trial's appearance, drawn from the seed and the trial's name
    /// (FNV-1a, then the project's SplitMix64 stream from there, a draw per
    /// field), so a re-run gives the same skater and another seed another.
    pub fn draw(seed: u64, trial: &str) -> Appearance {
        let mut h: u64 = 0xcbf29ce484222325 ^ seed;
        for b in trial.bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x100000001b3);
        }
        let mut rng = crate::synth::rng::Rng::from_state(h);
        let mut next = |n: u64| (rng.next_u64() % n) as u8;
        Appearance {
            design: next(DESIGN_NAMES.len() as u64),
            skin: next(SKIN_TONES as u64),
            hair: next(HAIR_COLOURS as u64),
            lane: if next(2) == 0 { Lane::Inner } else { Lane::Outer },
            number: 1 + next(99),
        }
    }

    /// Design `design` with the other fields fixed, for pictures of every
    /// suit (`odah body render --outfit`).
    pub fn design(design: u8) -> Appearance {
        Appearance {
            design: design % DESIGN_NAMES.len() as u8,
            skin: 2,
            hair: 1,
            lane: Lane::Inner,
            number: 17,
        }
    }

    /// The push-constant word glsl/body.frag unpacks: design in bits 0–3,
    /// skin 4–7, hair 8–9, lane bit 10, number 16–23.
    pub fn packed(&self) -> u32 {
        (self.design as u32 & 15)
            | (self.skin as u32 & 15) << 4
            | (self.hair as u32 & 3) << 8
            | ((self.lane == Lane::Outer) as u32) << 10
            | (self.number as u32) << 16
    }

    /// For the labels: the fields and the design's name.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "design": self.design,
            "design_name": DESIGN_NAMES[self.design as usize % DESIGN_NAMES.len()],
            "skin_tone": self.skin,
            "hair": self.hair,
            "lane": self.lane,
            "start_number": self.number,
        })
    }
}

/// Which parts of the look are drawn; each can be switched off to measure
/// its cost (`odah bench render`) or to get the plain look, which is
/// Lambert shading in one suit colour per design.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Features(pub u32);

impl Features {
    /// Eyes, brows, mouth, lips and hair on the head.
    pub const FACE: Features = Features(1);
    /// Suit panels, seams, zip, logo, armband, start number, gloves and
    /// ankle transponders.
    pub const SUIT: Features = Features(2);
    /// Specular highlights (Blinn-Phong, per material).
    pub const SPECULAR: Features = Features(4);
    /// Fabric relief and seam grooves as normal detail (bump mapping).
    pub const RELIEF: Features = Features(8);
    /// The indoor oval's hall around the rink (stands with spectators,
    /// walls, ceiling and light rigs, advertising on the padding), fill
    /// lights and an environment term, glossy ice. The hall is drawn once
    /// per camera with the rink, so a frame pays only for the lighting.
    pub const ARENA: Features = Features(16);
    /// The skater and the hall mirrored in the polished ice (a planar
    /// reflection, Fresnel-weighted): one more draw of the body per frame,
    /// the hall's once per camera.
    pub const REFLECTION: Features = Features(32);
    /// The skater's shadow softened as an extended light's is: sharp where
    /// the body nearly touches what it shades (the blades on the ice),
    /// wider with the distance to it (percentage-closer soft shadows, the
    /// key light 3° in radius); without it, a 3×3 filtered edge. The
    /// skater's faint reflection in the ice keeps the 3×3 edge either way.
    pub const SOFT_SHADOW: Features = Features(64);
    /// Every feature: the default.
    pub const ALL: Features = Features(127);
    /// None: flat suit colour, Lambert shading.
    pub const PLAIN: Features = Features(0);
    /// Names for `--look`, in bit order.
    pub const NAMES: [&'static str; 7] = [
        "face",
        "suit",
        "specular",
        "relief",
        "arena",
        "reflection",
        "soft-shadow",
    ];

    /// Whether every feature of `other` is on.
    pub fn contains(self, other: Features) -> bool {
        self.0 & other.0 == other.0
    }

    /// Parses `--look`: `full` (every feature), `plain` (none), or a
    /// comma-separated list of [`Features::NAMES`].
    pub fn parse(s: &str) -> Result<Features> {
        match s.trim() {
            "full" | "all" => return Ok(Features::ALL),
            "plain" | "none" => return Ok(Features::PLAIN),
            _ => {}
        }
        let mut bits = 0;
        for name in s.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            let i = Features::NAMES.iter().position(|n| *n == name).ok_or_else(|| {
                Error::Invalid(format!(
                    "look '{name}': expected full, plain or a comma-separated list of {}",
                    Features::NAMES.join(", ")
                ))
            })?;
            bits |= 1 << i;
        }
        Ok(Features(bits))
    }

    /// The names of the features that are on (for labels and reports).
    pub fn names(self) -> Vec<&'static str> {
        (0..Features::NAMES.len())
            .filter(|i| self.0 & (1 << i) != 0)
            .map(|i| Features::NAMES[i])
            .collect()
    }
}

impl Default for Features {
    fn default() -> Self {
        Features::ALL
    }
}

/// A frame's look: who and how.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Look {
    /// The skater's appearance.
    pub appearance: Appearance,
    /// The features drawn.
    pub features: Features,
}

impl Default for Appearance {
    fn default() -> Self {
        Appearance::design(0)
    }
}

/// SMPL and SMPL-X joint indices the surface frame is anchored on (the
/// built-in body shares SMPL's tree).
const PELVIS: usize = 0;
const HEAD: usize = 15;
/// Stature of the reference body glsl/body.frag's designs are drawn on, and
/// the height of its head joint above the pelvis joint (src/body/default).
const REFERENCE_STATURE: f64 = 1.75;
const REFERENCE_HEAD_Y: f64 = 0.60;

/// Per-vertex surface coordinates `[V*3]` the shaders paint in: the rest
/// pose seen in the frame of the 1.75 m reference body (metres, origin at
/// the pelvis joint, x to the body's left, y up, z forward), scaled by the
/// body's stature. Head vertices are placed from the head joint instead, so
/// the face lands on the face of a body whose neck is longer or shorter.
/// They move with the skin, so the paint stays on the body in every pose.
///
/// Works on any body in SMPL's layout (the built-in one, SMPL, SMPL-X);
/// stature is measured from the template without skates (part 6).
pub fn surface_coords(model: &BodyModel) -> Result<Vec<f32>> {
    let v = model.num_verts;
    if model.num_joints <= HEAD {
        return Err(Error::Invalid(format!(
            "body model: {} joints, the look needs SMPL's layout (head joint {HEAD})",
            model.num_joints
        )));
    }
    let t = &model.v_template;
    let joints = crate::body::lbs::regress_joints(model, t);
    let (pelvis, head) = (joints[PELVIS], joints[HEAD]);
    let skate = |i: usize| model.part_labels.as_ref().is_some_and(|l| l[i] == 6);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in (0..v).filter(|&i| !skate(i)) {
        lo = lo.min(t[3 * i + 1]);
        hi = hi.max(t[3 * i + 1]);
    }
    let stature = hi - lo;
    if stature.is_nan() || stature <= 0.0 {
        return Err(Error::Invalid("body model: the template has no height".into()));
    }
    let k = REFERENCE_STATURE / stature;
    let head_part = |i: usize| model.part_labels.as_ref().is_some_and(|l| l[i] == 0);
    let mut out = Vec::with_capacity(3 * v);
    for i in 0..v {
        let p = [t[3 * i], t[3 * i + 1], t[3 * i + 2]];
        let q = if head_part(i) {
            [
                (p[0] - head[0]) * k,
                (p[1] - head[1]) * k + REFERENCE_HEAD_Y,
                (p[2] - head[2]) * k,
            ]
        } else {
            [(p[0] - pelvis[0]) * k, (p[1] - pelvis[1]) * k, (p[2] - pelvis[2]) * k]
        };
        out.extend(q.iter().map(|&x| x as f32));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_repeat_and_cover_every_choice() {
        let a = Appearance::draw(1, "T01");
        assert_eq!(a, Appearance::draw(1, "T01"));
        let all: Vec<Appearance> = (0..400).map(|s| Appearance::draw(s, "T01")).collect();
        for d in 0..DESIGN_NAMES.len() as u8 {
            assert!(all.iter().any(|a| a.design == d), "design {d} never drawn");
        }
        for s in 0..SKIN_TONES as u8 {
            assert!(all.iter().any(|a| a.skin == s), "skin {s} never drawn");
        }
        assert!(all.iter().any(|a| a.lane == Lane::Inner) && all.iter().any(|a| a.lane == Lane::Outer));
        assert!(all.iter().all(|a| (1..=99).contains(&a.number)));
        // Fields are drawn independently: the design does not fix the skin.
        let d0: Vec<_> = all.iter().filter(|a| a.design == 0).collect();
        assert!(d0.iter().any(|a| a.skin != d0[0].skin));
    }

    #[test]
    fn packing_keeps_every_field_apart() {
        let a = Appearance {
            design: 5,
            skin: 3,
            hair: 2,
            lane: Lane::Outer,
            number: 99,
        };
        let p = a.packed();
        assert_eq!(p & 15, 5);
        assert_eq!((p >> 4) & 15, 3);
        assert_eq!((p >> 8) & 3, 2);
        assert_eq!((p >> 10) & 1, 1);
        assert_eq!(p >> 16, 99);
    }

    #[test]
    fn look_names_parse_both_ways() {
        assert_eq!(Features::parse("full").unwrap(), Features::ALL);
        assert_eq!(Features::parse("plain").unwrap(), Features::PLAIN);
        let f = Features::parse("face, specular").unwrap();
        assert!(f.contains(Features::FACE) && f.contains(Features::SPECULAR) && !f.contains(Features::SUIT));
        assert_eq!(f.names(), vec!["face", "specular"]);
        assert_eq!(
            Features::parse(&Features::ALL.names().join(",")).unwrap(),
            Features::ALL
        );
        let e = Features::parse("face,hood").unwrap_err().to_string();
        assert!(e.contains("hood") && e.contains("arena"), "{e}");
    }

    #[test]
    fn the_built_in_body_keeps_its_reference_coordinates() {
        // The built-in body is drawn in the reference frame the designs use:
        // its surface coordinates are its template relative to the pelvis.
        let m = crate::body::default_body(&Default::default());
        let s = surface_coords(&m).unwrap();
        let labels = m.part_labels.as_ref().unwrap();
        let (mut nose_z, mut top_y, mut sole_y) = (f32::MIN, f32::MIN, f32::MAX);
        for i in 0..m.num_verts {
            let p = &s[3 * i..3 * i + 3];
            if labels[i] == 0 {
                nose_z = nose_z.max(p[2]);
                top_y = top_y.max(p[1]);
            }
            if labels[i] != 6 {
                sole_y = sole_y.min(p[1]);
            }
        }
        // glsl/body.frag places the face by these (src/body/default/sdf.rs:
        // crown 0.802 m, nose tip 0.112 m forward, soles 0.945 m below).
        assert!((top_y - 0.80).abs() < 0.01, "crown {top_y}");
        assert!((nose_z - 0.112).abs() < 0.01, "nose {nose_z}");
        assert!((sole_y + 0.945).abs() < 0.01, "soles {sole_y}");
    }
}
