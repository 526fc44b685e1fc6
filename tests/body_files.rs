//! Body model files as users have them: extra entries of any dtype (text,
//! pickled objects, complex, structured, broken) never stop a load, the arrays
//! a model needs load from either byte order, Fortran order and half floats,
//! and a needed array in a dtype odah cannot read is an error naming it.

mod common;

use odah::body::{lbs, BodyModel, DefaultBodyOptions, PoseParams};
use std::io::Write;
use std::path::Path;
use std::process::Command;

/// One `.npy` stream with any descr and raw element bytes, as numpy writes it.
fn raw_npy(descr: &str, shape: &[usize], fortran: bool, body: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    odah::formats::npy::write_header_as(&mut out, descr, shape, fortran).unwrap();
    out.extend_from_slice(body);
    out
}

/// C-order `data` of `shape` rearranged into Fortran (column-major) order.
fn to_fortran(data: &[f64], shape: &[usize]) -> Vec<f64> {
    let n = data.len();
    let mut out = vec![0.0; n];
    for (c, &x) in data.iter().enumerate() {
        let (mut rem, mut f, mut stride) = (c, 0, 1);
        let mut idx = vec![0; shape.len()];
        for d in (0..shape.len()).rev() {
            idx[d] = rem % shape[d];
            rem /= shape[d];
        }
        for d in 0..shape.len() {
            f += idx[d] * stride;
            stride *= shape[d];
        }
        out[f] = x;
    }
    out
}

fn f8(data: &[f64], big: bool) -> Vec<u8> {
    data.iter()
        .flat_map(|v| if big { v.to_be_bytes() } else { v.to_le_bytes() })
        .collect()
}

/// UTF-32LE fixed-width text, as numpy's `<U{width}`.
fn unicode(words: &[String], width: usize) -> Vec<u8> {
    let mut out = Vec::new();
    for w in words {
        let mut cs: Vec<u32> = w.chars().map(|c| c as u32).collect();
        cs.resize(width, 0);
        out.extend(cs.iter().flat_map(|c| c.to_le_bytes()));
    }
    out
}

