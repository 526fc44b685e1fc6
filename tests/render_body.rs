//! The body raster pass: the silhouette lands where the camera model projects
//! the f64 reference vertices, the output is deterministic, and it runs clean
//! under the validation layer.

mod common;

use glam::DVec3;
use odah::body::lbs_gpu::{SkinOptions, Skinner};
use odah::body::{lbs, BodyModel, DefaultBodyOptions, PoseParams};
use odah::render::{Appearance, BodyMesh, BodyRenderer, Camera, Features, Look};

/// An 8-bit sRGB value as linear light (the attachment encodes on write).
fn srgb_to_linear(c: u8) -> f64 {
    let c = c as f64 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

fn is_background(p: &[u8]) -> bool {
    // The clear colour (0.8, 0.82, 0.85) in sRGB; anything else is body.
    let clear = [231u8, 232, 237];
    p.iter().zip(clear).all(|(&a, b)| (a as i32 - b as i32).abs() <= 2)
}

/// Point `i` of a flat `[V*3]` array.
fn point(v: &[f64], i: u32) -> DVec3 {
    DVec3::from_slice(&v[3 * i as usize..3 * i as usize + 3])
}

/// A flat `[V*3]` array as points.
fn verts_of(v: &[f64]) -> Vec<DVec3> {
    v.chunks_exact(3).map(DVec3::from_slice).collect()
}

/// The triangles of a mesh as corner positions.
fn triangles(verts: &[f64], faces: &[u32]) -> Vec<[DVec3; 3]> {
    faces
        .chunks_exact(3)
        .map(|t| [point(verts, t[0]), point(verts, t[1]), point(verts, t[2])])
        .collect()
}

/// The direction towards the light the body pass uses, normalised.
fn light() -> DVec3 {
    DVec3::from(odah::render::body_pass::LIGHT_DIR.map(f64::from)).normalize()
}

/// The built-in body at 6,000 vertices: enough for every part to cover
/// pixels at the tests' 240–320 px images, quick to build and skin.
fn small_body() -> BodyModel {
    odah::body::default_body(&DefaultBodyOptions {
        target_vertices: 6000,
        ..Default::default()
    })
}

/// One frame of a random pose: β in ±1, each axis-angle component in ±`amplitude`.
fn random_pose(m: &BodyModel, seed: u64, amplitude: f64, transl: [f64; 3]) -> PoseParams {
    let mut rng = common::Rng(seed);
    PoseParams {
        betas: (0..m.num_betas).map(|_| rng.uniform(-1.0, 1.0)).collect(),
        poses: vec![(0..m.num_joints)
            .map(|_| [0; 3].map(|_| rng.uniform(-amplitude, amplitude)))
            .collect()],
        transl: vec![transl],
    }
}

/// Scene geometry for `SceneMesh`, a two-sided quad (both windings) at a time.
#[derive(Default)]
struct Quads {
    pos: Vec<f32>,
    nrm: Vec<f32>,
    parts: Vec<u32>,
    faces: Vec<u32>,
}

impl Quads {
    fn push(&mut self, corners: [DVec3; 4], normal: DVec3, part: u32) {
        let base = self.parts.len() as u32;
        for q in corners {
            self.pos.extend(q.to_array().map(|x| x as f32));
            self.nrm.extend(normal.to_array().map(|x| x as f32));
            self.parts.push(part);
        }
        self.faces.extend([base, base + 1, base + 2, base, base + 2, base + 3]);
        self.faces.extend([base, base + 2, base + 1, base, base + 3, base + 2]);
    }

    fn upload(&self, ctx: &odah::gpu::Context) -> odah::render::SceneMesh {
        odah::render::SceneMesh::new(ctx, &self.pos, &self.nrm, &self.parts, &self.faces).unwrap()
    }
}

/// Visits the points (x + `offset`, y + `offset`) of an `nx` × `ny` grid
/// inside triangle `c` (grid units, edges included) with the screen-space
/// weights of its corners there: the one edge-function rasteriser behind
/// the image, light-map and ice-grid references.
fn raster_grid(c: [(f64, f64); 3], nx: usize, ny: usize, offset: f64, mut visit: impl FnMut(usize, usize, [f64; 3])) {
    let [a, b, d] = c;
    let area = (b.0 - a.0) * (d.1 - a.1) - (b.1 - a.1) * (d.0 - a.0);
    if area.abs() < 1e-12 {
        return;
    }
    let span = |v: [f64; 3], n: usize| {
        let (lo, hi) = (v[0].min(v[1]).min(v[2]) - offset, v[0].max(v[1]).max(v[2]) - offset);
        (
            lo.ceil().max(0.0) as usize,
            ((hi.floor() + 1.0).max(0.0) as usize).min(n),
        )
    };
    let ((xa, xb), (ya, yb)) = (span([a.0, b.0, d.0], nx), span([a.1, b.1, d.1], ny));
    for y in ya..yb {
        for x in xa..xb {
            let (px, py) = (x as f64 + offset, y as f64 + offset);
            let e = |p: (f64, f64), q: (f64, f64)| ((q.0 - p.0) * (py - p.1) - (q.1 - p.1) * (px - p.0)) / area;
            let l = [e(b, d), e(d, a), e(a, b)];
            if l.iter().all(|&w| w >= 0.0) {
                visit(x, y, l);
            }
        }
    }
}

/// A CPU rasteriser in f64, independent of the raster passes: at every pixel
/// centre, the nearest triangle (by perspective-correct depth) covering it and
/// the perspective-correct barycentric weights of its corners there.
fn cpu_raster(cam: &Camera, tris: &[[DVec3; 3]]) -> Vec<Option<(usize, [f64; 3])>> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut best: Vec<Option<(usize, [f64; 3])>> = vec![None; w * h];
    let mut inv_z = vec![0.0f64; w * h];
    for (k, t) in tris.iter().enumerate() {
        let Some(p) = t.iter().map(|&q| cam.project(q)).collect::<Option<Vec<_>>>() else {
            continue;
        };
        let z = [p[0].2, p[1].2, p[2].2];
        raster_grid([0, 1, 2].map(|i| (p[i].0, p[i].1)), w, h, 0.5, |x, y, l| {
            let iz = l[0] / z[0] + l[1] / z[1] + l[2] / z[2];
            let i = y * w + x;
            if iz > inv_z[i] {
                inv_z[i] = iz;
                best[i] = Some((k, [l[0] / z[0] / iz, l[1] / z[1] / iz, l[2] / z[2] / iz]));
            }
        });
    }
    best
}

/// Linear light as the 8-bit sRGB value the attachment stores.
fn linear_to_srgb(c: f64) -> f64 {
    let s = if c <= 0.0031308 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    255.0 * s.clamp(0.0, 1.0)
}

