//! The container image and the cluster examples (docs/deploy): what a GPU
//! node needs is set wherever a job can start, and the scripts parse.
//! tools/deploy_check.sh validates them with the real tools (Kubernetes'
//! schema, shellcheck) outside CI.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn read(p: &str) -> String {
    std::fs::read_to_string(repo(p)).unwrap_or_else(|e| panic!("{p}: {e}"))
}

/// The capabilities a value of NVIDIA_DRIVER_CAPABILITIES grants.
fn capabilities(value: &str) -> Vec<String> {
    value
        .trim_matches('"')
        .split(',')
        .map(|c| c.trim().to_string())
        .collect()
}

/// Without `graphics` the NVIDIA toolkit mounts no Vulkan driver and odah
/// falls back to lavapipe; `all` includes it.
fn grants_vulkan(value: &str) -> bool {
    capabilities(value).iter().any(|c| c == "graphics" || c == "all")
}

#[test]
fn the_image_sees_the_gpu_and_carries_what_it_copies() {
    let d = read("Dockerfile");
    let env = d
        .split_whitespace()
        .find_map(|w| w.strip_prefix("NVIDIA_DRIVER_CAPABILITIES="))
        .expect("Dockerfile sets NVIDIA_DRIVER_CAPABILITIES");
    assert!(grants_vulkan(env), "Dockerfile: {env} lacks graphics");
    assert!(d.contains("GALLIVM_PERF=no_aos_sampling"), "Mesa 25's lavapipe setting");
    assert!(
        d.contains("ODAH_CHECK_BIN=/usr/local/bin/odah"),
        "device-check's binary"
    );
    for line in d.lines().filter(|l| l.starts_with("COPY ") && !l.contains("--from=")) {
        let src = line.split_whitespace().nth(1).unwrap();
        assert!(
            repo(src).exists(),
            "Dockerfile copies {src}, which is not in the repository"
        );
    }
    for pkg in [
        "libvulkan1",
        "mesa-vulkan-drivers",
        "ffmpeg",
        "python3",
        "glslang-tools",
    ] {
        assert!(d.contains(pkg), "Dockerfile does not install {pkg}");
    }
    assert!(d.contains("HEALTHCHECK") && d.contains("\"odah\", \"devices\""));
    let ignore = read(".dockerignore");
    for out in ["target", ".dev", "mutants.out", ".git"] {
        assert!(
            ignore.lines().any(|l| l.trim() == out),
            ".dockerignore lets {out} into the context"
        );
    }
}

#[test]
fn the_kubernetes_job_asks_for_vulkan_and_refuses_lavapipe() {
    let y = read("docs/deploy/k8s-indexed-job.yaml");
    let value = |name: &str| {
        y.lines()
            .find(|l| l.contains(&format!("name: {name},")))
            .and_then(|l| l.split("value:").nth(1))
            .map(|v| v.trim().trim_end_matches('}').trim().to_string())
            .unwrap_or_else(|| panic!("the Job sets no {name}"))
    };
    assert!(grants_vulkan(&value("NVIDIA_DRIVER_CAPABILITIES")));
    assert_eq!(value("ODAH_REQUIRE_GPU"), "\"true\"");
    assert!(y.contains("nvidia.com/gpu: 1"));
    assert!(y.contains("--shard ${i}/8") && y.contains("completions: 8"));
}

#[test]
fn the_slurm_script_parses_and_refuses_lavapipe() {
    let s = read("docs/deploy/slurm-array.sh");
    let export = |name: &str| {
        s.lines()
            .find_map(|l| l.strip_prefix(&format!("export {name}=")))
            .unwrap_or_else(|| panic!("slurm-array.sh exports no {name}"))
            .to_string()
    };
    assert!(grants_vulkan(&export("NVIDIA_DRIVER_CAPABILITIES")));
    assert_eq!(export("ODAH_REQUIRE_GPU"), "true");
    assert!(s.contains("apptainer exec --nv") && s.contains("--container-image="));
    for script in [
        "docs/deploy/slurm-array.sh",
        "scripts/device-check",
        "tools/container-bases.sh",
    ] {
        let o = Command::new("bash")
            .args(["-n", script])
            .current_dir(repo("."))
            .output()
            .unwrap();
        assert!(o.status.success(), "{script}: {}", String::from_utf8_lossy(&o.stderr));
    }
}

#[test]
fn a_capability_list_without_graphics_is_told_apart() {
    assert!(grants_vulkan("compute,graphics,utility"));
    assert!(grants_vulkan("\"all\""));
    assert!(!grants_vulkan("compute,utility"));
    assert!(!grants_vulkan("graphicsx"));
}
