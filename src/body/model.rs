//! A body model in the SMPL / SMPL-X `.npz` layout.
//!
//! The arrays are kept exactly as the files store them (in f64, C order) so that a
//! licensed SMPL-X file and odah's built-in body follow one code path.

use crate::formats::npy::{self, Array, DType, EntryInfo, Npz};
use crate::{Error, Result};
use std::path::Path;

/// Part labels of the built-in body, used to colour outfits and for segmentation
/// masks. Stored per vertex in the optional `part_labels` array as the index here.
pub const PART_NAMES: [&str; 7] = ["head", "torso", "arms", "hands", "legs", "feet", "skates"];

/// Arrays of a linear-blend-skinned body model, in the SMPL-X npz layout.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyModel {
    /// Number of vertices V.
    pub num_verts: usize,
    /// Number of joints J.
    pub num_joints: usize,
    /// Number of shape directions S.
    pub num_betas: usize,
    /// Rest-pose template `[V,3]`, metres, Y up.
    pub v_template: Vec<f64>,
    /// Triangles `[T,3]`, counter-clockwise seen from outside.
    pub faces: Vec<u32>,
    /// Shape blend directions `[V,3,S]`.
    pub shapedirs: Vec<f64>,
    /// Pose-corrective directions `[V,3,P]` with P = 9(J−1), as files store them.
    pub posedirs: Option<Vec<f64>>,
    /// Joint regressor `[J,V]`, dense.
    pub j_regressor: Vec<f64>,
    /// Skinning weights `[V,J]`.
    pub weights: Vec<f64>,
    /// Parent of each joint; `None` for the root (joint 0).
    pub parents: Vec<Option<usize>>,
    /// Optional per-vertex index into [`PART_NAMES`].
    pub part_labels: Option<Vec<u8>>,
    /// The joints' names, when the file carries them (`joint_names`, text).
    pub joint_names: Option<Vec<String>>,
    /// Texture coordinates per face corner (`vt`, `ft`), when the file
    /// carries them: the renderer then paints the body from a texture image.
    pub uv: Option<UvMap>,
}

/// A texture's coordinates on the mesh, as SMPL-X files and OBJ store them:
/// a table of coordinates and, per triangle, which of them each corner
/// takes. Corners of one vertex may take different coordinates (a seam of
/// the texture's layout), which a coordinate per vertex could not express.
#[derive(Debug, Clone, PartialEq)]
pub struct UvMap {
    /// Coordinates `[T,2]` (`vt`): u to the right, v up from the image's
    /// bottom row (OpenGL's and OBJ's convention); 0–1 spans the image.
    pub coords: Vec<f64>,
    /// Per triangle of `faces`, the coordinate of each corner `[F,3]` (`ft`).
    pub faces: Vec<u32>,
}

/// The arrays a body model is made of; every other entry of a file is
/// listed, never parsed.
pub const MODEL_ARRAYS: [&str; 11] = [
    "v_template",
    "f",
    "J_regressor",
    "weights",
    "shapedirs",
    "kintree_table",
    "posedirs",
    "part_labels",
    "joint_names",
    "vt",
    "ft",
];

/// One entry of a body model file and whether the model reads it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileEntry {
    /// The entry and its header.
    pub info: EntryInfo,
    /// Whether [`BodyModel::load_npz`] reads it.
    pub used: bool,
}

fn expect_shape(path: &Path, name: &str, a: &Array, want: &[Option<usize>], desc: &str) -> Result<()> {
    let ok = a.shape.len() == want.len() && a.shape.iter().zip(want).all(|(&d, w)| w.is_none_or(|w| w == d));
    if ok {
        Ok(())
    } else {
        Err(Error::format(
            path,
            format!("array '{name}' has shape {:?}, expected {desc}", a.shape),
        ))
    }
}

