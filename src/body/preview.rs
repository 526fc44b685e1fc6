//! A small CPU z-buffer rasteriser for looking at a body without the GPU path:
//! README pictures, quick checks of generated or loaded models, tests.

use super::BodyModel;
use glam::{DMat3, DVec3};
use image::{Rgb, RgbImage};

/// Where the preview camera looks from. Orthographic, so proportions can be
/// judged directly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreviewView {
    /// Camera azimuth in degrees about +Y: 0 looks at the front (camera on +Z),
    /// 90 at the subject's left side (camera on +X).
    pub yaw_deg: f64,
    /// Camera elevation in degrees (positive looks down on the subject).
    pub pitch_deg: f64,
    /// Image scale; `None` fits the subject into the frame. Give a value to
    /// keep several views at one scale.
    pub pixels_per_metre: Option<f64>,
}

impl PreviewView {
    /// Facing the subject.
    pub const FRONT: PreviewView = PreviewView {
        yaw_deg: 0.0,
        pitch_deg: 0.0,
        pixels_per_metre: None,
    };
    /// From the subject's left.
    pub const SIDE: PreviewView = PreviewView {
        yaw_deg: 90.0,
        pitch_deg: 0.0,
        pixels_per_metre: None,
    };
    /// From front-left and a little above, the most telling single view.
    pub const THREE_QUARTER: PreviewView = PreviewView {
        yaw_deg: 40.0,
        pitch_deg: 12.0,
        pixels_per_metre: None,
    };

    fn rotation(&self) -> DMat3 {
        DMat3::from_rotation_x(self.pitch_deg.to_radians()) * DMat3::from_rotation_y(-self.yaw_deg.to_radians())
    }

    /// The scale at which `vertices` fit a `width` × `height` frame in this view,
    /// for choosing one common scale over several views.
    pub fn fit_scale(&self, vertices: &[f64], width: u32, height: u32) -> f64 {
        let (lo, hi) = bounds(vertices, self.rotation());
        let ext = hi - lo;
        (0.92 * width as f64 / ext.x.max(1e-6)).min(0.92 * height as f64 / ext.y.max(1e-6))
    }
}

/// Colour of each part in [`super::model::PART_NAMES`] order: skin, three shades
/// of suit blue, skin-coloured hands, dark feet and near-black skates, so parts
/// can be told apart in pictures.
const PART_COLOURS: [[f64; 3]; 7] = [
    [0.88, 0.70, 0.58],
    [0.13, 0.33, 0.78],
    [0.20, 0.42, 0.86],
    [0.86, 0.68, 0.56],
    [0.10, 0.28, 0.70],
    [0.35, 0.35, 0.35],
    [0.16, 0.16, 0.18],
];

fn bounds(vertices: &[f64], r: DMat3) -> (DVec3, DVec3) {
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    for p in vertices.chunks_exact(3) {
        let q = r * DVec3::new(p[0], p[1], p[2]);
        lo = lo.min(q);
        hi = hi.max(q);
    }
    (lo, hi)
}

