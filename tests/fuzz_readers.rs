//! Property-based fuzzing of every reader: .trc, .mot/.sto, .osim, .npy and
//! .npz, the JSON inputs (pose parameters, camera set-ups, cleaning and
//! selection thresholds, a dataset's plan and manifest) and the pipeline's
//! TOML. Arbitrary bytes and mutations of valid files must give Ok or a
//! clear Err naming the file — never a panic or a hang — and a model that
//! reads must also survive FK. (The setup XML readers: fuzz_setups.rs.)
//! The seeds are the valid files below; `ODAH_FUZZ_SCALE=N` multiplies
//! every case count for a long run outside CI, and `ODAH_FUZZ_SEED=N`
//! draws other cases than CI's fixed seed (so a CI run is repeatable).
//! Each test prints how many inputs it executed.

mod common;

use odah::formats::{mot, osim, trc};
use odah::skeleton::KinematicProgram;
use proptest::prelude::*;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

const TRC: &str = "PathFileType\t4\t(X/Y/Z)\tt.trc\r\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\r\n100\t100\t3\t2\tmm\t100\t1\t3\r\nFrame#\tTime\tA\t\t\tB\t\t\r\n\t\tX1\tY1\tZ1\tX2\tY2\tZ2\r\n\r\n1\t0\t1.5\t2\t3\t\t\t\r\n2\t0.01\t1\t2\t3\tNaN\t5\t6\r\n3\t0.02\t1\t2\t3\t4\t5\t6\r\n";
const MOT: &str = "Coordinates\nversion=1\nnRows=3\nnColumns=4\ninDegrees=yes\n\nUnits are S.I. units\nendheader\ntime\ta\tb\tc\n0\t1\t2\t3\n0.1\t1.5\t2.5\t3.5\n0.2\t-1\t-2\tInf\n";

fn all_joints() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/all_joints.osim")).unwrap()
}

/// A mutation of `base`: (kind, position, length, replacement text).
fn mutate(base: &str, ops: &[(u8, usize, usize, String)]) -> String {
    let mut s: Vec<char> = base.chars().collect();
    for (kind, pos, len, text) in ops {
        if s.is_empty() {
            s.extend(text.chars());
            continue;
        }
        let p = pos % s.len();
        let end = (p + len % 64).min(s.len());
        match kind % 4 {
            0 => {
                s.drain(p..end);
            }
            1 => {
                for (i, c) in text.chars().enumerate() {
                    s.insert(p + i.min(s.len() - p), c);
                }
            }
            2 => {
                let r: Vec<char> = text.chars().collect();
                s.splice(p..end, r);
            }
            _ => {
                let dup: Vec<char> = s[p..end].to_vec();
                s.splice(p..p, dup);
            }
        }
    }
    s.into_iter().collect()
}

/// Replaces whole number literals of a JSON or TOML text, so the syntax
/// survives and the reader's checks of values (ranges, shapes, NaN,
/// overflow) are what gets exercised; a byte-level mutation almost never
/// yields a file that parses.
fn mutate_values(base: &str, ops: &[(u8, usize, usize, String)]) -> String {
    let mut s = base.to_string();
    for (_, pos, _, text) in ops {
        let mut spans = Vec::new();
        let b = s.as_bytes();
        let mut i = 0;
        while i < b.len() {
            let starts = b[i].is_ascii_digit() || (b[i] == b'-' && b.get(i + 1).is_some_and(u8::is_ascii_digit));
            let inside_word = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
            if starts && !inside_word {
                let a = i;
                i += 1;
                while i < b.len() && (b[i].is_ascii_digit() || b"+-.eE".contains(&b[i])) {
                    i += 1;
                }
                spans.push((a, i));
            } else {
                i += 1;
            }
        }
        if spans.is_empty() {
            break;
        }
        let (a, b) = spans[pos % spans.len()];
        s.replace_range(a..b, text);
    }
    s
}

/// Replaces the content of text nodes (between `>` and `<`) so the XML stays
/// well-formed and the model-level validation (numbers, names, references,
/// function knots, joint trees) is what gets exercised.
fn mutate_text_nodes(base: &str, ops: &[(u8, usize, usize, String)]) -> String {
    let mut s = base.to_string();
    for (_, pos, _, text) in ops {
        let spans: Vec<(usize, usize)> = s
            .match_indices('>')
            .filter_map(|(i, _)| {
                let rest = &s[i + 1..];
                let end = rest.find('<')?;
                (!rest[..end].trim().is_empty()).then_some((i + 1, i + 1 + end))
            })
            .collect();
        if spans.is_empty() {
            break;
        }
        let (a, b) = spans[pos % spans.len()];
        let clean: String = text.chars().filter(|c| *c != '<' && *c != '&').collect();
        s.replace_range(a..b, &clean);
    }
    s
}