/// The texture layout of a file: `vt` and `ft` together or neither, every
/// coordinate finite, every corner's index in the table.
fn read_uv(path: &Path, vt: Option<Array>, ft: Option<Array>, faces: usize) -> Result<Option<UvMap>> {
    let (vt, ft) = match (vt, ft) {
        (None, None) => return Ok(None),
        (Some(vt), Some(ft)) => (vt, ft),
        (Some(_), None) => {
            return Err(Error::format(
                path,
                "array 'vt' (texture coordinates) is there but 'ft' (their index per face corner) \
                 is missing; store both, or neither for the procedural paint",
            ))
        }
        (None, Some(_)) => {
            return Err(Error::format(
                path,
                "array 'ft' (texture coordinates per face corner) is there but 'vt' (the coordinates) \
                 is missing; store both, or neither for the procedural paint",
            ))
        }
    };
    expect_shape(path, "vt", &vt, &[None, Some(2)], "[T,2]")?;
    expect_shape(
        path,
        "ft",
        &ft,
        &[Some(faces), Some(3)],
        &format!("[{faces},3] (one row per face of 'f')"),
    )?;
    if let Some(i) = vt.data.iter().position(|x| !x.is_finite()) {
        return Err(Error::format(
            path,
            format!(
                "vt[{}][{}] = {} is not a finite texture coordinate",
                i / 2,
                i % 2,
                vt.data[i]
            ),
        ));
    }
    let t = vt.shape[0];
    for (i, &x) in ft.data.iter().enumerate() {
        if x < 0.0 || x >= t as f64 || x.fract() != 0.0 {
            return Err(Error::format(
                path,
                format!("ft[{}][{}] = {x} is not an index into vt (0..{t})", i / 3, i % 3),
            ));
        }
    }
    Ok(Some(UvMap {
        coords: vt.data,
        faces: ft.data.iter().map(|&x| x as u32).collect(),
    }))
}

impl BodyModel {
    /// Loads an SMPL / SMPL-X style `.npz`. Only the arrays of
    /// [`MODEL_ARRAYS`] are read, so extra entries (hand PCA, landmarks,
    /// name tables, pickled metadata) never stop a load; the ones read are
    /// checked against each other.
    pub fn load_npz(path: &Path) -> Result<BodyModel> {
        Self::read_npz(&mut Npz::open(path)?, path)
    }

    /// [`BodyModel::load_npz`] that also lists every entry of the file with
    /// its header, and whether the model uses it (for `odah body info`).
    pub fn load_npz_listing(path: &Path) -> Result<(BodyModel, Vec<FileEntry>)> {
        let mut npz = Npz::open(path)?;
        let model = Self::read_npz(&mut npz, path)?;
        let listing = npz
            .entries()?
            .into_iter()
            .map(|info| FileEntry {
                used: MODEL_ARRAYS.contains(&info.name.as_str())
                    && (info.name != "joint_names" || model.joint_names.is_some()),
                info,
            })
            .collect();
        Ok((model, listing))
    }

