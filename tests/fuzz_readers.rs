//! Property-based fuzzing of the .trc, .mot/.sto and .osim readers: arbitrary
//! bytes and mutations of valid files must give Ok or a clear Err — never a
//! panic or a hang — and a model that reads must also survive FK.
//! Each test prints how many inputs it executed.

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
    let mut runner = proptest::test_runner::TestRunner::new(ProptestConfig {
        cases,
        failure_persistence: None,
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