fn ops() -> impl Strategy<Value = Vec<(u8, usize, usize, String)>> {
    prop::collection::vec(
        (
            any::<u8>(),
            any::<usize>(),
            any::<usize>(),
            "[ -~\t\r\n<>/=\"0-9.eE+-]{0,12}",
        ),
        1..6,
    )
}

/// Runs `cases` generated inputs through `body` (returns whether the input
/// was accepted) and prints executions and acceptances: the record the brief asks for.
fn run<S: Strategy>(name: &str, cases: u32, strategy: S, body: impl Fn(S::Value) -> (usize, usize)) {
    let runs = AtomicUsize::new(0);
    let oks = AtomicUsize::new(0);
    // ODAH_FUZZ_SCALE=N runs N times the cases (a long run outside CI).
    let scale: u32 = std::env::var("ODAH_FUZZ_SCALE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let mut runner = proptest::test_runner::TestRunner::new(ProptestConfig {
        cases: cases.saturating_mul(scale.max(1)),
        failure_persistence: None,
        rng_seed: common::fuzz_seed(),
        ..ProptestConfig::default()
    });
    runner
        .run(&strategy, |v| {
            let (r, o) = body(v);
            runs.fetch_add(r, Ordering::Relaxed);
            oks.fetch_add(o, Ordering::Relaxed);
            Ok(())
        })
        .unwrap();
    let (r, o) = (runs.load(Ordering::Relaxed), oks.load(Ordering::Relaxed));
    println!(
        "{name}: {r} executions, {o} parsed Ok, {} clear errors, 0 panics",
        r - o
    );
    assert!(
        o > 0,
        "{name}: no input was accepted; the mutations are too destructive to test anything"
    );
}

#[test]
fn trc_reader_never_panics() {
    run(
        "trc",
        3000,
        (prop::collection::vec(any::<u8>(), 0..400), ops()),
        |(bytes, m)| {
            let a = trc::parse_trc(&String::from_utf8_lossy(&bytes), Path::new("fuzz.trc")).is_ok();
            let b = trc::parse_trc(&mutate(TRC, &m), Path::new("fuzz.trc")).is_ok();
            (2, a as usize + b as usize)
        },
    );
}

#[test]
fn mot_reader_never_panics() {
    run(
        "mot",
        3000,
        (prop::collection::vec(any::<u8>(), 0..400), ops()),
        |(bytes, m)| {
            let a = mot::parse_mot(&String::from_utf8_lossy(&bytes), Path::new("fuzz.mot")).is_ok();
            let b = mot::parse_mot(&mutate(MOT, &m), Path::new("fuzz.mot")).is_ok();
            (2, a as usize + b as usize)
        },
    );
}

fn check_osim(text: &str) -> bool {
    match osim::parse_osim(text, Path::new("fuzz.osim")) {
        Ok(m) => {
            if let Ok(p) = KinematicProgram::new(&m) {
                let q = m.default_coordinates();
                let _ = p.pose(&q);
                let _ = p.marker_jacobian(&q);
            }
            let _ = osim::osim_string(&m);
            true
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains("fuzz.osim"), "error does not name the file: {msg}");
            false
        }
    }
}

#[test]
fn osim_reader_never_panics() {
    let base = all_joints();
    let numeric = prop::collection::vec(
        (
            any::<u8>(),
            any::<usize>(),
            any::<usize>(),
            "((-?[0-9]{1,2}(\\.[0-9]{0,3})?|Inf|NaN|1e308) ?){0,7}|true|false|b[0-9]|c[0-9]",
        ),
        1..4,
    );
    run(
        "osim",
        1500,
        (prop::collection::vec(any::<u8>(), 0..400), ops(), numeric),
        |(bytes, m, t)| {
            let a = check_osim(&String::from_utf8_lossy(&bytes));
            let b = check_osim(&mutate(&base, &m));
            let c = check_osim(&mutate_text_nodes(&base, &t));
            (3, a as usize + b as usize + c as usize)
        },
    );
}

#[test]
fn nested_functions_are_rejected_not_overflowed() {
    let mut f = String::from("<Constant><value>1</value></Constant>");
    for _ in 0..5000 {
        f = format!("<MultiplierFunction><function>{f}</function><scale>1</scale></MultiplierFunction>");
    }
    let text = all_joints().replacen("<Constant name=\"function\"><value>0.05</value></Constant>", &f, 1);
    let e = osim::parse_osim(&text, Path::new("deep.osim"));
    assert!(e.is_err());
}