    /// The model's arrays out of an open archive; `path` names it in errors.
    fn read_npz<R: std::io::Read + std::io::Seek>(npz: &mut Npz<R>, path: &Path) -> Result<BodyModel> {
        // A needed array stored as a pickle (SMPL's sparse J_regressor saved
        // through numpy) needs converting, not just another dtype.
        let mut take = |name: &str| -> Result<Option<Array>> {
            npz.array(name).map_err(|e| match npz.header(name) {
                Ok(Some(h)) if h.descr.ends_with('O') => Error::format(
                    path,
                    format!(
                        "array '{name}' is a pickled object ({}), not numbers; convert the file with \
                         tools/smpl_to_npz.py (it writes dense float arrays)",
                        h.descr
                    ),
                ),
                _ => e,
            })
        };
        let missing = |n: &str| Error::format(path, format!("array '{n}' is missing (required by the SMPL-X layout)"));
        let vt = take("v_template")?.ok_or_else(|| missing("v_template"))?;
        expect_shape(path, "v_template", &vt, &[None, Some(3)], "[V,3]")?;
        let v = vt.shape[0];
        let f = take("f")?.ok_or_else(|| missing("f"))?;
        expect_shape(path, "f", &f, &[None, Some(3)], "[T,3]")?;
        let jr = take("J_regressor")?.ok_or_else(|| missing("J_regressor"))?;
        expect_shape(path, "J_regressor", &jr, &[None, Some(v)], &format!("[J,{v}] (dense)"))?;
        let j = jr.shape[0];
        let w = take("weights")?.ok_or_else(|| missing("weights"))?;
        expect_shape(path, "weights", &w, &[Some(v), Some(j)], &format!("[{v},{j}]"))?;
        let sd = take("shapedirs")?.ok_or_else(|| missing("shapedirs"))?;
        expect_shape(path, "shapedirs", &sd, &[Some(v), Some(3), None], &format!("[{v},3,S]"))?;
        let s = sd.shape[2];
        let kt = take("kintree_table")?.ok_or_else(|| missing("kintree_table"))?;
        expect_shape(path, "kintree_table", &kt, &[Some(2), Some(j)], &format!("[2,{j}]"))?;
        let p = 9 * j.saturating_sub(1);
        let posedirs = match take("posedirs")? {
            None => None,
            Some(pd) => {
                expect_shape(
                    path,
                    "posedirs",
                    &pd,
                    &[Some(v), Some(3), Some(p)],
                    &format!("[{v},3,{p}]"),
                )?;
                Some(pd.data)
            }
        };
        let part_labels = match take("part_labels")? {
            None => None,
            Some(pl) => {
                expect_shape(path, "part_labels", &pl, &[Some(v)], &format!("[{v}]"))?;
                let mut out = Vec::with_capacity(v);
                for (i, &x) in pl.data.iter().enumerate() {
                    if x < 0.0 || x as usize >= PART_NAMES.len() || x.fract() != 0.0 {
                        return Err(Error::format(
                            path,
                            format!("part_labels[{i}] = {x}, expected an integer in 0..{}", PART_NAMES.len()),
                        ));
                    }
                    out.push(x as u8);
                }
                Some(out)
            }
        };
        let uv = read_uv(path, take("vt")?, take("ft")?, f.shape[0])?;
        // Names are optional and only ever text: an entry numpy pickled (a
        // list of mixed objects), or one that is no array, is left alone
        // like any other extra.
        let joint_names = match npz.header("joint_names") {
            Ok(Some(h)) if !h.descr.ends_with('O') => {
                let (shape, names) = npz.strings("joint_names")?.unwrap_or_default();
                if shape != [j] {
                    return Err(Error::format(
                        path,
                        format!("array 'joint_names' has shape {shape:?}, expected [{j}] (one name per joint)"),
                    ));
                }
                Some(names)
            }
            _ => None,
        };
        let joint = |i: usize| match &joint_names {
            Some(n) => format!("joint {i} ({})", n[i]),
            None => format!("joint {i}"),
        };
        let nv = v as f64;
        for (i, &x) in f.data.iter().enumerate() {
            if x < 0.0 || x >= nv || x.fract() != 0.0 {
                return Err(Error::format(
                    path,
                    format!("f[{}][{}] = {x} is not a vertex index in 0..{v}", i / 3, i % 3),
                ));
            }
        }
        // kintree_table row 0 holds parents; the root's is -1 or u32::MAX (4294967295).
        let mut parents = Vec::with_capacity(j);
        for (i, &pv) in kt.data[..j].iter().enumerate() {
            if i == 0 {
                parents.push(None);
                continue;
            }
            if pv < 0.0 || pv as usize >= i || pv.fract() != 0.0 {
                return Err(Error::format(
                    path,
                    format!(
                        "kintree_table[0][{i}] = {pv}: the parent of {} must be a joint before it (0..{i})",
                        joint(i)
                    ),
                ));
            }
            parents.push(Some(pv as usize));
        }
        for (name, data) in [
            ("v_template", &vt.data),
            ("shapedirs", &sd.data),
            ("weights", &w.data),
            ("J_regressor", &jr.data),
        ] {
            if let Some(i) = data.iter().position(|x| !x.is_finite()) {
                return Err(Error::format(
                    path,
                    format!("array '{name}' holds a non-finite value at flat index {i}"),
                ));
            }
        }
        Ok(BodyModel {
            num_verts: v,
            num_joints: j,
            num_betas: s,
            v_template: vt.data,
            faces: f.data.iter().map(|&x| x as u32).collect(),
            shapedirs: sd.data,
            posedirs,
            j_regressor: jr.data,
            weights: w.data,
            parents,
            part_labels,
            joint_names,
            uv,
        })
    }

    /// `kintree_table` `[2,J]` as real files store it: parents (the root's
    /// as 4294967295), then each joint's own index.
    fn kintree_table(&self, dtype: DType) -> Array {
        let j = self.num_joints;
        let mut kt = Vec::with_capacity(2 * j);
        kt.extend(self.parents.iter().map(|p| p.map_or(u32::MAX as f64, |p| p as f64)));
        kt.extend((0..j).map(|i| i as f64));
        Array::new(vec![2, j], kt, dtype)
    }

