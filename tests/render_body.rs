//! The body raster pass: the silhouette lands where the camera model projects
//! the f64 reference vertices, the output is deterministic, and it runs clean
//! under the validation layer.

mod common;

use glam::DVec3;
use odah::body::lbs_gpu::{SkinOptions, Skinner};
use odah::body::{lbs, DefaultBodyOptions, PoseParams};
use odah::render::{BodyMesh, BodyRenderer, Camera};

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

#[test]
fn silhouette_matches_projected_reference_vertices() {
    let m = odah::body::default_body(&DefaultBodyOptions {
        target_vertices: 6000,
        ..Default::default()
    });
    let ctx = common::gpu();
    let mut rng = common::Rng(11);
    let params = PoseParams {
        betas: (0..m.num_betas).map(|_| rng.uniform(-1.0, 1.0)).collect(),
        poses: vec![(0..m.num_joints)
            .map(|_| [0; 3].map(|_| rng.uniform(-0.5, 0.5)))
            .collect()],
        transl: vec![[0.3, -0.1, 0.2]],
    };
    let skinner = Skinner::new(&ctx, &m, SkinOptions::default()).unwrap();
    let subject = skinner.subject(&ctx, &params.betas).unwrap();
    let posed = skinner.pose(&ctx, &subject, &params, false).unwrap();
    let mesh = BodyMesh::new(&ctx, &m.faces, m.part_labels.as_deref(), m.num_verts).unwrap();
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
    let uv: Vec<(f64, f64)> = cv
        .chunks(3)
        .map(|p| {
            let (u, v, _) = cam.project(DVec3::new(p[0], p[1], p[2])).unwrap();
            (u, v)
        })
        .collect();
    let mut reference = vec![false; (w * h) as usize];
    for t in m.faces.chunks(3) {
        let [a, b, c] = [uv[t[0] as usize], uv[t[1] as usize], uv[t[2] as usize]];
        let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
        if area.abs() < 1e-12 {
            continue;
        }
        let (xa, xb) = (
            a.0.min(b.0).min(c.0).floor().max(0.0) as u32,
            a.0.max(b.0).max(c.0).ceil().min(w as f64) as u32,
        );
        let (ya, yb) = (
            a.1.min(b.1).min(c.1).floor().max(0.0) as u32,
            a.1.max(b.1).max(c.1).ceil().min(h as f64) as u32,
        );
        for y in ya..yb {
            for x in xa..xb {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let e = |p: (f64, f64), q: (f64, f64)| ((q.0 - p.0) * (py - p.1) - (q.1 - p.1) * (px - p.0)) / area;
                if e(a, b) >= 0.0 && e(b, c) >= 0.0 && e(c, a) >= 0.0 {
                    reference[(y * w + x) as usize] = true;
                }
            }
        }
    }
    let ref_count = reference.iter().filter(|&&c| c).count();
    assert!(ref_count > 500, "reference silhouette has only {ref_count} pixels");
    for msaa in [1, 4] {
        let r = BodyRenderer::new(&ctx, w, h, msaa).unwrap();
        let img = r.render(&ctx, &mesh, &posed, 0, &cam, 0).unwrap();
        let again = r.render(&ctx, &mesh, &posed, 0, &cam, 0).unwrap();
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

/// Labels land on the rendered pixels: small camera-facing squares drawn at
/// 3D points through a set-up's camera have their (coverage-weighted) pixel
/// centroids where `Camera::project` — the labels' projection — puts the
/// points: measured ≤ 0.12 px, asserted < 0.25 px (the issue asks < 0.5).
#[test]
fn projected_labels_land_on_the_rendered_pixels() {
    use odah::render::camera_setups::{rig, CameraConfig};
    use odah::render::SceneMesh;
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
    let (mut pos, mut nrm, mut parts, mut faces) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let s = 0.04;
    for p in &pts {
        let base = parts.len() as u32;
        for (a, b) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let q = *p + right * (a * s) + down * (b * s);
            pos.extend([q.x as f32, q.y as f32, q.z as f32]);
            nrm.extend((-fwd).to_array().map(|x| x as f32));
            parts.push(odah::render::rink::RED);
        }
        faces.extend([base, base + 1, base + 2, base, base + 2, base + 3]);
        faces.extend([base, base + 2, base + 1, base, base + 3, base + 2]);
    }
    let scene = SceneMesh::new(&ctx, &pos, &nrm, &parts, &faces).unwrap();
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
    let mesh = BodyMesh::new(&ctx, &m.faces, m.part_labels.as_deref(), m.num_verts).unwrap();
    // 4× MSAA, as the dataset renders: edge pixels carry their coverage,
    // which the centroid weights (from the green channel, linearised; the
    // squares' green is near zero, the background's high).
    let r = BodyRenderer::new(&ctx, w, h, 4).unwrap();
    let img = r
        .render_in(&ctx, Some(&scene), &mesh, &posed, 0, &cam, 0, None)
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
    let verts: Vec<DVec3> = v.chunks_exact(3).map(|p| DVec3::new(p[0], p[1], p[2])).collect();
    let torso: Vec<DVec3> = verts
        .iter()
        .zip(m.part_labels.as_deref().unwrap())
        .filter(|(_, &p)| p == 1)
        .map(|(v, _)| *v)
        .collect();
    let chest = torso.iter().copied().sum::<DVec3>() / torso.len() as f64;
    let light = DVec3::new(0.3, 0.9, 0.4).normalize();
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
    let mesh = BodyMesh::new(&ctx, &m.faces, m.part_labels.as_deref(), m.num_verts).unwrap();
    let renderer = BodyRenderer::new(&ctx, w, h, 4).unwrap();
    let boxed = ShadowBox::around(&verts);
    let lit = renderer
        .render_in(&ctx, Some(&scene), &mesh, &posed, 0, &cam, 0, None)
        .unwrap();
    let dark = renderer
        .render_in(&ctx, Some(&scene), &mesh, &posed, 0, &cam, 0, boxed)
        .unwrap();
    let again = renderer
        .render_in(&ctx, Some(&scene), &mesh, &posed, 0, &cam, 0, boxed)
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
    assert_eq!(ctx.validation_errors(), 0);
}
