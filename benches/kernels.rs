//! `cargo bench`: the GPU kernels' benchmarks, each printing its time, its
//! error against an independent reference and the baseline it is compared
//! with, all measured in the same run. They are the same library routines as
//! `odah bench fk|lbs|render` (which take every option); this harness exists so
//! that `cargo bench` on a GPU host gives the kernel figures without knowing
//! the CLI.
//!
//! `cargo bench --bench kernels [-- NAME...]` runs those named (fk, lbs,
//! lbs-smpl, render), else all. The device is chosen as everywhere else
//! (ODAH_DEVICE). Baselines that need Python packages (smplx, OpenSim) run
//! where ODAH_PYTHON points at an interpreter that has them; Blender runs where
//! `blender` is installed.

use odah::bench::{fixtures_dir, fk, lbs, render};
use odah::body::lbs_gpu::SkinOptions;
use odah::gpu::{ContextOptions, DeviceChoice};

const ALL: [&str; 4] = ["fk", "lbs", "lbs-smpl", "render"];

fn main() {
    // cargo passes `--bench` (and libtest's flags when filtered); names are the
    // arguments that do not start with '-'.
    let asked: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    if let Some(bad) = asked.iter().find(|a| !ALL.contains(&a.as_str())) {
        eprintln!("unknown benchmark {bad:?}; expected any of {}", ALL.join(", "));
        std::process::exit(2);
    }
    let opts = ContextOptions {
        device: DeviceChoice::from_env_or(None),
        validation: false,
        require_gpu: false,
    };
    let mut failed = false;
    for name in ALL.iter().filter(|n| asked.is_empty() || asked.iter().any(|a| a == *n)) {
        println!("== {name}");
        if let Err(e) = run(name, &opts) {
            eprintln!("{name}: {e}");
            failed = true;
        }
        println!();
    }
    if failed {
        std::process::exit(1);
    }
}

fn run(name: &str, opts: &ContextOptions) -> odah::Result<()> {
    match name {
        // Rajagopal 2016 where the fixtures are, at the 256 frames the FK issue names.
        "fk" => print!("{}", fk::run(opts, None, 256, 51)?.table()),
        // "lbs-smpl": the SMPL-layout fixture, pose correctives, smplx's own conventions.
        "lbs" | "lbs-smpl" => {
            let spec = if name == "lbs" {
                "default".to_string()
            } else {
                let npz = fixtures_dir().join("body/smpl_synthetic.npz");
                if !npz.exists() {
                    println!("skipped: {} not found (set ODAH_FIXTURES)", npz.display());
                    return Ok(());
                }
                npz.display().to_string()
            };
            print!("{}", lbs::run(opts, &spec, 256, 5, SkinOptions::default())?.table());
        }
        "render" => print!("{}", render::run(opts, 12, 1920, 1080, 4, 3)?.table()),
        _ => unreachable!("names are checked in main"),
    }
    Ok(())
}
