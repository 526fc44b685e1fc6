//! lavapipe at 128-bit vectors (ARM/NEON hosts, x86 without AVX), emulated
//! with `LP_NATIVE_VECTOR_WIDTH=128`: the compute passes give the same bytes
//! as at 256 bits (subgroups of 4 lanes instead of 8), and rendering, which
//! Mesa before 25.0 corrupts or crashes there, is refused with a message
//! instead of a segfault (or, on a fixed Mesa, matches the 256-bit bytes).

mod common;

use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{Command, Output};

/// odah run with `env` on top of this environment less the variables that
/// steer lavapipe (vector width, gallivm flags, odah's override).
fn odah_env<'a>(args: &[&str], env: impl IntoIterator<Item = (&'a str, &'a str)>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_odah"));
    c.args(args)
        .env_remove("ODAH_TRY_LAVAPIPE")
        .env_remove("LP_NATIVE_VECTOR_WIDTH")
        .env_remove("GALLIVM_PERF")
        .envs(env);
    c.output().unwrap()
}

fn odah(args: &[&str], width: Option<&str>) -> Output {
    odah_env(args, width.map(|w| ("LP_NATIVE_VECTOR_WIDTH", w)))
}

/// The device odah picks at `width`, or none when it is not lavapipe at that
/// width (a GPU host, or a driver that ignores the variable).
fn lavapipe_at(width: &str) -> Option<String> {
    let o = odah(&["devices"], Some(width));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    text.lines()
        .find(|l| l.starts_with('*'))
        .filter(|l| l.contains("llvmpipe") && l.contains(&format!("{width} bits")))
        .map(|l| l.to_string())
}

fn params(dir: &Path, joints: usize, frames: usize) -> String {
    let poses: Vec<Vec<[f64; 3]>> = (0..frames)
        .map(|f| {
            (0..joints)
                .map(|j| [0.1 * f as f64 - 0.2, 0.03 * j as f64, 0.15])
                .collect()
        })
        .collect();
    let p = serde_json::json!({
        "betas": [0.5, -0.3, 0.2],
        "poses": poses,
        "transl": (0..frames).map(|f| [0.02 * f as f64, 0.0, 3.0]).collect::<Vec<_>>(),
    });
    let path = dir.join(format!("params{joints}.json"));
    std::fs::write(&path, p.to_string()).unwrap();
    path.to_string_lossy().into_owned()
}

#[test]
fn skinning_gives_the_same_bytes_at_128_and_256_bit_vectors() {
    if lavapipe_at("128").is_none() || lavapipe_at("256").is_none() {
        eprintln!("skipped: the device is not lavapipe, which alone has a vector width to set");
        return;
    }
    let dir = common::Scratch::new("simd-width-pose");
    let mut models = vec![("default".to_string(), 24)];
    match common::fixtures() {
        // The SMPL fixture has pose correctives: the path with subgroup shuffles.
        Some(f) => models.push((f.join("body/smpl_synthetic.npz").to_string_lossy().into_owned(), 24)),
        None => eprintln!("skipped the SMPL fixture: fixtures not found"),
    }
    for (model, joints) in models {
        let p = params(&dir, joints, 5);
        let mut outs = Vec::new();
        for w in ["128", "256"] {
            let out = dir.join(format!("v{w}.npy"));
            let o = odah(
                &[
                    "body",
                    "pose",
                    "--model",
                    &model,
                    "--params",
                    &p,
                    "--out",
                    out.to_str().unwrap(),
                ],
                Some(w),
            );
            let err = String::from_utf8_lossy(&o.stderr);
            if !o.status.success() && err.contains("wrongly with 256-bit vectors") {
                eprintln!("skipped: this lavapipe refuses 256-bit vectors ({err})");
                return;
            }
            assert!(o.status.success(), "{model} at {w} bits: {err}");
            outs.push(std::fs::read(&out).unwrap());
        }
        assert!(
            outs[0] == outs[1],
            "{model}: vertices differ between 128- and 256-bit vectors"
        );
    }
}

#[test]
fn rendering_at_128_bit_vectors_is_refused_or_matches_never_a_crash() {
    let Some(dev128) = lavapipe_at("128") else {
        eprintln!("skipped: the device is not lavapipe");
        return;
    };
    let dir = common::Scratch::new("simd-width-render");
    let p = params(&dir, 24, 1);
    let render = |w: &str| {
        let out = dir.join(format!("r{w}.png"));
        let o = odah(
            &[
                "body",
                "render",
                "--params",
                &p,
                "--width",
                "320",
                "--height",
                "240",
                "--out",
                out.to_str().unwrap(),
            ],
            Some(w),
        );
        (o, out)
    };
    let (o128, out128) = render("128");
    assert!(
        o128.status.signal().is_none(),
        "odah died of signal {:?} at 128 bits",
        o128.status.signal()
    );
    let stderr = String::from_utf8_lossy(&o128.stderr);
    if o128.status.success() {
        // A Mesa that rasterises correctly there: the bytes of the 256-bit run.
        let (o256, out256) = render("256");
        let err = String::from_utf8_lossy(&o256.stderr);
        if !o256.status.success() && err.contains("wrongly with 256-bit vectors") {
            eprintln!("no 256-bit render to compare with: {err}");
            return;
        }
        assert!(o256.status.success(), "{err}");
        assert!(
            std::fs::read(&out128).unwrap() == std::fs::read(&out256).unwrap(),
            "{dev128}: the render differs from the 256-bit one"
        );
    } else {
        assert!(
            stderr.contains("128-bit vectors") && stderr.contains("Mesa 25.0.7"),
            "refused without saying why: {stderr}"
        );
        assert!(!out128.exists(), "a refused render left {}", out128.display());
    }
}

