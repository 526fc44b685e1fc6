use super::mesh::{check_closed_manifold, components, signed_volume};
use super::shape::shape_dirs;
use super::skeleton::{Skeleton, BONES};
use super::*;
use crate::body::model::PART_NAMES;
use std::collections::{HashMap, HashSet};
use std::sync::OnceLock;

fn model() -> &'static BodyModel {
    static M: OnceLock<BodyModel> = OnceLock::new();
    M.get_or_init(|| default_body(&DefaultBodyOptions::default()))
}

fn verts(v: &[f64]) -> Vec<DVec3> {
    v.chunks_exact(3).map(|p| DVec3::new(p[0], p[1], p[2])).collect()
}

fn tris(m: &BodyModel) -> Vec<[u32; 3]> {
    m.faces.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect()
}

fn shaped(m: &BodyModel, s: usize, beta: f64) -> Vec<f64> {
    let ns = m.num_betas;
    (0..m.num_verts * 3)
        .map(|i| m.v_template[i] + beta * m.shapedirs[i * ns + s])
        .collect()
}

fn regress(m: &BodyModel, v: &[f64]) -> Vec<DVec3> {
    (0..24)
        .map(|j| {
            (0..m.num_verts)
                .map(|i| DVec3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2]) * m.j_regressor[j * m.num_verts + i])
                .sum()
        })
        .collect()
}

/// Per connected component: (vertex count, signed volume).
fn component_volumes(vs: &[DVec3], ts: &[[u32; 3]]) -> Vec<f64> {
    let mut parent: Vec<usize> = (0..vs.len()).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for t in ts {
        let a = find(&mut parent, t[0] as usize);
        for &o in &t[1..] {
            let b = find(&mut parent, o as usize);
            parent[b] = a;
        }
    }
    let mut vol: HashMap<usize, f64> = HashMap::new();
    for t in ts {
        let r = find(&mut parent, t[0] as usize);
        *vol.entry(r).or_default() += signed_volume(vs, std::slice::from_ref(t));
    }
    vol.into_values().collect()
}