#[test]
fn silhouette_matches_projected_reference_vertices() {
    let m = small_body();
    let ctx = common::gpu();
    let params = random_pose(&m, 11, 0.5, [0.3, -0.1, 0.2]);
    let skinner = Skinner::new(&ctx, &m, SkinOptions::default()).unwrap();
    let subject = skinner.subject(&ctx, &params.betas).unwrap();
    let posed = skinner.pose(&ctx, &subject, &params, false).unwrap();
    let mesh = BodyMesh::new(&ctx, &m).unwrap();
    let (w, h) = (320u32, 240u32);
    let cam = Camera::look_at(
        DVec3::new(2.5, 0.3, 4.0),
        DVec3::new(0.3, -0.2, 0.2),
        DVec3::Y,
        35.0,
        36.0,
        w,
        h,
    );
    let (cv, _) = lbs::pose_batch(&m, &params, true);
    // An independent coverage reference: every projected triangle rasterised on
    // the CPU at pixel centres (the silhouette of a closed mesh is the union of
    // all its triangles, so winding does not matter here).
    let reference: Vec<bool> = cpu_raster(&cam, &triangles(&cv, &m.faces))
        .iter()
        .map(|p| p.is_some())
        .collect();
    let ref_count = reference.iter().filter(|&&c| c).count();
    assert!(ref_count > 500, "reference silhouette has only {ref_count} pixels");
    for msaa in [1, 4] {
        let r = BodyRenderer::new(&ctx, w, h, msaa).unwrap();
        let img = r.render(&ctx, &mesh, &posed, 0, &cam, Look::default()).unwrap();
        let again = r.render(&ctx, &mesh, &posed, 0, &cam, Look::default()).unwrap();
        assert!(img == again, "msaa {msaa}: two renders differ");
        let gpu: Vec<bool> = img.chunks(4).map(|p| !is_background(&p[..3])).collect();
        let differ = gpu.iter().zip(&reference).filter(|(a, b)| a != b).count();
        // At 1 sample per pixel only pixels whose centre lies on an edge may
        // differ; with 4× MSAA, partly covered edge pixels blend and count too.
        let allowed = if msaa == 1 { ref_count / 100 } else { ref_count / 10 };
        assert!(
            differ <= allowed,
            "msaa {msaa}: {differ} of {ref_count} silhouette pixels differ from the reference"
        );
        if msaa == 4 {
            // MSAA only adds partial coverage at edges: every reference pixel is drawn.
            let missing = reference.iter().zip(&gpu).filter(|(r, g)| **r && !**g).count();
            assert!(missing <= ref_count / 200, "msaa 4 misses {missing} reference pixels");
        }
        eprintln!("msaa {msaa}: {differ} of {ref_count} pixels differ from the CPU coverage reference");
    }
    common::assert_clean(&ctx);
}

/// body.frag's colours in the plain look (a twin of its constants): the
/// first suit designs' main colours, skin tone 1, boots and the six scene
/// parts from `rink::ICE` on.
const OUTFITS: [[f64; 3]; 4] = [
    [0.02, 0.08, 0.60],
    [0.60, 0.03, 0.03],
    [0.80, 0.45, 0.02],
    [0.02, 0.02, 0.02],
];
const SKIN: [f64; 3] = [0.70, 0.45, 0.32];

/// The plain look (Lambert shading, one colour per part) in suit design
/// `design` with skin tone 1: what the CPU references shade.
fn plain(design: u8) -> Look {
    Look {
        appearance: Appearance {
            skin: 1,
            ..Appearance::design(design)
        },
        features: Features::PLAIN,
    }
}
const BOOT: [f64; 3] = [0.03, 0.03, 0.03];
const SCENE: [[f64; 3]; 6] = [
    [0.80, 0.86, 0.92],
    [0.92, 0.92, 0.92],
    [0.03, 0.15, 0.65],
    [0.70, 0.04, 0.04],
    [0.90, 0.90, 0.88],
    [0.05, 0.20, 0.55],
];

/// Part masks and the unshadowed shading against the CPU raster: every pixel
/// carries the part of the nearest triangle's first corner (the flat,
/// provoking vertex), 0 off the body, and is lit as body.frag says — base
/// colour × (0.25 + 0.75 max(n·l, 0)) with n the interpolated normal — for
/// the body in a suit and a backdrop holding every scene part.
#[test]
fn part_masks_and_shading_match_a_cpu_raster_of_the_parts() {
    use odah::render::{rink, ShadowBox};
    let m = small_body();
    let body_parts = m.part_labels.clone().unwrap();
    let ctx = common::gpu();
    let params = random_pose(&m, 23, 0.4, [0.1, 0.0, -0.1]);
    let (w, h) = (320u32, 240u32);
    let (eye, target) = (DVec3::new(1.0, 0.8, 4.0), DVec3::new(0.1, -0.1, 0.0));
    let cam = Camera::look_at(eye, target, DVec3::Y, 45.0, 36.0, w, h);
    // The backdrop: six two-sided vertical strips 0.8 m wide, one a scene
    // part each, facing the camera 3 m behind the body, all in view.
    let fwd = (target - eye).normalize();
    let right = fwd.cross(DVec3::Y).normalize();
    let up = right.cross(fwd);
    let mut backdrop = Quads::default();
    for (i, part) in (rink::ICE..=rink::PADDING).enumerate() {
        let x0 = -2.4 + 0.8 * i as f64;
        let corners = [(x0, -6.0), (x0 + 0.8, -6.0), (x0 + 0.8, 6.0), (x0, 6.0)]
            .map(|(a, b)| target + fwd * 3.0 + right * a + up * b);
        backdrop.push(corners, -fwd, part);
    }
    let scene = backdrop.upload(&ctx);
    let Quads { pos, parts, faces, .. } = backdrop;
    let skinner = Skinner::new(&ctx, &m, SkinOptions::default()).unwrap();
    let subject = skinner.subject(&ctx, &params.betas).unwrap();
    let posed = skinner.pose(&ctx, &subject, &params, false).unwrap();
    let mesh = BodyMesh::new(&ctx, &m).unwrap();
    let r = BodyRenderer::new(&ctx, w, h, 1).unwrap();

    // The reference: body and backdrop triangles, their parts and normals.
    let (cv, _) = lbs::pose_batch(&m, &params, true);
    let cn = lbs::vertex_normals(&cv, &m.faces);
    let pos64: Vec<f64> = pos.iter().map(|&x| x as f64).collect();
    let mut tris = triangles(&cv, &m.faces);
    let body_tris = tris.len();
    tris.extend(triangles(&pos64, &faces));
    let pixels = cpu_raster(&cam, &tris);
    let part_of = |k: usize| {
        if k < body_tris {
            body_parts[m.faces[3 * k] as usize] as u32
        } else {
            parts[faces[3 * (k - body_tris)] as usize]
        }
    };

    let mask = r.render_parts(&ctx, Some(&scene), &mesh, &posed, 0, &cam).unwrap();
    assert!(mask == r.render_parts(&ctx, Some(&scene), &mesh, &posed, 0, &cam).unwrap());
    let want: Vec<u8> = pixels
        .iter()
        .map(|p| match p {
            Some((k, _)) if *k < body_tris => part_of(*k) as u8 + 1,
            _ => 0,
        })
        .collect();
    let on_body = want.iter().filter(|&&p| p > 0).count();
    let wrong = mask.iter().zip(&want).filter(|(a, b)| a != b).count();
    let shown: std::collections::BTreeSet<u8> = want.iter().copied().collect();
    eprintln!("mask: {wrong} of {on_body} body pixels differ from the CPU raster; labels {shown:?}");
    assert!(shown.len() >= 6, "the pose shows only the labels {shown:?}");
    assert!(
        wrong <= on_body / 50,
        "{wrong} mask pixels differ from the CPU raster's parts ({on_body} on the body)"
    );

    let light = light();
    let img = r
        .render_in(&ctx, Some(&scene), &mesh, &posed, 0, &cam, plain(1), None)
        .unwrap();
    // Per part: pixels, and those more than 2 levels off.
    let mut by_part = std::collections::BTreeMap::<u32, (usize, usize)>::new();
    for (i, p) in pixels.iter().enumerate() {
        let Some((k, b)) = *p else { continue };
        let (base, n) = if k < body_tris {
            let t = &m.faces[3 * k..3 * k + 3];
            let n = (0..3).map(|c| point(&cn, t[c]) * b[c]).sum::<DVec3>().normalize();
            let base = match part_of(k) {
                0 | 3 => SKIN,
                5 | 6 => BOOT,
                _ => OUTFITS[1],
            };
            (base, n)
        } else {
            (SCENE[(part_of(k) - rink::ICE) as usize], -fwd)
        };
        let lambert = n.dot(light).max(0.0);
        let err = (0..3)
            .map(|c| (img[4 * i + c] as f64 - linear_to_srgb(base[c] * (0.25 + 0.75 * lambert))).abs())
            .fold(0.0, f64::max);
        let e = by_part.entry(part_of(k)).or_default();
        e.0 += 1;
        e.1 += (err > 2.0) as usize;
    }
    eprintln!("shading, (pixels, more than 2 levels off) per part: {by_part:?}");
    assert_eq!(
        by_part.len(),
        13,
        "not every body and scene part is in view: {by_part:?}"
    );
    for (part, (n, off)) in &by_part {
        assert!(
            *off <= n / 20,
            "part {part}: {off} of {n} pixels more than 2 levels from body.frag's shading on the CPU"
        );
    }

    // Self-shadowing from the shadow map: a CPU light map (the triangles
    // projected along the light onto 5 mm cells, each keeping its highest
    // point towards the light) says which body pixels another part shades
    // (something ≥ 5 cm above them over their whole 3×3 cells) and which see
    // the light (nothing 1 cm above). Shaded pixels drop to the ambient share
    // 0.25 / (0.25 + 0.75 n·l), lit ones keep their bytes; no acne.
    let shadowed = r
        .render_in(
            &ctx,
            Some(&scene),
            &mesh,
            &posed,
            0,
            &cam,
            plain(1),
            ShadowBox::around(&verts_of(&cv)),
        )
        .unwrap();
    let u_l = light.any_orthonormal_vector();
    let v_l = light.cross(u_l);
    let cell = 0.005;
    let n_cells = 500usize;
    let to_cell = |p: DVec3| {
        let at = |x: f64| ((x / cell) + 0.5 * n_cells as f64).floor();
        (at(p.dot(u_l)), at(p.dot(v_l)))
    };
    let mut top = vec![f64::NEG_INFINITY; n_cells * n_cells];
    for t in &tris[..body_tris] {
        let q = t.map(|p| {
            (
                p.dot(u_l) / cell + 0.5 * n_cells as f64,
                p.dot(v_l) / cell + 0.5 * n_cells as f64,
            )
        });
        let height = t.map(|p| p.dot(light));
        raster_grid(q, n_cells, n_cells, 0.5, |x, y, l| {
            let c = &mut top[y * n_cells + x];
            *c = c.max(l[0] * height[0] + l[1] * height[1] + l[2] * height[2]);
        });
    }
    let (mut shade_ok, mut lit_ok, mut bad) = (0, 0, 0);
    for (i, p) in pixels.iter().enumerate() {
        let Some((k, b)) = *p else { continue };
        if k >= body_tris {
            continue;
        }
        let t = &m.faces[3 * k..3 * k + 3];
        let q = (0..3).map(|c| point(&cv, t[c]) * b[c]).sum::<DVec3>();
        let n = (0..3).map(|c| point(&cn, t[c]) * b[c]).sum::<DVec3>().normalize();
        let lambert = n.dot(light);
        if lambert < 0.3 {
            continue;
        }
        let (cx, cy) = to_cell(q);
        let h = q.dot(light);
        let around: Vec<f64> = (-1..=1)
            .flat_map(|dy| (-1..=1).map(move |dx| (cx + dx as f64, cy + dy as f64)))
            .map(|(x, y)| top[y as usize * n_cells + x as usize])
            .collect();
        let px = &shadowed[4 * i..4 * i + 4];
        let ratio = srgb_to_linear(px[2].max(px[1]).max(px[0]))
            / srgb_to_linear(img[4 * i + 2].max(img[4 * i + 1]).max(img[4 * i]));
        if around.iter().all(|&t| t > h + 0.05) {
            if (ratio - 0.25 / (0.25 + 0.75 * lambert)).abs() < 0.06 {
                shade_ok += 1;
            } else {
                bad += 1;
            }
        } else if around.iter().all(|&t| t < h + 0.01) {
            if px == &img[4 * i..4 * i + 4] {
                lit_ok += 1;
            } else {
                bad += 1;
            }
        }
    }
    eprintln!("self-shadow: {shade_ok} shaded and {lit_ok} lit body pixels as the light map says, {bad} not");
    assert!(
        shade_ok > 50 && lit_ok > 1000,
        "too few decided pixels: {shade_ok} shaded, {lit_ok} lit"
    );
    assert!(
        bad <= (shade_ok + lit_ok) / 50,
        "{bad} body pixels shadowed otherwise than the light map says"
    );
    common::assert_clean(&ctx);
}