fn write_npz(path: &Path, entries: &[(&str, Vec<u8>)]) {
    let mut zip = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    for (name, bytes) in entries {
        zip.start_file(format!("{name}.npy"), opts).unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap();
}

/// The built-in body without its texture atlas: `encoded` writes the
/// arrays of SMPL's own files.
fn small_body() -> BodyModel {
    BodyModel {
        uv: None,
        ..odah::body::default_body(&DefaultBodyOptions {
            target_vertices: 2000,
            ..Default::default()
        })
    }
}

/// The model's arrays in the dtypes and orders that other tools write, plus
/// `extra` entries; `replace` swaps one required entry for another encoding.
fn encoded(m: &BodyModel, extra: &[(&str, Vec<u8>)], replace: Option<(&str, Vec<u8>)>) -> Vec<(String, Vec<u8>)> {
    let (v, j, s) = (m.num_verts, m.num_joints, m.num_betas);
    let mut kt: Vec<f64> = m.parents.iter().map(|p| p.map_or(-1.0, |p| p as f64)).collect();
    kt.extend((0..j).map(|i| i as f64));
    // kintree_table as float16 (every value is a small integer), root -1.
    let half = |x: f64| -> [u8; 2] {
        // Exact for the integers 0..2048 and -1.
        let h: u16 = if x == 0.0 {
            0
        } else {
            let (sign, a) = if x < 0.0 { (0x8000u16, -x) } else { (0, x) };
            let e = a.log2().floor() as i32;
            let frac = ((a / 2f64.powi(e) - 1.0) * 1024.0) as u16;
            sign | (((e + 15) as u16) << 10) | frac
        };
        h.to_le_bytes()
    };
    let names = m.joint_names.clone().unwrap();
    let width = names.iter().map(|n| n.len()).max().unwrap();
    let mut out: Vec<(String, Vec<u8>)> = vec![
        (
            "v_template".into(),
            raw_npy(">f8", &[v, 3], true, &f8(&to_fortran(&m.v_template, &[v, 3]), true)),
        ),
        (
            "f".into(),
            raw_npy(
                ">u4",
                &[m.faces.len() / 3, 3],
                false,
                &m.faces.iter().flat_map(|x| x.to_be_bytes()).collect::<Vec<u8>>(),
            ),
        ),
        (
            "J_regressor".into(),
            raw_npy("<f8", &[j, v], true, &f8(&to_fortran(&m.j_regressor, &[j, v]), false)),
        ),
        ("weights".into(), raw_npy("<f8", &[v, j], false, &f8(&m.weights, false))),
        (
            "shapedirs".into(),
            raw_npy(
                ">f8",
                &[v, 3, s],
                true,
                &f8(&to_fortran(&m.shapedirs, &[v, 3, s]), true),
            ),
        ),
        (
            "kintree_table".into(),
            raw_npy(
                "<f2",
                &[2, j],
                false,
                &kt.iter().flat_map(|&x| half(x)).collect::<Vec<u8>>(),
            ),
        ),
        (
            "part_labels".into(),
            raw_npy("|u1", &[v], false, m.part_labels.as_ref().unwrap()),
        ),
        (
            "joint_names".into(),
            raw_npy(&format!("<U{width}"), &[j], false, &unicode(&names, width)),
        ),
    ];
    for (n, b) in extra {
        out.push((n.to_string(), b.clone()));
    }
    if let Some((n, b)) = replace {
        out.iter_mut().find(|(k, _)| k == n).unwrap().1 = b;
    }
    out
}

/// What other tools put beside a model's arrays: SMPL+H's `bs_style` text,
/// pickled dicts (`joint2num`), complex and structured dtypes, a numeric
/// array nobody needs, and an entry that is not an array at all.
fn extras() -> Vec<(&'static str, Vec<u8>)> {
    vec![
        (
            "bs_style",
            raw_npy("<U3", &[], false, &unicode(&["lbs".to_string()], 3)),
        ),
        // np.save of a dict with allow_pickle: protocol 2 pickle bytes.
        (
            "joint2num",
            raw_npy("|O", &[], false, b"\x80\x02}q\x00X\x06\x00\x00\x00pelvisq\x01K\x00s."),
        ),
        ("cplx", raw_npy("<c16", &[2], false, &[0u8; 32])),
        ("rec", raw_npy("|V8", &[3], false, &[7u8; 24])),
        ("hands_meanl", raw_npy("<f8", &[45], false, &f8(&[0.1; 45], false))),
        ("junk", b"this entry is not an npy array".to_vec()),
    ]
}

fn save(dir: &Path, name: &str, entries: &[(String, Vec<u8>)]) -> std::path::PathBuf {
    let p = dir.join(name);
    let refs: Vec<(&str, Vec<u8>)> = entries.iter().map(|(n, b)| (n.as_str(), b.clone())).collect();
    write_npz(&p, &refs);
    p
}

fn params(m: &BodyModel) -> PoseParams {
    PoseParams {
        betas: (0..m.num_betas).map(|i| 0.3 * (i as f64 - 2.0)).collect(),
        poses: (0..3)
            .map(|f| {
                (0..m.num_joints)
                    .map(|j| [0.1 * f as f64, 0.05 * j as f64, -0.2])
                    .collect()
            })
            .collect(),
        transl: (0..3).map(|f| [f as f64, 0.0, 0.5]).collect(),
    }
}

#[test]
fn extra_entries_of_any_dtype_leave_the_model_and_its_skinning_unchanged() {
    let dir = common::Scratch::new("body-files-extra");
    let m = small_body();
    let plain_path = dir.join("plain.npz");
    m.save_npz(&plain_path).unwrap();
    let plain = BodyModel::load_npz(&plain_path).unwrap();
    assert_eq!(plain, m, "odah's own file round-trips");

    let dirty_path = save(&dir, "dirty.npz", &encoded(&m, &extras(), None));
    let (dirty, listing) = BodyModel::load_npz_listing(&dirty_path).unwrap();
    assert_eq!(
        dirty, plain,
        "big-endian, Fortran order, float16 and extras change nothing"
    );
    let p = params(&m);
    let (va, ja) = lbs::pose_batch(&plain, &p, true);
    let (vb, jb) = lbs::pose_batch(&dirty, &p, true);
    assert!(va == vb && ja == jb, "skinning differs between the two files");

    let used: Vec<&str> = listing
        .iter()
        .filter(|e| e.used)
        .map(|e| e.info.name.as_str())
        .collect();
    let ignored: Vec<&str> = listing
        .iter()
        .filter(|e| !e.used)
        .map(|e| e.info.name.as_str())
        .collect();
    assert_eq!(used.len(), 8, "{used:?}");
    assert_eq!(ignored, ["bs_style", "joint2num", "cplx", "rec", "hands_meanl", "junk"]);
    assert_eq!(dirty.joint_names.as_deref().unwrap()[1], "left_hip");
}

#[test]
fn a_needed_array_in_an_unreadable_dtype_is_an_error_naming_it() {
    let dir = common::Scratch::new("body-files-bad");
    let m = small_body();
    let (v, j) = (m.num_verts, m.num_joints);
    let want_shape = format!("[{j}]");
    let cases: Vec<(&str, Vec<u8>, Vec<&str>)> = vec![
        (
            "v_template",
            raw_npy("<c16", &[v, 3], false, &vec![0u8; v * 3 * 16]),
            vec!["'v_template'", "c16"],
        ),
        (
            "J_regressor",
            raw_npy("|O", &[], false, b"\x80\x02N."),
            vec!["'J_regressor'", "pickled", "tools/smpl_to_npz.py"],
        ),
        (
            "weights",
            raw_npy("<U4", &[v, j], false, &vec![0u8; v * j * 16]),
            vec!["'weights'", "text"],
        ),
        (
            "joint_names",
            raw_npy("<U4", &[2], false, &unicode(&["a".into(), "b".into()], 4)),
            vec!["'joint_names'", "[2]", &want_shape],
        ),
    ];
    for (name, bytes, expect) in cases {
        let p = save(&dir, &format!("bad_{name}.npz"), &encoded(&m, &[], Some((name, bytes))));
        let e = BodyModel::load_npz(&p).unwrap_err().to_string();
        for x in expect {
            assert!(e.contains(x), "{name}: error does not mention {x:?}: {e}");
        }
        assert!(
            e.contains(&p.display().to_string()),
            "{name}: error does not name the file: {e}"
        );
    }
}

#[test]
fn body_info_lists_what_is_used_and_what_is_ignored() {
    let dir = common::Scratch::new("body-files-info");
    let m = small_body();
    let p = save(&dir, "dirty.npz", &encoded(&m, &extras(), None));
    let o = Command::new(env!("CARGO_BIN_EXE_odah"))
        .args(["body", "info", p.to_str().unwrap()])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ignored = out.split("arrays ignored").nth(1).expect("no ignored section");
    for x in ["joint2num |O", "cplx <c16", "bs_style <U3", "junk (unreadable header"] {
        assert!(ignored.contains(x), "missing {x:?} in:\n{out}");
    }
    let used = out
        .split("arrays used")
        .nth(1)
        .unwrap()
        .split("arrays ignored")
        .next()
        .unwrap();
    assert!(
        used.contains("v_template >f8") && used.contains("(Fortran order)"),
        "{out}"
    );
    assert!(out.contains(&format!("vertices {}", m.num_verts)), "{out}");
    assert!(out.contains("joints 24 (pelvis, left_hip"), "{out}");
}

#[test]
fn pose_parameters_load_beside_other_entries() {
    // AMASS-style: betas, poses, trans plus a gender string and a frame rate.
    let dir = common::Scratch::new("body-files-params");
    let m = small_body();
    let p = params(&m);
    let f = p.poses.len();
    let poses: Vec<f64> = p.poses.iter().flatten().flatten().copied().collect();
    let transl: Vec<f64> = p.transl.iter().flatten().copied().collect();
    let path = dir.join("params.npz");
    write_npz(
        &path,
        &[
            (
                "gender",
                raw_npy("<U6", &[], false, &unicode(&["female".to_string()], 6)),
            ),
            ("mocap_framerate", raw_npy("<f8", &[], false, &f8(&[120.0], false))),
            ("betas", raw_npy("<f8", &[m.num_betas], false, &f8(&p.betas, false))),
            ("poses", raw_npy(">f8", &[f, m.num_joints, 3], false, &f8(&poses, true))),
            ("transl", raw_npy("<f8", &[f, 3], false, &f8(&transl, false))),
        ],
    );
    let loaded = odah::body::pose::load_params(&path, &m).unwrap();
    assert_eq!(loaded.betas, p.betas);
    assert_eq!(loaded.poses, p.poses);
    assert_eq!(loaded.transl, p.transl);
}

/// `odah body export --format smplx` writes what smplx's SMPL loader reads:
/// `<folder>/smpl/SMPL_NEUTRAL.pkl`, a plain pickled dict of numpy arrays with
/// SMPL's names, `shapedirs` padded to the 300 columns below which smplx
/// drops every beta past the tenth, zero `posedirs` in smplx's [V,3,207]
/// layout (it always applies correctives), and the model's arrays unchanged.
#[test]
fn smpl_pickle_holds_what_smplx_reads() {
    let dir = common::Scratch::new("smpl-pkl");
    let m = odah::body::default_body(&DefaultBodyOptions {
        target_vertices: 7000,
        ..Default::default()
    });
    assert!(m.num_verts >= 6890 && m.num_betas > 10 && m.posedirs.is_none());
    let path = m.save_smpl_pickle(&dir.join("models")).unwrap();
    assert_eq!(path, dir.join("models/smpl/SMPL_NEUTRAL.pkl"));
    let bytes = std::fs::read(&path).unwrap();
    let arrays = common::pickle::dict_of_arrays(&common::pickle::load(&bytes));
    let names: Vec<&str> = arrays.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "v_template",
            "f",
            "shapedirs",
            "posedirs",
            "J_regressor",
            "weights",
            "kintree_table"
        ]
    );
    let get = |n: &str| &arrays.iter().find(|(k, _)| k == n).unwrap().1;
    let (v, j, s) = (m.num_verts, m.num_joints, m.num_betas);
    for (name, shape, descr, data) in [
        ("v_template", vec![v, 3], "<f8", &m.v_template),
        ("J_regressor", vec![j, v], "<f8", &m.j_regressor),
        ("weights", vec![v, j], "<f8", &m.weights),
    ] {
        let a = get(name);
        assert_eq!(
            (&a.shape, a.descr.as_str(), a.fortran),
            (&shape, descr, false),
            "{name}"
        );
        assert_eq!(&a.data, data, "{name}");
    }
    let f = get("f");
    assert_eq!((f.shape.clone(), f.descr.as_str()), (vec![m.faces.len() / 3, 3], "<u4"));
    assert!(f.data.iter().zip(&m.faces).all(|(&a, &b)| a == b as f64));
    let sd = get("shapedirs");
    assert_eq!(sd.shape, [v, 3, 300]);
    for (row, src) in sd.data.chunks(300).zip(m.shapedirs.chunks(s)) {
        assert_eq!(&row[..s], src);
        assert!(row[s..].iter().all(|&x| x == 0.0));
    }
    let pd = get("posedirs");
    assert_eq!(pd.shape, [v, 3, 9 * (j - 1)]);
    assert!(pd.data.iter().all(|&x| x == 0.0));
    let kt = get("kintree_table");
    assert_eq!((kt.shape.clone(), kt.descr.as_str()), (vec![2, j], "<i8"));
    assert_eq!(kt.data[0], u32::MAX as f64, "root parent as SMPL's files store it");
    for (i, p) in m.parents.iter().enumerate().skip(1) {
        assert_eq!(kt.data[i], p.unwrap() as f64);
        assert_eq!(kt.data[j + i], i as f64);
    }

    // What smplx cannot load is refused before anything is written.
    let small = small_body();
    let err = small.save_smpl_pickle(&dir.join("small")).unwrap_err().to_string();
    assert!(err.contains("6890") && err.contains("--verts"), "{err}");
    assert!(!dir.join("small").exists());
}