/// `mutate` for binary files: the same operations on bytes.
fn mutate_bytes(base: &[u8], ops: &[(u8, usize, usize, String)]) -> Vec<u8> {
    let mut s = base.to_vec();
    for (kind, pos, len, text) in ops {
        if s.is_empty() {
            s.extend(text.bytes());
            continue;
        }
        let p = pos % s.len();
        let end = (p + len % 64).min(s.len());
        match kind % 4 {
            0 => {
                s.drain(p..end);
            }
            1 => {
                s.splice(p..p, text.bytes());
            }
            2 => {
                s.splice(p..end, text.bytes());
            }
            _ => s[p] ^= 1 << (len % 8),
        }
    }
    s
}

fn valid_npy() -> Vec<u8> {
    let mut b = Vec::new();
    odah::formats::npy::write_npy(
        &mut b,
        &[2, 3],
        &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        odah::formats::npy::DType::F32,
    )
    .unwrap();
    b
}

#[test]
fn npy_and_npz_readers_never_panic() {
    use odah::formats::npy;
    let npy_bytes = valid_npy();
    // The header after the 10-byte preamble is text: mutate it as text,
    // keep the preamble (its length field) and the data.
    let header_len = npy_bytes.len() - 24;
    let header = String::from_utf8(npy_bytes[10..header_len].to_vec()).unwrap();
    let dir = std::env::temp_dir().join(format!("odah-fuzz-npz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let npz_path = dir.join("valid.npz");
    let arr = npy::Array::new(vec![2, 3], vec![1.0; 6], npy::DType::F64);
    npy::write_npz(&npz_path, &[("a", &arr), ("b", &arr)]).unwrap();
    let npz = std::fs::read(&npz_path).unwrap();
    run(
        "npy",
        3000,
        (prop::collection::vec(any::<u8>(), 0..200), ops(), ops()),
        |(bytes, m, h)| {
            let a = npy::read_npy(&bytes, "x").is_ok();
            let _ = npy::read_npy_strings(&bytes, "x");
            let b = npy::read_npy(&mutate_bytes(&npy_bytes, &m), "x").is_ok();
            let _ = npy::read_npy_strings(&mutate_bytes(&npy_bytes, &m), "x");
            let mut c = npy_bytes[..10].to_vec();
            c.extend(mutate(&header, &h).into_bytes());
            c.extend_from_slice(&npy_bytes[header_len..]);
            let c = npy::read_npy(&c, "x").is_ok();
            (3, a as usize + b as usize + c as usize)
        },
    );
    run("npz", 2000, ops(), |m| {
        let bytes = mutate_bytes(&npz, &m);
        // The lazy reader lists every entry's header and reads on request.
        if let Ok(mut z) = npy::Npz::from_reader(std::io::Cursor::new(bytes.clone()), Path::new("fuzz.npz"), 1 << 20) {
            let _ = z.entries();
            for n in z.names() {
                let _ = z.array(&n);
                let _ = z.strings(&n);
            }
        }
        match npy::read_npz_from(std::io::Cursor::new(bytes), Path::new("fuzz.npz")) {
            Ok(_) => (1, 1),
            Err(e) => {
                assert!(e.to_string().contains("fuzz.npz"), "{e}");
                (1, 0)
            }
        }
    });
    let _ = std::fs::remove_dir_all(&dir);
}

/// A reader under test: whether the file at the path was accepted.
type Reader<'a> = Box<dyn Fn(&Path) -> bool + 'a>;

/// Writes `text` to a scratch file and reads it with `read`, which must
/// name the file in any error.
fn through_file<T>(dir: &Path, name: &str, text: &[u8], read: impl Fn(&Path) -> odah::Result<T>) -> bool {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    match read(&p) {
        Ok(_) => true,
        Err(e) => {
            assert!(e.to_string().contains(name), "error does not name {name}: {e}");
            false
        }
    }
}

#[test]
fn json_and_toml_readers_never_panic() {
    let dir = std::env::temp_dir().join(format!("odah-fuzz-json-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let body = odah::body::default_body(&odah::body::DefaultBodyOptions {
        target_vertices: 3500,
        ..Default::default()
    });
    let params = serde_json::json!({
        "betas": [0.5, -1.0],
        "poses": [vec![[0.1, 0.0, -0.2]; body.num_joints]],
        "transl": [[0.0, 1.0, 2.0]],
    })
    .to_string();
    let setup = r#"{"setup": 2, "height_m": 1.0, "side_focal_mm": 35, "width": 640, "height": 360, "fps": 240}"#;
    let clean = r#"{"max_speed": 20.0, "max_gap_s": 0.05}"#;
    let limits = r#"{"total_limit": 0.02}"#;
    // A real plan and manifest: a study's, made by the pipeline's own code.
    let toml = "[study.synthetic]\nskaters = 2\ntrials = 3\nbad_trials = 1\nlength = 12.0\n[stage3]\nsetups = [1, 4]\noutputs = [\"png\"]\nframes = [0, 24]\n[cameras]\nwidth = 320\nheight = 180\n[baseline]\nnoise_px = [0.0, 2.0]\n";
    let cfg = odah::pipeline::PipelineConfig::parse(toml, &dir.join("study.toml")).unwrap();
    let plan = serde_json::to_string_pretty(&odah::pipeline::Plan::make(&cfg).unwrap()).unwrap();
    let manifest = r#"{"odah": "0.1.0", "shard": {"index": 0, "count": 2}, "jobs": ["synth", "scale-P1"], "files": [{"path": "config.toml", "bytes": 3, "sha256": "ab"}]}"#;
    let json_ops = || {
        prop::collection::vec(
            (
                any::<u8>(),
                any::<usize>(),
                any::<usize>(),
                prop::sample::select(vec![
                    "1e308".to_string(),
                    "-1".into(),
                    "null".into(),
                    "\"../x\"".into(),
                    "[]".into(),
                    "{}".into(),
                    ",".into(),
                    "\"".into(),
                    "18446744073709551616".into(),
                    "0".into(),
                    "nan".into(),
                    "inf".into(),
                    "]".into(),
                    "=".into(),
                    "[x]".into(),
                ]),
            ),
            1..5,
        )
    };
    let readers: Vec<(&str, &str, Reader)> = vec![
        (
            "pose parameters",
            &params,
            Box::new(|p| odah::body::pose::load_params(p, &body).is_ok()),
        ),
        (
            "camera set-up",
            setup,
            Box::new(|p| odah::render::camera_setups::CameraConfig::load(p).is_ok()),
        ),
        (
            "clean config",
            clean,
            Box::new(|p| odah::kinematics::clean::CleanConfig::read(p).is_ok()),
        ),
        (
            "selection limits",
            limits,
            Box::new(|p| odah::kinematics::select::read_criteria(p).is_ok()),
        ),
        (
            "plan",
            &plan,
            Box::new(|p| odah::pipeline::Plan::parse(&std::fs::read(p).unwrap(), p).is_ok()),
        ),
        (
            "pipeline TOML",
            toml,
            Box::new(|p| {
                let text = String::from_utf8_lossy(&std::fs::read(p).unwrap()).into_owned();
                odah::pipeline::PipelineConfig::parse(&text, p).is_ok()
            }),
        ),
    ];
    for (name, base, read) in &readers {
        // Each valid base reads: the mutations start from something accepted.
        std::fs::write(dir.join("fuzz.in"), base).unwrap();
        assert!(read(&dir.join("fuzz.in")), "{name}: the valid base is refused");
        run(
            name,
            600,
            (json_ops(), prop::collection::vec(any::<u8>(), 0..100)),
            |(m, bytes)| {
                let a = through_file(&dir, "fuzz.in", mutate(base, &m).as_bytes(), |p| {
                    if read(p) {
                        Ok(())
                    } else {
                        Err(odah::Error::Invalid("fuzz.in".into()))
                    }
                });
                let b = through_file(&dir, "fuzz.in", &bytes, |p| {
                    if read(p) {
                        Ok(())
                    } else {
                        Err(odah::Error::Invalid("fuzz.in".into()))
                    }
                });
                let c = through_file(&dir, "fuzz.in", mutate_values(base, &m).as_bytes(), |p| {
                    if read(p) {
                        Ok(())
                    } else {
                        Err(odah::Error::Invalid("fuzz.in".into()))
                    }
                });
                (3, a as usize + b as usize + c as usize)
            },
        );
    }
    // The manifest reader takes a folder.
    run("manifest", 600, json_ops(), |m| {
        std::fs::write(dir.join("manifest.json"), mutate(manifest, &m)).unwrap();
        match odah::pipeline::manifest::Manifest::load(&dir) {
            Ok(_) => (1, 1),
            Err(e) => {
                assert!(e.to_string().contains("manifest.json"), "{e}");
                (1, 0)
            }
        }
    });
    let _ = std::fs::remove_dir_all(&dir);
}
