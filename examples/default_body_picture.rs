//! Renders the built-in body for the README: `docs/img/default_body.png` (rest
//! pose, front / side / three-quarter) and `docs/img/default_body_posed.png` (a
//! long-track skating crouch, posed with a minimal linear-blend skinning).
//!
//! Run with `cargo run --release --example default_body_picture [OUT_DIR]`.

use glam::{DMat3, DVec3};
use image::{imageops, RgbImage};
use odah::body::preview::{render_preview, PreviewView};
use odah::body::{default_body, BodyModel, DefaultBodyOptions};
use std::time::Instant;

/// Joints regressed from vertices (`J_regressor @ v`).
fn joints(m: &BodyModel, v: &[f64]) -> Vec<DVec3> {
    (0..m.num_joints)
        .map(|j| {
            let row = &m.j_regressor[j * m.num_verts..(j + 1) * m.num_verts];
            row.iter()
                .enumerate()
                .filter(|(_, &w)| w != 0.0)
                .map(|(i, &w)| DVec3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2]) * w)
                .sum()
        })
        .collect()
}

/// Linear blend skinning with one rotation (axis-angle, radians) per joint.
fn pose(m: &BodyModel, v: &[f64], rot: &[DVec3]) -> Vec<f64> {
    let j = joints(m, v);
    let mut grot = vec![DMat3::IDENTITY; m.num_joints];
    let mut gpos = vec![DVec3::ZERO; m.num_joints];
    for k in 0..m.num_joints {
        let angle = rot[k].length();
        let local = if angle > 0.0 {
            DMat3::from_axis_angle(rot[k] / angle, angle)
        } else {
            DMat3::IDENTITY
        };
        match m.parents[k] {
            None => {
                grot[k] = local;
                gpos[k] = j[k];
            }
            Some(p) => {
                grot[k] = grot[p] * local;
                gpos[k] = gpos[p] + grot[p] * (j[k] - j[p]);
            }
        }
    }
    let mut out = vec![0.0; v.len()];
    for i in 0..m.num_verts {
        let p = DVec3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2]);
        let mut q = DVec3::ZERO;
        for k in 0..m.num_joints {
            let w = m.weights[i * m.num_joints + k];
            if w != 0.0 {
                q += (grot[k] * (p - j[k]) + gpos[k]) * w;
            }
        }
        out[3 * i..3 * i + 3].copy_from_slice(&q.to_array());
    }
    out
}

fn panel(m: &BodyModel, v: &[f64], w: u32, h: u32, yaw: f64, pitch: f64, ppm: f64) -> RgbImage {
    let view = PreviewView {
        yaw_deg: yaw,
        pitch_deg: pitch,
        pixels_per_metre: Some(ppm),
    };
    render_preview(m, v, w, h, view)
}

fn main() {
    let out = std::env::args().nth(1).unwrap_or_else(|| "docs/img".into());
    std::fs::create_dir_all(&out).expect("create output folder");
    let t0 = Instant::now();
    let m = default_body(&DefaultBodyOptions::default());
    let dt = t0.elapsed();
    println!(
        "default body: {} vertices, {} faces, {} betas, max influences {}, generated in {:.3} s",
        m.num_verts,
        m.faces.len() / 3,
        m.num_betas,
        m.max_influences(),
        dt.as_secs_f64()
    );

    // Rest pose: front, side, three-quarter at one common scale.
    let v = &m.v_template;
    let (w, h) = (1200u32, 600u32);
    let widths = [480u32, 280, 440];
    let views = [(0.0, 0.0), (90.0, 0.0), (40.0, 12.0)];
    let ppm = views
        .iter()
        .zip(widths)
        .map(|(&(y, p), pw)| {
            PreviewView {
                yaw_deg: y,
                pitch_deg: p,
                pixels_per_metre: None,
            }
            .fit_scale(v, pw, h)
        })
        .fold(f64::INFINITY, f64::min);
    let mut img = RgbImage::new(w, h);
    let mut x = 0;
    for (&(y, p), pw) in views.iter().zip(widths) {
        imageops::replace(&mut img, &panel(&m, v, pw, h, y, p, ppm), x, 0);
        x += pw as i64;
    }
    img.save(format!("{out}/default_body.png")).expect("write png");

    // A long-track crouch: trunk ~65° forward, knees at ~110°, feet flat,
    // arms folded onto the back.
    let d = |deg: f64| deg.to_radians();
    let mut rot = vec![DVec3::ZERO; m.num_joints];
    rot[0] = DVec3::X * d(50.0);
    for k in [3, 6, 9] {
        rot[k] = DVec3::X * d(5.0);
    }
    rot[12] = DVec3::X * d(-20.0);
    rot[15] = DVec3::X * d(-30.0);
    for k in [1, 2] {
        rot[k] = DVec3::X * d(-90.0);
    }
    for k in [4, 5] {
        rot[k] = DVec3::X * d(70.0);
    }
    for k in [7, 8] {
        rot[k] = DVec3::X * d(-30.0);
    }
    rot[16] = DVec3::new(0.0, d(-20.0), d(-75.0));
    rot[17] = DVec3::new(0.0, d(20.0), d(75.0));
    rot[18] = DVec3::new(0.0, d(-25.0), 0.0);
    rot[19] = DVec3::new(0.0, d(25.0), 0.0);
    let posed = pose(&m, v, &rot);
    let views = [(90.0, 0.0), (35.0, 15.0)];
    let pw = 600;
    let ppm = views
        .iter()
        .map(|&(y, p)| {
            PreviewView {
                yaw_deg: y,
                pitch_deg: p,
                pixels_per_metre: None,
            }
            .fit_scale(&posed, pw, h)
        })
        .fold(f64::INFINITY, f64::min);
    let mut img = RgbImage::new(w, h);
    for (i, &(y, p)) in views.iter().enumerate() {
        imageops::replace(&mut img, &panel(&m, &posed, pw, h, y, p, ppm), i as i64 * 600, 0);
    }
    img.save(format!("{out}/default_body_posed.png")).expect("write png");
    println!("wrote {out}/default_body.png and {out}/default_body_posed.png");
}