/// A body's texture layout (`vt`, `ft`, as SMPL-X files carry it) survives
/// odah's own file, is reported by `describe`, and each way of getting it
/// wrong is an error naming the file and the array.
#[test]
fn texture_coordinates_round_trip_and_bad_ones_are_named() {
    let dir = common::Scratch::new("body-files-uv");
    let mut m = small_body();
    let nf = m.faces.len() / 3;
    // A seam: every corner its own coordinate.
    m.uv = Some(odah::body::UvMap {
        coords: (0..6 * nf).map(|i| (i % 97) as f64 / 97.0).collect(),
        faces: (0..3 * nf as u32).collect(),
    });
    let p = dir.join("uv.npz");
    m.save_npz(&p).unwrap();
    let back = BodyModel::load_npz(&p).unwrap();
    assert_eq!(back, m, "vt and ft round-trip");
    assert!(back
        .describe()
        .contains(&format!("texture coordinates {} (vt)", 3 * nf)));
    let ints = |v: &[u32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let vt = |t: usize| raw_npy("<f8", &[t, 2], false, &f8(&vec![0.5; 2 * t], false));
    let mut bad_ft: Vec<u32> = (0..3 * nf as u32).collect();
    bad_ft[4] = 3 * nf as u32;
    let mut nan_vt = vec![0.5; 6 * nf];
    nan_vt[7] = f64::NAN;
    type Entries<'a> = Vec<(&'a str, Vec<u8>)>;
    let cases: Vec<(&str, Entries, Vec<String>)> = vec![
        (
            "vt only",
            vec![("vt", vt(3 * nf))],
            vec!["'ft'".into(), "missing".into()],
        ),
        (
            "ft only",
            vec![("ft", raw_npy("<u4", &[nf, 3], false, &ints(&bad_ft)))],
            vec!["'vt'".into(), "missing".into()],
        ),
        (
            "ft out of range",
            vec![
                ("vt", vt(3 * nf)),
                ("ft", raw_npy("<u4", &[nf, 3], false, &ints(&bad_ft))),
            ],
            vec![format!("ft[1][1] = {}", 3 * nf), "not an index into vt".into()],
        ),
        (
            "ft a row short",
            vec![
                ("vt", vt(3 * nf)),
                ("ft", raw_npy("<u4", &[nf - 1, 3], false, &ints(&bad_ft[3..]))),
            ],
            vec!["'ft'".into(), format!("[{nf},3]")],
        ),
        (
            "vt not finite",
            vec![
                ("vt", raw_npy("<f8", &[3 * nf, 2], false, &f8(&nan_vt, false))),
                (
                    "ft",
                    raw_npy("<u4", &[nf, 3], false, &ints(&(0..3 * nf as u32).collect::<Vec<_>>())),
                ),
            ],
            vec!["vt[3][1]".into(), "finite".into()],
        ),
    ];
    let plain = small_body();
    for (what, extra, expect) in cases {
        let p = save(
            &dir,
            &format!("{}.npz", what.replace(' ', "_")),
            &encoded(&plain, &extra, None),
        );
        let e = BodyModel::load_npz(&p).unwrap_err().to_string();
        for x in &expect {
            assert!(e.contains(x.as_str()), "{what}: error does not mention {x:?}: {e}");
        }
        assert!(e.contains(&p.display().to_string()), "{what}: {e}");
    }
}
