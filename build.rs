//! Compiles every shader in glsl/ to SPIR-V with glslangValidator, so the binary
//! embeds exactly what was reviewed as GLSL and a shader error stops the build
//! with the shader's name, line and message.

use std::path::{Path, PathBuf};
use std::process::Command;

fn main() {
    let glsl = Path::new("glsl");
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    println!("cargo:rerun-if-changed=glsl");
    let tool = std::env::var("GLSLANG_VALIDATOR").unwrap_or_else(|_| "glslangValidator".into());
    let mut shaders: Vec<PathBuf> = std::fs::read_dir(glsl)
        .expect("glsl/ directory missing")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| matches!(p.extension().and_then(|e| e.to_str()), Some("comp" | "vert" | "frag")))
        .collect();
    shaders.sort();
    let mut failures = Vec::new();
    for src in &shaders {
        println!("cargo:rerun-if-changed={}", src.display());
        let name = src.file_name().unwrap().to_string_lossy().to_string();
        let dst = out.join(format!("{name}.spv"));
        let result = Command::new(&tool)
            .args(["--target-env", "vulkan1.2", "-V", "-Iglsl", "-o"])
            .arg(&dst)
            .arg(src)
            .output();
        match result {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                panic!(
                    "\n\nglslangValidator not found: odah compiles its GLSL shaders at build time.\n\
                     Install it with:   apt-get install glslang-tools\n\
                     (or set GLSLANG_VALIDATOR to its path)\n"
                );
            }
            Err(e) => panic!("could not run {tool}: {e}"),
            Ok(o) if !o.status.success() => {
                let text = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
                // glslang reports "ERROR: glsl/x.comp:12: 'foo' : undeclared identifier"
                let msgs: Vec<&str> = text.lines().filter(|l| l.contains("ERROR")).collect();
                failures.push(format!("{}:\n  {}", src.display(), msgs.join("\n  ")));
            }
            Ok(_) => {}
        }
    }
    if !failures.is_empty() {
        panic!("\n\nshader compilation failed:\n{}\n", failures.join("\n"));
    }
    // A generated table of the embedded modules, so Rust code names shaders by file.
    let mut table = String::from(
        "/// Every shader in glsl/, compiled to SPIR-V: (file name, words).\npub static SPIRV: &[(&str, &[u8])] = &[\n",
    );
    for src in &shaders {
        let name = src.file_name().unwrap().to_string_lossy().to_string();
        table.push_str(&format!(
            "    ({name:?}, include_bytes!(concat!(env!(\"OUT_DIR\"), \"/{name}.spv\"))),\n"
        ));
    }
    table.push_str("];\n");
    std::fs::write(out.join("spirv_table.rs"), table).unwrap();
}