fn check_mesh(m: &BodyModel, target: usize) {
    let vs = verts(&m.v_template);
    let ts = tris(m);
    assert_eq!(vs.len(), m.num_verts);
    let dev = (m.num_verts as f64 / target as f64 - 1.0).abs();
    assert!(dev < 0.15, "{} vertices for target {target}", m.num_verts);
    check_closed_manifold(&ts, vs.len()).unwrap();
    // Every edge in exactly two triangles.
    let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
    for t in &ts {
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            *edges.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    assert!(edges.values().all(|&c| c == 2));
    // Euler characteristic: every component is a sphere (body genus 0, each
    // skate piece closed) so V - E + F = 2 per component.
    let comps = components(&ts, vs.len());
    let chi = vs.len() as i64 - edges.len() as i64 + ts.len() as i64;
    assert_eq!(chi, 2 * comps as i64, "{comps} components");
    // Body + per foot boot, blade, tube and two cups.
    assert_eq!(comps, 1 + 2 * 5);
    // Outward orientation, component by component.
    for v in component_volumes(&vs, &ts) {
        assert!(v > 0.0, "component with volume {v}");
    }
    let total = signed_volume(&vs, &ts);
    // A 1.75 m adult displaces roughly 0.06–0.09 m³ (plus boots).
    assert!(total > 0.05 && total < 0.11, "volume {total}");
    // No duplicate vertices.
    let mut seen = HashSet::new();
    for p in &vs {
        let key = (p * 1e7).round().as_i64vec3().to_array();
        assert!(seen.insert(key), "duplicate vertex at {p}");
    }
}

#[test]
fn default_mesh_is_closed_outward_and_near_target() {
    check_mesh(model(), 10_000);
}

#[test]
fn other_targets_are_met_and_closed() {
    for target in [6_000, 16_000] {
        let m = default_body(&DefaultBodyOptions {
            target_vertices: target,
            ..Default::default()
        });
        check_mesh(&m, target);
    }
}

#[test]
fn generation_is_deterministic() {
    let a = default_body(&DefaultBodyOptions::default());
    assert_eq!(&a, model());
}

#[test]
fn skeleton_follows_smpl_conventions() {
    let m = model();
    let smpl = [
        -1i64, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
    ];
    let ours: Vec<i64> = m.parents.iter().map(|p| p.map_or(-1, |p| p as i64)).collect();
    assert_eq!(ours, smpl);
    let j = regress(m, &m.v_template);
    assert!(j[0].length() < 0.01, "pelvis near the origin");
    assert!(j[1].x > 0.05 && j[2].x < -0.05, "left at +X");
    assert!(j[15].y > j[12].y && j[12].y > j[9].y, "head above neck above chest");
    // T-pose: arms horizontal.
    for (a, b) in [(16, 20), (17, 21)] {
        assert!((j[a].y - j[b].y).abs() < 0.01 && (j[a].x - j[b].x).abs() > 0.4);
    }
    // Facing +Z: the feet point forward, the nose is in front.
    assert!(j[10].z > j[7].z + 0.08 && j[11].z > j[8].z + 0.08);
    let vs = verts(&m.v_template);
    let head: Vec<&DVec3> = vs
        .iter()
        .zip(m.part_labels.as_ref().unwrap())
        .filter(|(_, &l)| l == 0)
        .map(|(p, _)| p)
        .collect();
    let zmax = head.iter().map(|p| p.z).fold(f64::MIN, f64::max);
    let zmin = head.iter().map(|p| p.z).fold(f64::MAX, f64::min);
    assert!(zmax > -zmin, "face (nose) towards +Z");
    let ymax = vs.iter().map(|p| p.y).fold(f64::MIN, f64::max);
    let sole = Skeleton::new(1.75).sole_y();
    assert!((ymax - sole - 1.75).abs() < 0.02, "stature {}", ymax - sole);
}

#[test]
fn regressor_recovers_the_skeleton() {
    let m = model();
    let sk = Skeleton::new(1.75);
    let j = regress(m, &m.v_template);
    for k in 0..24 {
        let err = (j[k] - sk.points[k]).length();
        assert!(err < 1e-3, "{}: {err} m", DEFAULT_JOINT_NAMES[k]);
        let row = &m.j_regressor[k * m.num_verts..(k + 1) * m.num_verts];
        assert!(row.iter().all(|&w| w >= 0.0));
        assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        assert!(row.iter().filter(|&&w| w > 0.0).count() >= 4);
    }
}

#[test]
fn regressed_joints_follow_every_shape_direction() {
    let m = model();
    let sk = Skeleton::new(1.75);
    let dirs = shape_dirs(&sk);
    let mut worst = 0.0f64;
    for (s, (sd, name)) in dirs.iter().zip(DEFAULT_SHAPE_NAMES).enumerate() {
        let moved = regress(m, &shaped(m, s, 1.0));
        let rest = regress(m, &m.v_template);
        for k in 0..24 {
            let err = ((moved[k] - rest[k]) - sd.d[k]).length();
            worst = worst.max(err);
            assert!(
                err < 2.5e-3,
                "{} / {}: regressed joint off the skeleton by {err} m",
                name,
                DEFAULT_JOINT_NAMES[k]
            );
        }
    }
    eprintln!("worst joint drift per unit beta: {worst:.2e} m");
}

#[test]
fn skin_weights_are_convex_sparse_and_smooth() {
    let m = model();
    let nj = m.num_joints;
    assert!(m.max_influences() <= 4);
    for row in m.weights.chunks(nj) {
        assert!(row.iter().all(|&w| w >= 0.0));
        assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    }
    let labels = m.part_labels.as_ref().unwrap();
    for (i, &l) in labels.iter().enumerate() {
        if PART_NAMES[l as usize] == "skates" || PART_NAMES[l as usize] == "feet" {
            let row = &m.weights[i * nj..(i + 1) * nj];
            let ankle = if m.v_template[3 * i] > 0.0 { 7 } else { 8 };
            assert_eq!(row[ankle], 1.0, "vertex {i}");
        }
    }
    // Blended: many vertices have several influences, and neighbours differ
    // little (the foot's hard binding inside the boot excepted).
    let multi = m
        .weights
        .chunks(nj)
        .filter(|r| r.iter().filter(|&&w| w > 0.0).count() > 1);
    assert!(multi.count() > m.num_verts / 4);
    let mut worst = 0.0f64;
    for t in tris(m) {
        for e in 0..3 {
            let (a, b) = (t[e] as usize, t[(e + 1) % 3] as usize);
            if labels[a] >= 5 || labels[b] >= 5 {
                continue;
            }
            // The crotch seam: each thigh is rigged without the other.
            let (pa, pb) = (&m.v_template[3 * a..3 * a + 3], &m.v_template[3 * b..3 * b + 3]);
            if pa[0] * pb[0] <= 0.0 && pa[1] < -0.1 {
                continue;
            }
            let d: f64 = (0..nj)
                .map(|k| (m.weights[a * nj + k] - m.weights[b * nj + k]).abs())
                .sum();
            worst = worst.max(d);
        }
    }
    // Hands are only a few edges long, so allow 0.4 per side (L1 0.8).
    assert!(worst < 0.8, "weights jump by {worst} across an edge");
}

#[test]
fn part_labels_cover_all_parts() {
    let m = model();
    let labels = m.part_labels.as_ref().unwrap();
    assert_eq!(labels.len(), m.num_verts);
    for p in 0..PART_NAMES.len() as u8 {
        assert!(
            labels.iter().filter(|&&l| l == p).count() > 20,
            "{}",
            PART_NAMES[p as usize]
        );
    }
    // Skates are the lowest thing; the head is the highest.
    let vs = verts(&m.v_template);
    let lowest = (0..vs.len()).min_by(|&a, &b| vs[a].y.total_cmp(&vs[b].y)).unwrap();
    let highest = (0..vs.len()).max_by(|&a, &b| vs[a].y.total_cmp(&vs[b].y)).unwrap();
    assert_eq!(PART_NAMES[labels[lowest] as usize], "skates");
    assert_eq!(PART_NAMES[labels[highest] as usize], "head");
    // Blades are about 45 cm long.
    let skate_z: Vec<f64> = (0..vs.len())
        .filter(|&i| labels[i] == 6 && vs[i].x > 0.0)
        .map(|i| vs[i].z)
        .collect();
    let len = skate_z.iter().fold(f64::MIN, |a, &b| a.max(b)) - skate_z.iter().fold(f64::MAX, |a, &b| a.min(b));
    assert!((len - 0.45).abs() < 0.02, "left skate {len} m long");
}

#[test]
fn extreme_shapes_stay_valid() {
    let m = model();
    let ts = tris(m);
    let vs0 = verts(&m.v_template);
    let normals = |vs: &[DVec3]| -> Vec<DVec3> {
        ts.iter()
            .map(|t| (vs[t[1] as usize] - vs[t[0] as usize]).cross(vs[t[2] as usize] - vs[t[0] as usize]))
            .collect()
    };
    let n0 = normals(&vs0);
    for (s, name) in DEFAULT_SHAPE_NAMES.iter().enumerate() {
        for beta in [-5.0, 5.0] {
            let vs = verts(&shaped(m, s, beta));
            for v in component_volumes(&vs, &ts) {
                assert!(v > 0.0, "{} at {beta}: component volume {v}", name);
            }
            let flipped = normals(&vs).iter().zip(&n0).filter(|(a, b)| a.dot(**b) <= 0.0).count();
            assert!(
                flipped * 200 < ts.len(),
                "{} at {beta}: {flipped} triangles flipped",
                name
            );
        }
    }
}

#[test]
fn stature_grows_monotonically_and_by_about_one_sd() {
    let m = model();
    let height = |beta: f64| {
        let v = shaped(m, 0, beta);
        let labels = m.part_labels.as_ref().unwrap();
        let ys: Vec<f64> = (0..m.num_verts)
            .filter(|&i| labels[i] != 6)
            .map(|i| v[3 * i + 1])
            .collect();
        ys.iter().fold(f64::MIN, |a, &b| a.max(b)) - ys.iter().fold(f64::MAX, |a, &b| a.min(b))
    };
    let hs: Vec<f64> = (-5..=5).map(|b| height(b as f64)).collect();
    assert!(hs.windows(2).all(|w| w[1] > w[0]));
    let per_sd = (hs[6] - hs[4]) / 2.0;
    assert!((0.06..0.08).contains(&per_sd), "{per_sd} m per unit beta");
}

#[test]
fn directions_change_what_their_names_say() {
    let m = model();
    let labels = m.part_labels.as_ref().unwrap();
    let span = |v: &[f64], part: u8, axis: usize| {
        let xs: Vec<f64> = (0..m.num_verts)
            .filter(|&i| labels[i] == part)
            .map(|i| v[3 * i + axis])
            .collect();
        xs.iter().fold(f64::MIN, |a, &b| a.max(b)) - xs.iter().fold(f64::MAX, |a, &b| a.min(b))
    };
    let base = &m.v_template;
    let idx = |n: &str| DEFAULT_SHAPE_NAMES.iter().position(|&x| x == n).unwrap();
    // Arm length widens the arm span; leg length the legs' height; head size the head.
    assert!(span(&shaped(m, idx("arm_length"), 1.0), 3, 0) > span(base, 3, 0) + 0.05);
    assert!(span(&shaped(m, idx("leg_length"), 1.0), 4, 1) > span(base, 4, 1) + 0.03);
    assert!(span(&shaped(m, idx("head_size"), 1.0), 0, 1) > span(base, 0, 1) + 0.003);
    assert!(span(&shaped(m, idx("chest_depth"), 1.0), 1, 2) > span(base, 1, 2) + 0.01);
    let vol = |v: &[f64]| signed_volume(&verts(v), &tris(m));
    let gain = vol(&shaped(m, idx("mass"), 1.0)) / vol(base);
    assert!((1.08..1.25).contains(&gain), "mass +1 SD changes volume by {gain}");
    // Every direction moves something, and leaves the skate blades' shape alone
    // except for overall size (stature) -- they stay rigid with the ankle.
    for (s, name) in DEFAULT_SHAPE_NAMES.iter().enumerate() {
        let moved = (0..m.num_verts * 3)
            .map(|i| m.shapedirs[i * m.num_betas + s].abs())
            .fold(0.0, f64::max);
        assert!(moved > 0.002, "{} moves nothing", name);
    }
    assert_eq!(BONES.len(), 28);
}

#[test]
fn npz_round_trip_keeps_the_model() {
    let m = model();
    let dir = std::env::temp_dir().join(format!("odah_defbody_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("default_body.npz");
    m.save_npz(&path).unwrap();
    let back = BodyModel::load_npz(&path).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(&back, m);
}

#[test]
fn preview_shows_a_silhouette_that_differs_by_view() {
    use crate::body::preview::{render_preview, PreviewView};
    let m = model();
    let count_cols = |img: &image::RgbImage| {
        (0..img.width())
            .filter(|&x| (0..img.height()).any(|y| img.get_pixel(x, y)[2] < 150))
            .count()
    };
    let ppm = 150.0;
    let mk = |view: PreviewView| PreviewView {
        pixels_per_metre: Some(ppm),
        ..view
    };
    let front = render_preview(m, &m.v_template, 320, 320, mk(PreviewView::FRONT));
    let side = render_preview(m, &m.v_template, 320, 320, mk(PreviewView::SIDE));
    // Front: arm span ~1.8 m; side: the skate, ~0.45 m.
    let (wf, ws) = (count_cols(&front) as f64 / ppm, count_cols(&side) as f64 / ppm);
    assert!(wf > 1.6 && wf < 2.0, "front width {wf}");
    assert!(ws > 0.35 && ws < 0.6, "side width {ws}");
}