    /// The arrays both file layouts share, as they store them.
    fn template_faces_regressor_weights(&self) -> [Array; 4] {
        let (v, j) = (self.num_verts, self.num_joints);
        [
            Array::new(vec![v, 3], self.v_template.clone(), DType::F64),
            Array::new(
                vec![self.faces.len() / 3, 3],
                self.faces.iter().map(|&x| x as f64).collect(),
                DType::U32,
            ),
            Array::new(vec![j, v], self.j_regressor.clone(), DType::F64),
            Array::new(vec![v, j], self.weights.clone(), DType::F64),
        ]
    }

    /// Writes the model as an SMPL-X style `.npz` (float64 arrays, `f` as uint32,
    /// root parent stored as 4294967295 like real files), making its folder.
    pub fn save_npz(&self, path: &Path) -> Result<()> {
        crate::formats::ensure_parent(path)?;
        let (v, j, s) = (self.num_verts, self.num_joints, self.num_betas);
        let [vt, f, jr, w] = self.template_faces_regressor_weights();
        let sd = Array::new(vec![v, 3, s], self.shapedirs.clone(), DType::F64);
        let kta = self.kintree_table(DType::U32);
        let pd = self
            .posedirs
            .as_ref()
            .map(|p| Array::new(vec![v, 3, 9 * (j - 1)], p.clone(), DType::F64));
        let pl = self
            .part_labels
            .as_ref()
            .map(|l| Array::new(vec![v], l.iter().map(|&x| x as f64).collect(), DType::U8));
        let mut list: Vec<(&str, &Array)> = vec![
            ("v_template", &vt),
            ("f", &f),
            ("shapedirs", &sd),
            ("J_regressor", &jr),
            ("weights", &w),
            ("kintree_table", &kta),
        ];
        if let Some(pd) = &pd {
            list.push(("posedirs", pd));
        }
        if let Some(pl) = &pl {
            list.push(("part_labels", pl));
        }
        let uv = self.uv.as_ref().map(|uv| {
            [
                Array::new(vec![uv.coords.len() / 2, 2], uv.coords.clone(), DType::F64),
                Array::new(
                    vec![uv.faces.len() / 3, 3],
                    uv.faces.iter().map(|&x| x as f64).collect(),
                    DType::U32,
                ),
            ]
        });
        if let Some([vt, ft]) = &uv {
            list.push(("vt", vt));
            list.push(("ft", ft));
        }
        npy::write_npz_with_text(
            path,
            &list,
            self.joint_names.as_ref().map(|n| ("joint_names", n.as_slice())),
        )
    }

    /// Writes the rest mesh as Wavefront OBJ (metres, Y up), with its
    /// texture coordinates per face corner when it has them, so a texture
    /// for it can be painted in Blender or any tool that opens OBJ.
    pub fn save_obj(&self, path: &Path) -> Result<()> {
        use std::io::Write;
        crate::formats::ensure_parent(path)?;
        crate::formats::atomic_write(path, |w| {
            writeln!(
                w,
                "# odah body: {} vertices, {} faces",
                self.num_verts,
                self.faces.len() / 3
            )?;
            for p in self.v_template.chunks_exact(3) {
                writeln!(w, "v {} {} {}", p[0], p[1], p[2])?;
            }
            match &self.uv {
                Some(uv) => {
                    for t in uv.coords.chunks_exact(2) {
                        writeln!(w, "vt {} {}", t[0], t[1])?;
                    }
                    for (f, t) in self.faces.chunks_exact(3).zip(uv.faces.chunks_exact(3)) {
                        writeln!(
                            w,
                            "f {}/{} {}/{} {}/{}",
                            f[0] + 1,
                            t[0] + 1,
                            f[1] + 1,
                            t[1] + 1,
                            f[2] + 1,
                            t[2] + 1
                        )?;
                    }
                }
                None => {
                    for f in self.faces.chunks_exact(3) {
                        writeln!(w, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1)?;
                    }
                }
            }
            Ok(())
        })
    }

