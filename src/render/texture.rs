//! A body's own texture image: the colours a user's body brings with its
//! texture coordinates (`vt`, `ft` in the model file), read once and
//! reduced to a mip chain so that a skater a few hundred pixels tall samples
//! a texture thousands of texels wide without aliasing.
//!
//! The image is sRGB (PNG or JPEG, as SMPL-X texture packs ship them); the
//! chain is averaged in linear light, 2×2 texels to one, on the CPU, so the
//! same file gives the same texels on every device.

use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// The largest side accepted: every Vulkan device samples 4096², most
/// 16384²; beyond that a body texture only costs memory.
pub const MAX_SIDE: u32 = 16384;

/// A texture image and its mip chain, RGBA8 sRGB, rows top to bottom.
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    /// Where it was read from.
    pub file: PathBuf,
    /// SHA-256 of the file's bytes, recorded in the labels so that a
    /// dataset names exactly the texture it was painted with.
    pub sha256: String,
    /// Levels from the full image down to 1×1: (width, height, RGBA8).
    pub levels: Vec<(u32, u32, Vec<u8>)>,
}

impl Texture {
    /// Reads a PNG or JPEG and builds its mip chain.
    pub fn load(path: &Path) -> Result<Texture> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let img = image::load_from_memory(&bytes).map_err(|e| {
            Error::format(
                path,
                format!("not a texture image odah reads ({e}); expected an 8-bit sRGB PNG or JPEG"),
            )
        })?;
        let (w, h) = (img.width(), img.height());
        check_size(w, h).map_err(|m| Error::format(path, m))?;
        Ok(Texture {
            file: path.to_path_buf(),
            sha256: hex_sha256(&bytes),
            levels: mip_chain(w, h, img.to_rgba8().into_raw()),
        })
    }

    /// A texture from RGBA8 sRGB texels (tests and tools make their own).
    pub fn from_rgba(width: u32, height: u32, rgba: Vec<u8>) -> Result<Texture> {
        check_size(width, height).map_err(Error::Invalid)?;
        if rgba.len() != (width * height * 4) as usize {
            return Err(Error::Invalid(format!(
                "{} bytes are not a {width}×{height} RGBA8 texture",
                rgba.len()
            )));
        }
        Ok(Texture {
            file: PathBuf::new(),
            sha256: hex_sha256(&rgba),
            levels: mip_chain(width, height, rgba),
        })
    }

    /// Width and height of the full image.
    pub fn size(&self) -> (u32, u32) {
        (self.levels[0].0, self.levels[0].1)
    }

    /// What the labels record of it.
    pub fn to_json(&self) -> serde_json::Value {
        let (w, h) = self.size();
        serde_json::json!({
            "file": self.file.file_name().map(|n| n.to_string_lossy().into_owned()),
            "sha256": self.sha256,
            "width": w,
            "height": h,
        })
    }
}

fn check_size(w: u32, h: u32) -> std::result::Result<(), String> {
    if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
        return Err(format!(
            "the texture is {w}×{h}; expected sides of 1 to {MAX_SIDE} texels"
        ));
    }
    Ok(())
}

fn hex_sha256(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// An 8-bit sRGB value as linear light.
pub fn srgb_to_linear(c: u8) -> f64 {
    srgb_fraction_to_linear(c as f64 / 255.0)
}

/// An sRGB value in [0, 1] (not only a level's) as linear light.
pub fn srgb_fraction_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear light as sRGB on the 8-bit scale (0–255, not rounded).
pub fn linear_to_srgb(l: f64) -> f64 {
    let l = l.clamp(0.0, 1.0);
    let c = if l <= 0.003_130_8 {
        12.92 * l
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    };
    255.0 * c
}

fn to_srgb(l: f32) -> u8 {
    linear_to_srgb(l as f64).round() as u8
}

/// Every level from `rgba` (w×h) down to 1×1: each texel the mean, in linear
/// light, of the 2×2 (at an odd edge 1×2, 2×1 or 1×1) texels above it;
/// alpha is averaged as it is.
fn mip_chain(w: u32, h: u32, rgba: Vec<u8>) -> Vec<(u32, u32, Vec<u8>)> {
    let lut: Vec<f32> = (0..=255u8).map(|c| srgb_to_linear(c) as f32).collect();
    let mut levels = vec![(w, h, rgba)];
    loop {
        let (pw, ph, prev) = levels.last().expect("level 0 is there");
        let (pw, ph) = (*pw, *ph);
        if pw == 1 && ph == 1 {
            return levels;
        }
        let (nw, nh) = ((pw / 2).max(1), (ph / 2).max(1));
        let mut next = vec![0u8; (nw * nh * 4) as usize];
        for y in 0..nh {
            let ys: Vec<u32> = (2 * y..(2 * y + 2).min(ph)).collect();
            for x in 0..nw {
                let xs: Vec<u32> = (2 * x..(2 * x + 2).min(pw)).collect();
                let n = (xs.len() * ys.len()) as f32;
                let mut sum = [0f32; 4];
                for &yy in &ys {
                    for &xx in &xs {
                        let p = ((yy * pw + xx) * 4) as usize;
                        for c in 0..3 {
                            sum[c] += lut[prev[p + c] as usize];
                        }
                        sum[3] += prev[p + 3] as f32;
                    }
                }
                let q = ((y * nw + x) * 4) as usize;
                for c in 0..3 {
                    next[q + c] = to_srgb(sum[c] / n);
                }
                next[q + 3] = (sum[3] / n).round() as u8;
            }
        }
        levels.push((nw, nh, next));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chain_halves_to_one_texel_and_averages_in_linear_light() {
        // 5×3: odd sides take the texels there are.
        let mut rgba = Vec::new();
        for i in 0..15u8 {
            rgba.extend([if i % 2 == 0 { 255 } else { 0 }, 128, 7 * i, 255]);
        }
        let t = Texture::from_rgba(5, 3, rgba.clone()).unwrap();
        let sizes: Vec<(u32, u32)> = t.levels.iter().map(|l| (l.0, l.1)).collect();
        assert_eq!(sizes, [(5, 3), (2, 1), (1, 1)]);
        assert_eq!(t.levels[0].2, rgba);
        // Texel (0, 0) of level 1: texels (0,0) (1,0) (0,1) (1,1) of level 0:
        // red 255, 0, 0, 255 → linear mean 0.5 → sRGB 188, not 128.
        assert_eq!(t.levels[1].2[0], 188);
        assert_eq!(t.levels[1].2[1], 128, "a flat channel stays");
        assert_eq!(t.levels[1].2[3], 255);
        // Round trip of every byte through linear light.
        for c in 0..=255u8 {
            assert_eq!(to_srgb(srgb_to_linear(c) as f32), c);
        }
    }

    #[test]
    fn bad_files_are_named() {
        let dir = std::env::temp_dir().join(format!("odah-texture-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("skin.png");
        std::fs::write(&p, b"not a png").unwrap();
        let e = Texture::load(&p).unwrap_err().to_string();
        assert!(e.contains("skin.png") && e.contains("PNG or JPEG"), "{e}");
        let e = Texture::load(&dir.join("none.png")).unwrap_err().to_string();
        assert!(e.contains("none.png"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