/// Mesa 25 as `bash scripts/install` unpacks it beside the system's driver
/// (`.dev/mesa-25`), with an ICD file for it written into `dir`: the
/// environment a child needs to run on it.
fn mesa25(dir: &Path) -> Option<Vec<(String, String)>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join(".dev/mesa-25/root");
    let lib = std::fs::read_dir(root.join("usr/lib"))
        .ok()?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .find(|p| p.join("libvulkan_lvp.so").exists())?;
    let icd = dir.join("lvp25_icd.json");
    let json = serde_json::json!({
        "file_format_version": "1.0.0",
        "ICD": {"library_path": lib.join("libvulkan_lvp.so"), "api_version": "1.3.0"}
    });
    std::fs::write(&icd, json.to_string()).unwrap();
    Some(vec![
        ("VK_ICD_FILENAMES".into(), icd.to_string_lossy().into_owned()),
        ("LD_LIBRARY_PATH".into(), lib.to_string_lossy().into_owned()),
    ])
}

/// A driver set-up to run odah on: its name, whether it is Mesa 25 from
/// `.dev/mesa-25`, and the environment it adds.
type Setup<'a> = (&'a str, bool, &'a [(&'a str, &'a str)]);

/// Mesa 25 at 128 bits, and at 256 bits with gallivm's AoS sampling off
/// (the workaround for its texel-buffer fetches), give the default device's
/// bytes; at 256 bits without it odah refuses to run.
#[test]
fn mesa_25_renders_and_skins_the_bytes_of_mesa_22_at_256() {
    if lavapipe_at("256").is_none() {
        eprintln!("skipped: the default device is not lavapipe at 256 bits");
        return;
    }
    let dir = common::Scratch::new("simd-width-mesa25");
    let Some(env) = mesa25(&dir) else {
        eprintln!("skipped: .dev/mesa-25 not found (bash scripts/install unpacks it on Debian 12)");
        return;
    };
    let p = params(&dir, 24, 2);
    let setups: [Setup; 3] = [
        ("default device", false, &[]),
        ("Mesa 25 at 128 bits", true, &[("LP_NATIVE_VECTOR_WIDTH", "128")]),
        (
            "Mesa 25 at 256 bits, GALLIVM_PERF=no_aos_sampling",
            true,
            &[("LP_NATIVE_VECTOR_WIDTH", "256"), ("GALLIVM_PERF", "no_aos_sampling")],
        ),
    ];
    let command = |args: &[&str], mesa: bool, extra: &[(&str, &str)]| {
        let driver = env.iter().filter(|_| mesa).map(|(k, v)| (k.as_str(), v.as_str()));
        odah_env(args, driver.chain(extra.iter().copied()))
    };
    for (what, size) in [("render", vec!["--width", "320", "--height", "240"]), ("pose", vec![])] {
        let mut bytes = Vec::new();
        for (k, (name, mesa, extra)) in setups.iter().enumerate() {
            let out = dir.join(format!("{what}{k}.{}", if what == "render" { "png" } else { "npy" }));
            let mut args = vec!["body", what, "--params", &p, "--out", out.to_str().unwrap()];
            args.extend(size.iter().copied());
            let o = command(&args, *mesa, extra);
            assert!(
                o.status.success(),
                "body {what} on {name}: {:?} {}",
                o.status,
                String::from_utf8_lossy(&o.stderr)
            );
            bytes.push((name, std::fs::read(&out).unwrap()));
        }
        for (name, b) in &bytes[1..] {
            assert!(*b == bytes[0].1, "body {what}: {name} differs from the default device");
        }
    }
    // Without the workaround, 256-bit Mesa 25 is refused, with the remedy.
    let out = dir.join("refused.npy");
    let o = command(
        &["body", "pose", "--params", &p, "--out", out.to_str().unwrap()],
        true,
        &[("LP_NATIVE_VECTOR_WIDTH", "256")],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("GALLIVM_PERF=no_aos_sampling"),
        "{:?} {err}",
        o.status
    );
    assert!(!out.exists());
}