    /// Writes the model as SMPL's own pickle (`<folder>/smpl/SMPL_NEUTRAL.pkl`),
    /// the only file `smplx.SMPL` and `smplx.create(folder, model_type="smpl")`
    /// read; returns the file's path. smplx keeps at most 10 betas unless
    /// `shapedirs` has its full 300 columns, so they are padded with zeros;
    /// it always applies pose correctives, so a model without them gets zero
    /// `posedirs`, which change nothing. smplx's SMPL also picks 21 landmark
    /// joints by SMPL vertex index (up to 6787), so fewer than SMPL's 6890
    /// vertices cannot load.
    pub fn save_smpl_pickle(&self, folder: &Path) -> Result<std::path::PathBuf> {
        const SHAPE_SPACE: usize = 300;
        const SMPL_VERTS: usize = 6890;
        let (v, j, s) = (self.num_verts, self.num_joints, self.num_betas);
        let refuse = |what: String| Err(Error::Invalid(format!("cannot write an SMPL pickle: {what}")));
        if j != 24 {
            return refuse(format!("smplx's SMPL has 24 joints, this model {j}"));
        }
        if v < SMPL_VERTS {
            return refuse(format!(
                "the model has {v} vertices; smplx's SMPL reads landmark joints at SMPL vertex indices \
                 up to 6787, so at least {SMPL_VERTS} are needed (odah body export --verts 7000 or more)"
            ));
        }
        if s > SHAPE_SPACE {
            return refuse(format!("{s} shape directions; smplx reads at most {SHAPE_SPACE}"));
        }
        let mut sd = vec![0.0; v * 3 * SHAPE_SPACE];
        for (row, src) in sd.chunks_mut(SHAPE_SPACE).zip(self.shapedirs.chunks(s.max(1))) {
            row[..s].copy_from_slice(&src[..s]);
        }
        let p = 9 * (j - 1);
        let pd = self.posedirs.clone().unwrap_or_else(|| vec![0.0; v * 3 * p]);
        let [vt, f, jr, w] = self.template_faces_regressor_weights();
        let arrays = [
            ("v_template", vt),
            ("f", f),
            ("shapedirs", Array::new(vec![v, 3, SHAPE_SPACE], sd, DType::F64)),
            ("posedirs", Array::new(vec![v, 3, p], pd, DType::F64)),
            ("J_regressor", jr),
            ("weights", w),
            ("kintree_table", self.kintree_table(DType::I64)),
        ];
        let refs: Vec<(&str, &Array)> = arrays.iter().map(|(n, a)| (*n, a)).collect();
        let path = folder.join("smpl").join("SMPL_NEUTRAL.pkl");
        crate::formats::ensure_parent(&path)?;
        crate::formats::pickle::write_pickle_dict(&path, &refs)?;
        Ok(path)
    }

    /// What the model holds, a line each, for `odah body info`.
    pub fn describe(&self) -> String {
        let names = match &self.joint_names {
            Some(n) if n.len() > 8 => format!("{}, … {}", n[..6].join(", "), n[n.len() - 1]),
            Some(n) => n.join(", "),
            None => "none in the file (SMPL's order is assumed for 24, 22 + 3 + 30 for 55)".into(),
        };
        format!(
            "vertices {}\nfaces {}\njoints {} ({names})\nshape directions {}\npose correctives {}\n\
             influences per vertex at most {}\npart labels {}\ntexture coordinates {}",
            self.num_verts,
            self.faces.len() / 3,
            self.num_joints,
            self.num_betas,
            match &self.posedirs {
                Some(_) => format!(
                    "{} (posedirs [{},3,{}])",
                    9 * (self.num_joints - 1),
                    self.num_verts,
                    9 * (self.num_joints - 1)
                ),
                None => "none".into(),
            },
            self.max_influences(),
            match &self.part_labels {
                Some(_) => PART_NAMES.join(", "),
                None => "none".into(),
            },
            match &self.uv {
                Some(uv) => format!(
                    "{} (vt), per face corner (ft): --texture IMAGE paints the body",
                    uv.coords.len() / 2
                ),
                None => "none (the procedural paint)".into(),
            }
        )
    }

    /// The largest number of non-zero skin influences of any vertex: the K for
    /// which top-K skinning is exact.
    pub fn max_influences(&self) -> usize {
        self.weights
            .chunks(self.num_joints)
            .map(|row| row.iter().filter(|&&w| w != 0.0).count())
            .max()
            .unwrap_or(0)
    }
}
