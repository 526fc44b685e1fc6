//! The SPIR-V modules compiled from glsl/ by build.rs, and the interface each
//! pipeline expects of them.
//!
//! Rust declares, per pass, the storage buffers it binds (set 0, binding i, and
//! whether the shader may write it) and the size of its push-constant block. A
//! test reflects every module with naga and fails when the two disagree, so a
//! shader edit that moves a binding cannot silently read the wrong buffer.

include!(concat!(env!("OUT_DIR"), "/spirv_table.rs"));

use crate::{Error, Result};

/// The SPIR-V of a shader by file name, e.g. `"lbs_skin.comp"`.
pub fn spirv(name: &str) -> Result<&'static [u8]> {
    SPIRV
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, b)| *b)
        .ok_or_else(|| Error::Gpu(format!("no compiled shader named {name}")))
}

/// One storage-buffer binding of a compute pass (always descriptor set 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BindingDecl {
    /// The `binding = N` of the GLSL block.
    pub binding: u32,
    /// Whether the shader writes it (a `readonly` block must be declared false).
    pub writable: bool,
}

/// What the Rust side of a compute pass assumes about its shader.
#[derive(Debug, Clone, Copy)]
pub struct PassDecl {
    /// File name in glsl/.
    pub shader: &'static str,
    /// Storage buffers, in binding order.
    pub bindings: &'static [BindingDecl],
    /// Size in bytes of the push-constant struct the Rust side sends.
    pub push_constant_size: u32,
    /// The shader's `local_size_x`, used to size dispatches.
    pub local_size_x: u32,
}

/// A read-only binding N.
pub const fn ro(binding: u32) -> BindingDecl {
    BindingDecl {
        binding,
        writable: false,
    }
}
/// A written binding N.
pub const fn rw(binding: u32) -> BindingDecl {
    BindingDecl {
        binding,
        writable: true,
    }
}

/// The interface a shader really has, as naga reads it from SPIR-V.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reflected {
    /// (binding, writable) of every storage buffer in set 0, sorted by binding.
    pub bindings: Vec<BindingDecl>,
    /// Push-constant block size in bytes (0 if none).
    pub push_constant_size: u32,
    /// Workgroup size.
    pub workgroup_size: [u32; 3],
}

/// Reflects a compiled module with naga.
pub fn reflect(name: &str) -> Result<Reflected> {
    let bytes = spirv(name)?;
    let module = naga::front::spv::parse_u8_slice(bytes, &naga::front::spv::Options::default())
        .map_err(|e| Error::Gpu(format!("naga cannot parse {name}: {e}")))?;
    let mut bindings = Vec::new();
    let mut push_constant_size = 0;
    for (_, var) in module.global_variables.iter() {
        match var.space {
            naga::AddressSpace::Storage { access } => {
                let b = var
                    .binding
                    .as_ref()
                    .ok_or_else(|| Error::Gpu(format!("{name}: storage buffer without binding")))?;
                if b.group != 0 {
                    return Err(Error::Gpu(format!(
                        "{name}: binding in set {} (odah uses set 0 only)",
                        b.group
                    )));
                }
                bindings.push(BindingDecl {
                    binding: b.binding,
                    writable: access.contains(naga::StorageAccess::STORE),
                });
            }
            naga::AddressSpace::Immediate => {
                push_constant_size = module.types[var.ty].inner.size(module.to_ctx());
            }
            _ => {}
        }
    }
    bindings.sort_by_key(|b| b.binding);
    let ep = module
        .entry_points
        .first()
        .ok_or_else(|| Error::Gpu(format!("{name}: no entry point")))?;
    Ok(Reflected {
        bindings,
        push_constant_size,
        workgroup_size: ep.workgroup_size,
    })
}

/// Checks a declaration against its shader; the error lists every mismatch.
pub fn check(decl: &PassDecl) -> Result<()> {
    let r = reflect(decl.shader)?;
    let mut problems = Vec::new();
    if r.bindings != decl.bindings {
        problems.push(format!(
            "bindings: shader has {:?}, Rust declares {:?}",
            r.bindings, decl.bindings
        ));
    }
    if r.push_constant_size != decl.push_constant_size {
        problems.push(format!(
            "push constants: shader block is {} bytes, Rust sends {}",
            r.push_constant_size, decl.push_constant_size
        ));
    }
    if r.workgroup_size[0] != decl.local_size_x {
        problems.push(format!(
            "local_size_x: shader {}, Rust {}",
            r.workgroup_size[0], decl.local_size_x
        ));
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(Error::Gpu(format!(
            "{}: {}",
            decl.shader,
            problems.join("; ")
        )))
    }
}