/// Renders `vertices` (`[V,3]`, e.g. `model.v_template` or a posed copy) with
/// the model's triangles: Lambert shading on smooth vertex normals (face
/// normals across sharp creases, e.g. the blade), coloured by part label.
pub fn render_preview(model: &BodyModel, vertices: &[f64], width: u32, height: u32, view: PreviewView) -> RgbImage {
    let r = view.rotation();
    let nv = vertices.len() / 3;
    let pv: Vec<DVec3> = vertices
        .chunks_exact(3)
        .map(|p| r * DVec3::new(p[0], p[1], p[2]))
        .collect();
    let (lo, hi) = bounds(vertices, r);
    let scale = view
        .pixels_per_metre
        .unwrap_or_else(|| view.fit_scale(vertices, width, height));
    let centre = (lo + hi) * 0.5;
    let to_screen = |p: DVec3| {
        DVec3::new(
            width as f64 * 0.5 + (p.x - centre.x) * scale,
            height as f64 * 0.5 - (p.y - centre.y) * scale,
            p.z,
        )
    };
    let tris: Vec<[usize; 3]> = model
        .faces
        .chunks_exact(3)
        .map(|t| [t[0] as usize, t[1] as usize, t[2] as usize])
        .collect();
    let mut vn = vec![DVec3::ZERO; nv];
    let fnorm: Vec<DVec3> = tris
        .iter()
        .map(|t| {
            let n = (pv[t[1]] - pv[t[0]]).cross(pv[t[2]] - pv[t[0]]);
            for &i in t {
                vn[i] += n;
            }
            n.normalize_or_zero()
        })
        .collect();
    for n in &mut vn {
        *n = n.normalize_or_zero();
    }
    let light = DVec3::new(-0.45, 0.55, 0.75).normalize();
    let mut img = RgbImage::new(width, height);
    for (y, row) in img.rows_mut().enumerate() {
        let g = 0.93 - 0.12 * y as f64 / height as f64;
        for px in row {
            *px = Rgb([(g * 255.0) as u8, (g * 255.0) as u8, ((g + 0.02) * 255.0) as u8]);
        }
    }
    let mut zbuf = vec![f64::NEG_INFINITY; (width * height) as usize];
    for (t, fnrm) in tris.iter().zip(&fnorm) {
        if fnrm.z <= 0.0 {
            continue;
        }
        let s = [to_screen(pv[t[0]]), to_screen(pv[t[1]]), to_screen(pv[t[2]])];
        let ns: Vec<DVec3> = t
            .iter()
            .map(|&i| if vn[i].dot(*fnrm) < 0.7 { *fnrm } else { vn[i] })
            .collect();
        let part = model
            .part_labels
            .as_ref()
            .map_or(1, |l| l[t[0]] as usize)
            .min(PART_COLOURS.len() - 1);
        let base = PART_COLOURS[part];
        let x0 = s.iter().map(|p| p.x).fold(f64::INFINITY, f64::min).floor().max(0.0) as i64;
        let x1 = s
            .iter()
            .map(|p| p.x)
            .fold(f64::NEG_INFINITY, f64::max)
            .ceil()
            .min(width as f64 - 1.0) as i64;
        let y0 = s.iter().map(|p| p.y).fold(f64::INFINITY, f64::min).floor().max(0.0) as i64;
        let y1 = s
            .iter()
            .map(|p| p.y)
            .fold(f64::NEG_INFINITY, f64::max)
            .ceil()
            .min(height as f64 - 1.0) as i64;
        let area = (s[1].x - s[0].x) * (s[2].y - s[0].y) - (s[2].x - s[0].x) * (s[1].y - s[0].y);
        if area.abs() < 1e-12 {
            continue;
        }
        for py in y0..=y1 {
            for px in x0..=x1 {
                let (fx, fy) = (px as f64 + 0.5, py as f64 + 0.5);
                let e = |a: DVec3, b: DVec3| (b.x - a.x) * (fy - a.y) - (fx - a.x) * (b.y - a.y);
                let w0 = e(s[1], s[2]) / area;
                let w1 = e(s[2], s[0]) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let z = w0 * s[0].z + w1 * s[1].z + w2 * s[2].z;
                let zi = (py as u32 * width + px as u32) as usize;
                if z <= zbuf[zi] {
                    continue;
                }
                zbuf[zi] = z;
                let n = (ns[0] * w0 + ns[1] * w1 + ns[2] * w2).normalize_or_zero();
                let diffuse = n.dot(light).max(0.0);
                let rim = (1.0 - n.z.max(0.0)).powi(3) * 0.15;
                let spec = n.dot((light + DVec3::Z).normalize()).max(0.0).powi(40) * 0.25;
                let k = 0.28 + 0.72 * diffuse;
                let c = |ch: usize| (((base[ch] * k + rim + spec).min(1.0)) * 255.0) as u8;
                img.put_pixel(px as u32, py as u32, Rgb([c(0), c(1), c(2)]));
            }
        }
    }
    img
}