/// Labels land on the rendered pixels: small camera-facing squares drawn at
/// 3D points through a set-up's camera have their (coverage-weighted) pixel
/// centroids where `Camera::project` — the labels' projection — puts the
/// points: measured ≤ 0.12 px, asserted < 0.25 px (the issue asks < 0.5).
#[test]
fn projected_labels_land_on_the_rendered_pixels() {
    use odah::render::camera_setups::{rig, CameraConfig};
    let ctx = common::gpu();
    let (w, h) = (640u32, 360u32);
    let cfg = CameraConfig {
        width: w,
        height: h,
        ..Default::default()
    };
    let cam = rig(&cfg, 2, 0, 3.0, 0.5, 3.0).unwrap().cameras[0].camera.clone();
    let rot = |i: usize| DVec3::from(cam.r[i]);
    let (right, down, fwd) = (rot(0), rot(1), rot(2));
    let centre = cam.centre();
    // A grid of points at 4.5–5.5 m, at sub-pixel offsets.
    let mut pts = Vec::new();
    let mut rng = common::Rng(5);
    for gy in 0..3 {
        for gx in 0..5 {
            let (u, v) = (
                80.0 + 120.0 * gx as f64 + rng.uniform(-0.5, 0.5),
                70.0 + 110.0 * gy as f64 + rng.uniform(-0.5, 0.5),
            );
            let ray = (right * ((u - cam.cx) / cam.fx) + down * ((v - cam.cy) / cam.fy) + fwd).normalize();
            let d = rng.uniform(4.5, 5.5);
            pts.push(centre + ray * (d / ray.dot(fwd)));
        }
    }
    // Two-sided squares 8 cm across (10 px here), facing the camera.
    let mut squares = Quads::default();
    let s = 0.04;
    for p in &pts {
        let corners =
            [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].map(|(a, b)| *p + right * (a * s) + down * (b * s));
        squares.push(corners, -fwd, odah::render::rink::RED);
    }
    let scene = squares.upload(&ctx);
    // The body far behind the camera, out of view.
    let m = odah::body::default_body(&DefaultBodyOptions {
        target_vertices: 4000,
        ..Default::default()
    });
    let params = PoseParams {
        betas: vec![],
        poses: vec![vec![[0.0; 3]; m.num_joints]],
        transl: vec![(centre - fwd * 50.0).to_array()],
    };
    let skinner = Skinner::new(&ctx, &m, SkinOptions::default()).unwrap();
    let subject = skinner.subject(&ctx, &params.betas).unwrap();
    let posed = skinner.pose(&ctx, &subject, &params, false).unwrap();
    let mesh = BodyMesh::new(&ctx, &m).unwrap();
    // 4× MSAA, as the dataset renders: edge pixels carry their coverage,
    // which the centroid weights (from the green channel, linearised; the
    // squares' green is near zero, the background's high).
    let r = BodyRenderer::new(&ctx, w, h, 4).unwrap();
    let img = r
        .render_in(&ctx, Some(&scene), &mesh, &posed, 0, &cam, Look::default(), None)
        .unwrap();
    let g_bg = srgb_to_linear(img[1]);
    let red = |x: u32, y: u32| {
        let p = &img[((y * w + x) * 4) as usize..];
        ((g_bg - srgb_to_linear(p[1])) / g_bg).clamp(0.0, 1.0)
    };
    let mut worst: f64 = 0.0;
    for p in &pts {
        let (u, v, _) = cam.project(*p).unwrap();
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
        for y in (v as i64 - 15).max(0)..(v as i64 + 15).min(h as i64) {
            for x in (u as i64 - 15).max(0)..(u as i64 + 15).min(w as i64) {
                // Pixel centres are at +0.5 in the label convention.
                let a = red(x as u32, y as u32);
                sx += a * (x as f64 + 0.5);
                sy += a * (y as f64 + 0.5);
                n += a;
            }
        }
        assert!(n > 10.0, "marker at ({u:.1}, {v:.1}) not drawn ({n} pixels)");
        worst = worst.max(((sx / n - u).powi(2) + (sy / n - v).powi(2)).sqrt());
    }
    eprintln!("worst marker centroid vs label: {worst:.3} px");
    assert!(
        worst < 0.25,
        "rendered marker centroids {worst} px from their labels (issue: < 0.5 px)"
    );
    assert_eq!(ctx.validation_errors(), 0);
}

/// The skater's shadow from the shadow map: the ice where the light ray
/// through the trunk meets it is darkened to the ambient share (body.frag's
/// 0.25 of 0.25 + 0.75·l_y), ice away from the shadow keeps its colour to the
/// byte, and the same frame renders to the same bytes.
#[test]
fn shadow_map_darkens_the_ice_behind_the_body_along_the_light() {
    use odah::render::{rink, SceneMesh, ShadowBox};
    let ctx = common::gpu();
    let m = odah::body::default_body(&DefaultBodyOptions {
        target_vertices: 4000,
        ..Default::default()
    });
    let at = DVec3::new(20.0, 0.0, 2.0);
    let params = PoseParams {
        betas: vec![],
        poses: vec![vec![[0.0; 3]; m.num_joints]],
        transl: vec![at.to_array()],
    };
    // Stand the body on the ice: the f64 reference tells where its feet are.
    let (v, _) = lbs::pose_batch(&m, &params, true);
    let low = v.chunks_exact(3).map(|p| p[1]).fold(f64::INFINITY, f64::min);
    let params = PoseParams {
        transl: vec![[at.x, at.y - low + 0.002, at.z]],
        ..params
    };
    let (v, _) = lbs::pose_batch(&m, &params, true);
    let verts = verts_of(&v);
    let torso: Vec<DVec3> = verts
        .iter()
        .zip(m.part_labels.as_deref().unwrap())
        .filter(|(_, &p)| p == 1)
        .map(|(v, _)| *v)
        .collect();
    let chest = torso.iter().copied().sum::<DVec3>() / torso.len() as f64;
    let light = light();
    let on_ice = |p: DVec3| p - light * (p.y / light.y);
    let shadowed = on_ice(chest);
    let away = on_ice(chest) + DVec3::new(0.0, 0.0, 2.5);
    // Looking down at the shadow from the side the light goes to.
    let (w, h) = (640, 480);
    let cam = Camera::look_at(
        shadowed + DVec3::new(-1.5, 3.5, -4.0),
        shadowed,
        DVec3::Y,
        24.0,
        36.0,
        w,
        h,
    );
    let r = rink::track(10.0, 30.0, 2.0);
    let scene = SceneMesh::new(&ctx, &r.positions, &r.normals, &r.parts, &r.faces).unwrap();
    let skinner = Skinner::new(&ctx, &m, SkinOptions::default()).unwrap();
    let subject = skinner.subject(&ctx, &params.betas).unwrap();
    let posed = skinner.pose(&ctx, &subject, &params, true).unwrap();
    let mesh = BodyMesh::new(&ctx, &m).unwrap();
    let renderer = BodyRenderer::new(&ctx, w, h, 4).unwrap();
    let boxed = ShadowBox::around(&verts);
    // The hard shadow first (3×3 filtered edge): the ray cast below is its
    // reference; the soft shadow is checked against it at the end.
    let hard = Look {
        features: Features(Features::ALL.0 & !Features::SOFT_SHADOW.0),
        ..Look::default()
    };
    let lit = renderer
        .render_in(&ctx, Some(&scene), &mesh, &posed, 0, &cam, hard, None)
        .unwrap();
    let dark = renderer
        .render_in(&ctx, Some(&scene), &mesh, &posed, 0, &cam, hard, boxed)
        .unwrap();
    let again = renderer
        .render_in(&ctx, Some(&scene), &mesh, &posed, 0, &cam, hard, boxed)
        .unwrap();
    assert!(dark == again, "a shadowed frame differs between two renders");
    // Mean linear red over 5×5 pixels around a projected point.
    let patch = |img: &[u8], p: DVec3| {
        let (u, v, _) = cam.project(p).unwrap();
        assert!(
            u > 3.0 && v > 3.0 && u < w as f64 - 3.0 && v < h as f64 - 3.0,
            "{p} off screen"
        );
        let mut s = 0.0;
        for y in v as i64 - 2..=v as i64 + 2 {
            for x in u as i64 - 2..=u as i64 + 2 {
                s += srgb_to_linear(img[((y * w as i64 + x) * 4) as usize]);
            }
        }
        s / 25.0
    };
    let ratio = patch(&dark, shadowed) / patch(&lit, shadowed);
    let expect = 0.25 / (0.25 + 0.75 * light.y);
    assert!(
        (ratio - expect).abs() < 0.05,
        "shadowed ice at {ratio:.3} of its lit value; the ambient share is {expect:.3}"
    );
    assert_eq!(patch(&dark, away), patch(&lit, away), "ice outside the shadow changed");

    // The whole shadow: ice points on a 2 cm grid around the body, each
    // shadowed where the ray from it towards the light meets a triangle (the
    // triangles projected along the light onto the ice, rasterised at the
    // grid points). Points within a grid step of the shadow's edge (the PCF
    // softens it) and points the body hides from the camera are skipped.
    let ice_y = 0.005;
    let step = 0.02;
    let flat = |p: DVec3| {
        let q = p - light * ((p.y - ice_y) / light.y);
        (q.x, q.z)
    };
    let ground: Vec<(f64, f64)> = verts.iter().map(|&p| flat(p)).collect();
    let (mut x0, mut z0, mut x1, mut z1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for (x, z) in ground.iter().copied().chain(verts.iter().map(|p| (p.x, p.z))) {
        (x0, z0, x1, z1) = (x0.min(x), z0.min(z), x1.max(x), z1.max(z));
    }
    let (x0, z0) = (x0 - 0.5, z0 - 0.5);
    let (nx, nz) = (((x1 + 0.5 - x0) / step) as usize, ((z1 + 0.5 - z0) / step) as usize);
    let mut blocked = vec![false; nx * nz];
    let on_grid: Vec<(f64, f64)> = ground
        .iter()
        .map(|&(x, z)| ((x - x0) / step, (z - z0) / step))
        .collect();
    for t in m.faces.chunks_exact(3) {
        raster_grid([0, 1, 2].map(|i| on_grid[t[i] as usize]), nx, nz, 0.0, |i, k, _| {
            blocked[k * nx + i] = true;
        });
    }
    let body_px = cpu_raster(&cam, &triangles(&v, &m.faces));
    let (mut dark_ok, mut lit_ok, mut bad) = (0, 0, Vec::new());
    for k in 1..nz - 1 {
        for i in 1..nx - 1 {
            let here = blocked[k * nx + i];
            let edge = (k - 1..=k + 1).any(|kk| (i - 1..=i + 1).any(|ii| blocked[kk * nx + ii] != here));
            let p = DVec3::new(x0 + i as f64 * step, ice_y, z0 + k as f64 * step);
            let Some((u, v, _)) = cam.project(p) else { continue };
            let (x, y) = (u.floor() as i64, v.floor() as i64);
            if edge || x < 1 || y < 1 || x >= w as i64 - 1 || y >= h as i64 - 1 {
                continue;
            }
            let hidden =
                (y - 1..=y + 1).any(|yy| (x - 1..=x + 1).any(|xx| body_px[(yy * w as i64 + xx) as usize].is_some()));
            if hidden {
                continue;
            }
            let at = ((y * w as i64 + x) * 4) as usize;
            let ratio = srgb_to_linear(dark[at]) / srgb_to_linear(lit[at]);
            if here && (ratio - expect).abs() < 0.05 {
                dark_ok += 1;
            } else if !here && dark[at..at + 4] == lit[at..at + 4] {
                lit_ok += 1;
            } else {
                bad.push((p, here, ratio));
            }
        }
    }
    eprintln!(
        "shadow grid: {dark_ok} shadowed and {lit_ok} lit ice points as the ray cast says, {} not",
        bad.len()
    );
    assert!(
        dark_ok > 300 && lit_ok > 3000,
        "too few grid points seen: {dark_ok} shadowed, {lit_ok} lit"
    );
    assert!(
        bad.len() <= (dark_ok + lit_ok) / 200,
        "{} ice points shadowed otherwise than the ray cast says, e.g. {:?}",
        bad.len(),
        &bad[..bad.len().min(5)]
    );

    // The soft shadow: the same umbra well inside the ray cast's shadow,
    // the same bytes well outside it, and in between a penumbra that
    // widens with the occluder's height: sharp under the blades, wide
    // where the head's shadow falls.
    let soft = renderer
        .render_in(&ctx, Some(&scene), &mesh, &posed, 0, &cam, Look::default(), boxed)
        .unwrap();
    let again = renderer
        .render_in(&ctx, Some(&scene), &mesh, &posed, 0, &cam, Look::default(), boxed)
        .unwrap();
    assert!(soft == again, "a soft-shadowed frame differs between two renders");
    assert_ne!(soft, dark);
    // Grid distance to the other side of the ray cast's shadow edge, and the
    // height above the ice of what casts the nearest shadow.
    // The widest penumbra here is about 0.1 m (2 m from the head's shadow to
    // the head along the light, 3° of light). The umbra is checked from
    // 0.08 m inside the edge (the torso's shadow, 1.3 m from the torso),
    // open ice from 0.3 m outside it (the search for occluders reaches
    // further than the penumbra).
    let reach = (0.3 / step) as i64;
    let umbra_from = (0.08 / step) as i64;
    let height_at: Vec<f64> = {
        let mut h = vec![0.0f64; nx * nz];
        for t in m.faces.chunks_exact(3) {
            let top = t.iter().map(|&i| verts[i as usize].y).fold(0.0, f64::max);
            raster_grid([0, 1, 2].map(|i| on_grid[t[i] as usize]), nx, nz, 0.0, |i, k, _| {
                h[k * nx + i] = h[k * nx + i].max(top);
            });
        }
        h
    };
    let (mut umbra, mut open, mut off) = (0, 0, Vec::new());
    // (grid points in a partial shadow, edge points) per occluder height class.
    let mut width = [(0usize, 0usize); 2];
    for k in 1..nz - 1 {
        for i in 1..nx - 1 {
            let here = blocked[k * nx + i];
            let p = DVec3::new(x0 + i as f64 * step, ice_y, z0 + k as f64 * step);
            let Some((u, v, _)) = cam.project(p) else { continue };
            let (x, y) = (u.floor() as i64, v.floor() as i64);
            if x < 1 || y < 1 || x >= w as i64 - 1 || y >= h as i64 - 1 {
                continue;
            }
            let hidden =
                (y - 1..=y + 1).any(|yy| (x - 1..=x + 1).any(|xx| body_px[(yy * w as i64 + xx) as usize].is_some()));
            if hidden {
                continue;
            }
            // The nearest grid point on the other side, and its caster.
            let mut nearest: Option<(i64, usize)> = None;
            for dk in -reach..=reach {
                for di in -reach..=reach {
                    let (kk, ii) = (k as i64 + dk, i as i64 + di);
                    if kk < 0 || ii < 0 || kk >= nz as i64 || ii >= nx as i64 {
                        continue;
                    }
                    let j = kk as usize * nx + ii as usize;
                    let d = dk * dk + di * di;
                    if blocked[j] != here && nearest.is_none_or(|(b, _)| d < b) {
                        nearest = Some((d, j));
                    }
                }
            }
            let at = ((y * w as i64 + x) * 4) as usize;
            let ratio = srgb_to_linear(soft[at]) / srgb_to_linear(lit[at]);
            let nearest = match nearest {
                Some((d2, _)) if here && d2 > umbra_from * umbra_from => None,
                n => n,
            };
            match nearest {
                None if here => {
                    umbra += 1;
                    if (ratio - expect).abs() >= 0.05 {
                        off.push((p, here, ratio));
                    }
                }
                None => {
                    open += 1;
                    if soft[at..at + 4] != lit[at..at + 4] {
                        off.push((p, here, ratio));
                    }
                }
                Some((_, j)) => {
                    // Within 6 cm of the edge: partly lit or not, by caster.
                    let caster = if here { height_at[k * nx + i] } else { height_at[j] };
                    let class = if caster < 0.3 {
                        0
                    } else if caster > 1.0 {
                        1
                    } else {
                        continue;
                    };
                    let (d2, _) = nearest.unwrap();
                    if d2 <= 9 {
                        width[class].1 += 1;
                        width[class].0 += (ratio > expect + 0.05 && ratio < 0.95) as usize;
                    }
                }
            }
        }
    }
    let share = |c: (usize, usize)| c.0 as f64 / c.1.max(1) as f64;
    eprintln!(
        "soft shadow: {umbra} umbra and {open} open points, {} otherwise; partly lit near the edge: \
         {:.2} of {} points under low casters, {:.2} of {} under high ones",
        off.len(),
        share(width[0]),
        width[0].1,
        share(width[1]),
        width[1].1
    );
    assert!(umbra > 20 && open > 1000, "umbra {umbra}, open {open}");
    assert!(
        off.len() <= (umbra + open) / 200,
        "{} points deep in or far from the shadow changed, e.g. {:?}",
        off.len(),
        &off[..off.len().min(5)]
    );
    assert!(width[0].1 > 20 && width[1].1 > 20, "edge points {width:?}");
    assert!(
        share(width[1]) > 2.0 * share(width[0]),
        "the penumbra is no wider under the head than under the blades: {width:?}"
    );
    assert_eq!(ctx.validation_errors(), 0);
}

/// The point of the mesh (posed vertices `posed`) whose surface coordinates
/// (odah::render::appearance::surface_coords) are `target` in the two axes
/// `axes`, on a triangle of `part`, the one furthest along the third axis
/// in direction `sign`: where the shaders paint what they place at
/// `target`.
fn painted_point(m: &BodyModel, posed: &[f64], part: u8, axes: (usize, usize), target: (f64, f64), sign: f64) -> DVec3 {
    let surf = odah::render::appearance::surface_coords(m).unwrap();
    let labels = m.part_labels.as_ref().unwrap();
    let third = 3 - axes.0 - axes.1;
    let s = |i: u32, a: usize| surf[3 * i as usize + a] as f64;
    let mut best: Option<(f64, DVec3)> = None;
    for t in m.faces.chunks_exact(3) {
        if t.iter().any(|&i| labels[i as usize] != part) {
            continue;
        }
        let c = [0, 1, 2].map(|k| (s(t[k], axes.0), s(t[k], axes.1)));
        let mut found = None;
        raster_grid(c.map(|(x, y)| (x - target.0, y - target.1)), 1, 1, 0.0, |_, _, l| {
            found = Some(l)
        });
        let Some(l) = found else { continue };
        let depth = sign * (0..3).map(|k| l[k] * s(t[k], third)).sum::<f64>();
        if best.is_none_or(|(d, _)| depth > d) {
            best = Some((depth, (0..3).map(|k| point(posed, t[k]) * l[k]).sum()));
        }
    }
    best.expect("no triangle of the part covers the target").1
}

/// The look is paint in the body's surface coordinates: eyes and lips on
/// the face, hair behind, the lane's armband on the upper arm, each only
/// with its feature on; and it moves nothing: depth is the same for every
/// look, each paint feature changes the body and nothing off it, the
/// arena's light changes both, the reflection only the ice under the
/// mirror image.
#[test]
fn the_look_paints_face_hair_and_armband_and_moves_nothing() {
    use odah::render::appearance::Lane;
    let m = small_body();
    let ctx = common::gpu();
    let params = PoseParams {
        betas: vec![0.0; m.num_betas],
        poses: vec![vec![[0.0; 3]; m.num_joints]],
        // Standing on the ice (y = 0), which the reflection mirrors in.
        transl: vec![[0.0, 1.03, 0.0]],
    };
    let skinner = Skinner::new(&ctx, &m, SkinOptions::default()).unwrap();
    let subject = skinner.subject(&ctx, &params.betas).unwrap();
    let posed = skinner.pose(&ctx, &subject, &params, false).unwrap();
    let mesh = BodyMesh::new(&ctx, &m).unwrap();
    let (cv, _) = lbs::pose_batch(&m, &params, true);
    let (w, h) = (240u32, 240u32);
    let r = BodyRenderer::new(&ctx, w, h, 1).unwrap();
    let full = Look::default();
    let without = |f: Features| Look {
        features: Features(Features::ALL.0 & !f.0),
        ..full
    };
    // The linear colour at the pixel where `p` lands, seen from `from`.
    let colour_at = |p: DVec3, from: DVec3, look: Look| {
        let cam = Camera::look_at(p + from, p, DVec3::Y, 35.0, 36.0, w, h);
        let img = r.render(&ctx, &mesh, &posed, 0, &cam, look).unwrap();
        let (u, v, _) = cam.project(p).unwrap();
        let i = 4 * (v as usize * w as usize + u as usize);
        DVec3::new(
            srgb_to_linear(img[i]),
            srgb_to_linear(img[i + 1]),
            srgb_to_linear(img[i + 2]),
        )
    };
    let front = DVec3::new(0.0, 0.0, 0.6);
    // glsl/body.frag: iris at (±0.032, 0.700) m, lips at (0, 0.630), hair
    // at the back of the head; the body's left is +x.
    let iris = painted_point(&m, &cv, 0, (0, 1), (0.032, 0.700), 1.0);
    let lips = painted_point(&m, &cv, 0, (0, 1), (0.010, 0.632), 1.0);
    let cheek = painted_point(&m, &cv, 0, (0, 1), (0.045, 0.660), 1.0);
    let nape = painted_point(&m, &cv, 0, (0, 1), (0.0, 0.70), -1.0);
    let skin = colour_at(cheek, front, full);
    assert!(skin.x > skin.z && skin.x > 0.05, "cheek {skin}");
    let eye = colour_at(iris, front, full);
    assert!(
        eye.length() < 0.2 * skin.length(),
        "iris {eye} not dark against skin {skin}"
    );
    let bare = colour_at(iris, front, without(Features::FACE));
    assert!(
        (bare - skin).length() < 0.25 * skin.length(),
        "no face, yet the iris is {bare}"
    );
    let lip = colour_at(lips, front, full);
    assert!(
        lip.x / lip.y > 1.2 * skin.x / skin.y,
        "lips {lip} no redder than skin {skin}"
    );
    let hair = colour_at(nape, -front, full);
    let nape_bare = colour_at(nape, -front, without(Features::FACE));
    assert!(
        hair.length() < 0.3 * nape_bare.length(),
        "hair {hair} against skin {nape_bare}"
    );
    // The armband on the left upper arm, white for the inner lane and red
    // for the outer; the suit's blue without SUIT.
    let band = painted_point(&m, &cv, 2, (0, 2), (0.29, -0.03), 1.0);
    let above = DVec3::new(0.0, 0.6, 0.2);
    let lane = |l: Lane, f: Features| {
        colour_at(
            band,
            above,
            Look {
                appearance: Appearance {
                    lane: l,
                    ..full.appearance
                },
                features: f,
            },
        )
    };
    let (white, red) = (lane(Lane::Inner, Features::ALL), lane(Lane::Outer, Features::ALL));
    assert!(white.min_element() > 0.3, "inner lane's armband {white}");
    assert!(red.x > 4.0 * red.y && red.x > 4.0 * red.z, "outer lane's armband {red}");
    let suit = lane(Lane::Outer, Features::PLAIN);
    assert!(
        suit.z > 2.0 * suit.x,
        "plain look's sleeve {suit} is not design 0's blue"
    );
    // Brows: arched over the eyes, at 0.726 m above the iris' 0.700 m.
    let brow = painted_point(&m, &cv, 0, (0, 1), (0.034, 0.726), 1.0);
    let b = colour_at(brow, front, full);
    assert!(b.length() < 0.45 * skin.length(), "brow {b} against skin {skin}");
    // Hair colour from the appearance: blond (3) against black (0).
    let with_hair = |hair: u8| Look {
        appearance: Appearance {
            hair,
            ..full.appearance
        },
        ..full
    };
    let (blond, black) = (
        colour_at(nape, -front, with_hair(3)),
        colour_at(nape, -front, with_hair(0)),
    );
    assert!(
        blond.x > 4.0 * black.x + 0.02,
        "blond {blond} against black {black} hair"
    );
    // The start number (17 for Appearance::design) on the outer left thigh,
    // in glsl/body_shade.glsl's patch: white between the digits, ink on the
    // 7's top bar, the suit beyond the patch (the front of the thigh). The patch runs from the back (left of the
    // viewer) to the front; z ≈ r sin(angle) with the thigh's r ≈ 7.5 cm.
    let thigh = |y: f64, a: f64| painted_point(&m, &cv, 4, (1, 2), (y, 0.075 * a.sin()), 1.0);
    let side = DVec3::new(0.6, 0.0, 0.0);
    let at = |y: f64, a: f64, f: Features| colour_at(thigh(y, a), side, Look { features: f, ..full });
    let white = at(-0.21, 0.0, Features::ALL);
    assert!(white.min_element() > 0.2, "between the digits {white}");
    // (The digits' upright strokes are 4 mm wide: too thin to aim at.)
    let ink = at(-0.172, -0.189, Features::ALL);
    assert!(
        ink.max_element() < 0.2 * white.min_element(),
        "the 7's top bar: {ink} against {white}"
    );
    let bare = at(-0.21, 0.0, Features::PLAIN);
    assert!(bare.z > 2.0 * bare.x, "the plain look's thigh {bare} is not blue");
    let front_of_thigh = painted_point(&m, &cv, 4, (0, 1), (0.09, -0.21), 1.0);
    let beyond = colour_at(front_of_thigh, DVec3::new(0.0, 0.0, 0.6), full);
    assert!(
        beyond.z > 2.0 * beyond.x,
        "the thigh's front {beyond} is not the suit's blue"
    );

    // Paint only: over a floor, every look gives the same depth and the
    // same pixels off the body; each feature alone changes body pixels.
    let cam = Camera::look_at(
        DVec3::new(1.5, 1.2, 3.0),
        DVec3::new(0.0, 0.9, 0.0),
        DVec3::Y,
        35.0,
        36.0,
        w,
        h,
    );
    let mut floor = Quads::default();
    let y = 0.0;
    let c = [(-3.0, -3.0), (3.0, -3.0), (3.0, 3.0), (-3.0, 3.0)].map(|(x, z)| DVec3::new(x, y, z));
    floor.push(c, DVec3::Y, odah::render::rink::ICE);
    let scene = floor.upload(&ctx);
    let shadow = odah::render::ShadowBox::around(&verts_of(&cv));
    let draw = |look: Look| {
        let bg = r.background(&ctx, &scene, &cam, look).unwrap();
        r.render_on(&ctx, &bg, &mesh, &posed, 0, &cam, look, shadow, true)
            .unwrap()
    };
    let (img_full, depth_full) = draw(full);
    assert!(draw(full).0 == img_full, "the full look does not repeat bit for bit");
    let mask = r.render_parts(&ctx, Some(&scene), &mesh, &posed, 0, &cam).unwrap();
    let on_body: Vec<bool> = mask.iter().map(|&p| p > 0).collect();
    let (img_plain, depth_plain) = draw(plain(0));
    let mirrored: Vec<f64> = cv.chunks_exact(3).flat_map(|p| [p[0], -p[1], p[2]]).collect();
    let mirror = cpu_raster(&cam, &triangles(&mirrored, &m.faces));
    assert!(depth_plain == depth_full, "the look moved the depth");
    for (i, f) in Features::NAMES.iter().enumerate() {
        let (img, depth) = draw(Look {
            features: Features(1 << i),
            ..plain(0)
        });
        assert!(depth == depth_full, "{f} moved the depth");
        let (mut changed, mut off_body) = (0, 0);
        for (k, &b) in on_body.iter().enumerate() {
            let differs = img[4 * k..4 * k + 3] != img_plain[4 * k..4 * k + 3];
            if b {
                changed += differs as usize;
            } else {
                off_body += differs as usize;
            }
        }
        eprintln!("{f}: {changed} body pixels changed, {off_body} off the body");
        match Features(1 << i) {
            // The hall's light falls on the floor too.
            Features::ARENA => assert!(
                changed > 20 && off_body > 1000,
                "the arena's light: {changed}, {off_body}"
            ),
            // The soft shadow falls on the ice around the hard one's edge
            // and on the body (checked in the shadow test).
            Features::SOFT_SHADOW => assert!(off_body > 20, "the soft shadow: {changed}, {off_body}"),
            // The mirror image shows on the ice, never over the skater, and
            // only where the CPU raster of the mirrored body lands.
            Features::REFLECTION => {
                assert!(changed == 0 && off_body > 100, "the reflection: {changed}, {off_body}");
                let stray = (0..on_body.len())
                    .filter(|&k| img[4 * k..4 * k + 3] != img_plain[4 * k..4 * k + 3] && mirror[k].is_none())
                    .count();
                assert!(
                    stray * 50 <= off_body,
                    "{stray} of {off_body} reflection pixels off the mirror image"
                );
            }
            _ => {
                assert!(changed > 20, "{f} changes only {changed} body pixels");
                assert_eq!(off_body, 0, "{f} changes pixels off the body");
            }
        }
    }
    common::assert_clean(&ctx);
}

/// A body that brings its own texture: each triangle takes its own three
/// texture coordinates (`ft`), scattered over the image so that a wrong
/// triangle, a coordinate per vertex instead of per corner, or a flipped
/// image row order gives another colour. The image holds u in red and v in
/// green (linear light), so in the plain look — albedo × one light factor —
/// red / green at a pixel is the texture coordinate's u / v there, which
/// the f64 CPU raster gives from the perspective-correct barycentrics of
/// the triangle's corners.
#[test]
fn a_body_texture_paints_each_triangle_from_its_own_corners() {
    let mut m = small_body();
    let ctx = common::gpu();
    if !ctx.primitive_id {
        eprintln!(
            "skipped: {} has no gl_PrimitiveID in fragment shaders",
            ctx.device_name()
        );
        return;
    }
    // As a texture's layout does, the surface unrolled onto the image (its
    // front view, 6 image widths per metre, so that a triangle spans a few
    // hundredths of the image and a corner mixed up shows), but every
    // triangle an island of its own at a random place.
    let surf = odah::render::appearance::surface_coords(&m).unwrap();
    let nf = m.faces.len() / 3;
    let mut rng = common::Rng(41);
    let mut coords = Vec::with_capacity(nf * 6);
    for f in m.faces.chunks_exact(3) {
        let (cu, cv) = (rng.uniform(0.35, 0.65), rng.uniform(0.35, 0.65));
        let mid = |k: usize| f.iter().map(|&v| surf[3 * v as usize + k] as f64).sum::<f64>() / 3.0;
        let (mx, my) = (mid(0), mid(1));
        for &v in f {
            coords.push(cu + 6.0 * (surf[3 * v as usize] as f64 - mx));
            coords.push(cv + 6.0 * (surf[3 * v as usize + 1] as f64 - my));
        }
    }
    assert!(coords.iter().all(|c| (0.02..0.98).contains(c)));
    let uv = odah::body::UvMap {
        coords,
        faces: (0..3 * nf as u32).collect(),
    };
    m.uv = Some(uv.clone());
    // Texel (x, y), row 0 at the top: u = (x + ½) / n, v = 1 − (y + ½) / n.
    // At 256² the body samples mip levels up to about 3; at 2048² up to 6.
    let gradient = |n: u32| {
        let srgb = |l: f64| linear_to_srgb(l).round() as u8;
        let mut rgba = Vec::with_capacity((n * n * 4) as usize);
        for y in 0..n {
            for x in 0..n {
                let (u, v) = ((x as f64 + 0.5) / n as f64, 1.0 - (y as f64 + 0.5) / n as f64);
                rgba.extend([srgb(u), srgb(v), 0, 255]);
            }
        }
        odah::render::Texture::from_rgba(n, n, rgba).unwrap()
    };
    let params = random_pose(&m, 7, 0.3, [0.0, 0.0, 0.0]);
    let skinner = Skinner::new(&ctx, &m, SkinOptions::default()).unwrap();
    let subject = skinner.subject(&ctx, &params.betas).unwrap();
    let posed = skinner.pose(&ctx, &subject, &params, false).unwrap();
    let painted = BodyMesh::new(&ctx, &m).unwrap();
    let (w, h) = (240u32, 320u32);
    let cam = Camera::look_at(
        DVec3::new(0.4, 0.2, 3.2),
        DVec3::new(0.0, -0.1, 0.0),
        DVec3::Y,
        35.0,
        36.0,
        w,
        h,
    );
    let r = BodyRenderer::new(&ctx, w, h, 1).unwrap();
    let look = plain(0);
    let (cv, _) = lbs::pose_batch(&m, &params, true);
    let reference = cpu_raster(&cam, &triangles(&cv, &m.faces));
    for n in [256, 2048] {
        let mesh = BodyMesh::textured(&ctx, &m, &gradient(n)).unwrap();
        assert!(mesh.is_textured());
        let img = r.render(&ctx, &mesh, &posed, 0, &cam, look).unwrap();
        assert!(
            img == r.render(&ctx, &mesh, &posed, 0, &cam, look).unwrap(),
            "two renders differ"
        );
        // The texture changes colours, never coverage.
        let procedural = r.render(&ctx, &painted, &posed, 0, &cam, look).unwrap();
        let covered = |im: &[u8]| im.chunks(4).map(|p| !is_background(&p[..3])).collect::<Vec<_>>();
        assert_eq!(covered(&img), covered(&procedural), "the texture moved the silhouette");
        let mut errors = Vec::new();
        for (i, hit) in reference.iter().enumerate() {
            let Some((k, b)) = hit else { continue };
            // Away from edges, where the raster's triangle is the reference's,
            // and bright enough for 8-bit ratios.
            let (pr, pg) = (img[4 * i], img[4 * i + 1]);
            if b.iter().any(|&x| x < 0.1) || pr < 90 || pg < 90 {
                continue;
            }
            let t = &uv.faces[3 * k..3 * k + 3];
            let at = |axis: usize| (0..3).map(|c| b[c] * uv.coords[2 * t[c] as usize + axis]).sum::<f64>();
            let want = at(0) / at(1);
            let got = srgb_to_linear(pr) / srgb_to_linear(pg);
            errors.push((got / want - 1.0).abs());
        }
        errors.sort_by(f64::total_cmp);
        assert!(errors.len() > 800, "only {} pixels to compare", errors.len());
        let median = errors[errors.len() / 2];
        let p95 = errors[errors.len() * 95 / 100];
        eprintln!(
            "texture {n}²: {} pixels, red/green against the reference's u/v: median {:.4}, 95th percentile {:.4}",
            errors.len(),
            median,
            p95
        );
        assert!(median < 0.02 && p95 < 0.06, "{n}²: median {median}, p95 {p95}");
        // The full look (hall light, specular, reflection) draws too, clean.
        let full = r.render(&ctx, &mesh, &posed, 0, &cam, Look::default()).unwrap();
        assert_ne!(full, img);
    }
    common::assert_clean(&ctx);
}

/// A frame over a background is drawn, resolved and read back only in the
/// skater's rectangle and composited into the background's own read-back:
/// colour and depth are byte for byte the whole frame's, at 1× and 4×
/// MSAA, in the plain and the full look (shadow, soft shadow, reflection),
/// from cameras near and far; and a rig's cameras drawn at one frame with
/// one shadow map give each camera's own frame.
#[test]
fn the_skaters_rectangle_gives_the_whole_frames_bytes() {
    use odah::render::{rink, SceneMesh, ShadowBox};
    let ctx = common::gpu();
    let m = small_body();
    let at = DVec3::new(20.0, 0.0, 2.0);
    let base = random_pose(&m, 5, 0.4, at.to_array());
    let (v, _) = lbs::pose_batch(&m, &base, true);
    let low = v.chunks_exact(3).map(|p| p[1]).fold(f64::INFINITY, f64::min);
    let params = PoseParams {
        transl: vec![[at.x, at.y - low + 0.002, at.z]],
        ..base
    };
    let (v, _) = lbs::pose_batch(&m, &params, true);
    let verts = verts_of(&v);
    // The box as odah render makes it: the bounds of the skater grown by
    // the rig's margin (here its vertices').
    let lo = verts.iter().fold(DVec3::splat(f64::INFINITY), |a, &p| a.min(p));
    let hi = verts.iter().fold(DVec3::splat(f64::NEG_INFINITY), |a, &p| a.max(p));
    let shadow = ShadowBox::around(&[lo - 0.25, hi + 0.25]);
    let mut r = rink::track(0.0, 40.0, 2.0);
    r.append(&rink::arena(0.0, 40.0, 2.0));
    let scene = SceneMesh::new(&ctx, &r.positions, &r.normals, &r.parts, &r.faces).unwrap();
    let skinner = Skinner::new(&ctx, &m, SkinOptions::default()).unwrap();
    let subject = skinner.subject(&ctx, &params.betas).unwrap();
    let posed = skinner.pose(&ctx, &subject, &params, true).unwrap();
    let mesh = BodyMesh::new(&ctx, &m).unwrap();
    // The rectangle and the receiver from the skinned vertices' extent (as
    // odah render draws), the whole frame from the loose box: what the
    // tighter bounds leave out must be what the frame does not change.
    let fitted = shadow.map(|b| b.fitted(&posed.read_verts(&ctx, m.num_verts).unwrap()));
    assert!(fitted != shadow);
    let (w, h) = (480u32, 270u32);
    let pelvis = at + DVec3::new(0.0, 0.9, 0.0);
    // A side camera 5 m away and a 120 mm one 15 m ahead (the skater, its
    // shadow and reflection fill most of their frames: drawn whole), an
    // oblique one 12 m away and a front one 25 m ahead (a rectangle each).
    let cams = [
        (DVec3::new(0.0, 0.1, 5.0), 35.0),
        (DVec3::new(15.0, 0.1, 1.0), 120.0),
        (DVec3::new(-8.0, 0.1, 9.0), 35.0),
        (DVec3::new(25.0, 0.1, -3.0), 35.0),
    ]
    .map(|(o, f)| Camera::look_at(pelvis + o, pelvis, DVec3::Y, f, 36.0, w, h));
    let mut smaller = 0;
    for msaa in [1, 4] {
        let rect = BodyRenderer::new(&ctx, w, h, msaa).unwrap();
        let whole = BodyRenderer::new(&ctx, w, h, msaa).unwrap().with_full_frame(true);
        for look in [plain(1), Look::default()] {
            let mut each = Vec::new();
            let mut bgs = Vec::new();
            for cam in &cams {
                let bg = rect.background(&ctx, &scene, cam, look).unwrap();
                let bg_whole = whole.background(&ctx, &scene, cam, look).unwrap();
                let a = rect
                    .render_on(&ctx, &bg, &mesh, &posed, 0, cam, look, fitted, true)
                    .unwrap();
                let b = whole
                    .render_on(&ctx, &bg_whole, &mesh, &posed, 0, cam, look, shadow, true)
                    .unwrap();
                let (_, _, rw, rh) = rect.drawn_area(cam, fitted, look);
                assert_eq!(whole.drawn_area(cam, shadow, look), (0, 0, w, h));
                smaller += (rw * rh < w * h / 2) as usize;
                let differ = a.0.chunks(4).zip(b.0.chunks(4)).filter(|(x, y)| x != y).count();
                assert!(
                    differ == 0,
                    "msaa {msaa}: {differ} pixels differ in colour ({rw}×{rh} drawn)"
                );
                assert!(
                    a.1.iter().zip(&b.1).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "msaa {msaa}: depth differs"
                );
                let seen = cpu_raster(cam, &triangles(&v, &m.faces))
                    .iter()
                    .filter(|p| p.is_some())
                    .count();
                assert!(seen > 100, "the skater covers only {seen} pixels");
                each.push(a);
                bgs.push(bg);
            }
            // The rig's cameras at one frame, one shadow map for all, drawn
            // for the first camera (the map holds another box before).
            let elsewhere = ShadowBox::around(&[lo - 1.0, hi + 1.0]);
            rect.render_on(&ctx, &bgs[0], &mesh, &posed, 0, &cams[0], look, elsewhere, false)
                .unwrap();
            let views: Vec<_> = bgs
                .iter()
                .zip(&cams)
                .map(|(b, c)| (odah::render::body_pass::Under::Background(b), c))
                .collect();
            let rig = rect
                .render_rig_frame(&ctx, &views, &mesh, &posed, 0, look, fitted, true)
                .unwrap();
            assert!(rig == each, "msaa {msaa}: a shared shadow map changed a camera's frame");
            // One shader reading each fragment's part and the look at run
            // time, on the rink and the body alike, paints what the
            // pipelines specialised for each part and the look paint.
            let one = BodyRenderer::new(&ctx, w, h, msaa)
                .unwrap()
                .with_specialized_shaders(false);
            for (cam, a) in cams.iter().zip(&each) {
                let bg = one.background(&ctx, &scene, cam, look).unwrap();
                let b = one
                    .render_on(&ctx, &bg, &mesh, &posed, 0, cam, look, fitted, true)
                    .unwrap();
                let differ = a.0.chunks(4).zip(b.0.chunks(4)).filter(|(x, y)| x != y).count();
                assert_eq!(differ, 0, "msaa {msaa}: specialised shading changed {differ} pixels");
            }
            // Timing each part of a frame changes nothing drawn.
            let timed = BodyRenderer::new(&ctx, w, h, msaa)
                .unwrap()
                .with_part_times(&ctx)
                .unwrap();
            let t = timed
                .render_on(&ctx, &bgs[0], &mesh, &posed, 0, &cams[0], look, fitted, true)
                .unwrap();
            assert!(t == each[0], "msaa {msaa}: timing the parts changed the frame");
            let parts = timed.part_times();
            assert_eq!(parts.len(), if ctx.timestamps { 5 } else { 1 }, "{parts:?}");
            assert!(parts.iter().all(|(_, ms)| ms.is_finite() && *ms >= 0.0), "{parts:?}");
        }
    }
    assert!(
        smaller >= 8,
        "only {smaller} of 16 frames drew less than half the image"
    );
    common::assert_clean(&ctx);
}
