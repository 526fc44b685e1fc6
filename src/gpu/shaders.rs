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

/// One buffer binding of a shader (compute passes use descriptor set 0
/// only; the body pass's textured shaders also set 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BindingDecl {
    /// The `set = N` of the GLSL block (0 when not given).
    pub set: u32,
    /// The `binding = N` of the GLSL block.
    pub binding: u32,
    /// Whether the shader writes it (a `readonly` block must be declared false).
    pub writable: bool,
    /// What kind of descriptor it is.
    pub kind: BindingKind,
}

/// The descriptor types odah's passes use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BindingKind {
    /// A `buffer` block (storage buffer).
    Storage,
    /// A `uniform` block: per-frame data every lane reads at the same address.
    Uniform,
    /// A `samplerBuffer` / `usamplerBuffer` (uniform texel buffer): per-lane
    /// gathers, which lavapipe turns into SIMD gathers rather than a loop over lanes.
    Texel,
    /// An `imageBuffer` (storage texel buffer) written with `imageStore`. No pass
    /// uses one today: on lavapipe rgba32f image stores measured about twice as
    /// slow as storage-buffer stores.
    StorageTexel,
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

/// A read-only storage buffer at binding N.
pub const fn ro(binding: u32) -> BindingDecl {
    BindingDecl {
        set: 0,
        binding,
        writable: false,
        kind: BindingKind::Storage,
    }
}
/// A written storage buffer at binding N.
pub const fn rw(binding: u32) -> BindingDecl {
    BindingDecl {
        set: 0,
        binding,
        writable: true,
        kind: BindingKind::Storage,
    }
}
/// A written storage texel buffer at binding N.
pub const fn img(binding: u32) -> BindingDecl {
    BindingDecl {
        set: 0,
        binding,
        writable: true,
        kind: BindingKind::StorageTexel,
    }
}
/// A uniform texel buffer at binding N.
pub const fn tex(binding: u32) -> BindingDecl {
    BindingDecl {
        set: 0,
        binding,
        writable: false,
        kind: BindingKind::Texel,
    }
}

/// The interface a shader really has, as naga reads it from SPIR-V.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reflected {
    /// Every buffer binding, sorted by set and binding (a compute pass's
    /// declaration lists set 0's; `check` refuses any other set).
    pub bindings: Vec<BindingDecl>,
    /// Push-constant block size in bytes (0 if none).
    pub push_constant_size: u32,
    /// Workgroup size.
    pub workgroup_size: [u32; 3],
    /// Whether naga parsed the module and agreed with the scan.
    pub naga_checked: bool,
}

/// Reflects a compiled module.
///
/// The interface is read by a direct scan of the SPIR-V (bindings, `readonly`,
/// push-constant block, workgroup size). Every module is also given to naga;
/// where naga parses it, its push-constant size and workgroup size must agree
/// with the scan, which keeps the scanner honest. naga cannot parse modules with
/// texel buffers (SampledBuffer capability; naga has no buffer images), and its
/// front end drops GLSL's `readonly` (a NonWritable member decoration), so the
/// scan is the source of truth and naga the cross-check.
pub fn reflect(name: &str) -> Result<Reflected> {
    let bytes = spirv(name)?;
    let mut r = scan(bytes).map_err(|m| Error::Gpu(format!("{name}: {m}")))?;
    r.bindings.sort_by_key(|b| (b.set, b.binding));
    let parsed = naga::front::spv::parse_u8_slice(bytes, &naga::front::spv::Options::default());
    if let Ok(module) = &parsed {
        let mut pc = 0;
        for (_, var) in module.global_variables.iter() {
            if var.space == naga::AddressSpace::Immediate {
                pc = module.types[var.ty].inner.size(module.to_ctx());
            }
        }
        let ws = module
            .entry_points
            .first()
            .map(|e| e.workgroup_size)
            .unwrap_or_default();
        if pc != r.push_constant_size || ws != r.workgroup_size {
            return Err(Error::Gpu(format!(
                "{name}: naga reads push constants {pc} B / workgroup {ws:?}, the scan {} B / {:?}",
                r.push_constant_size, r.workgroup_size
            )));
        }
        r.naga_checked = true;
    } else if !r
        .bindings
        .iter()
        .any(|b| matches!(b.kind, BindingKind::Texel | BindingKind::StorageTexel))
        && !spec_sized_arrays(bytes)
    {
        let why = parsed.err().map(|e| e.to_string()).unwrap_or_default();
        return Err(Error::Gpu(format!(
            "naga cannot parse {name}, which uses no texel buffers: {why}"
        )));
    }
    Ok(r)
}

/// Whether an array type's length is a specialisation constant (shared
/// memory sized per model, as fit_normals.comp does): naga rejects those
/// modules ("invalid array size"), so they are checked by the scan alone.
pub fn spec_sized_arrays(bytes: &[u8]) -> bool {
    const OP_SPEC_CONSTANT: u32 = 50;
    const OP_TYPE_ARRAY: u32 = 28;
    let words: Vec<u32> = bytes
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let mut spec = std::collections::HashSet::new();
    let mut i = 5;
    while i < words.len() {
        let (count, op) = ((words[i] >> 16) as usize, words[i] & 0xffff);
        if count == 0 || i + count > words.len() {
            break;
        }
        if op == OP_SPEC_CONSTANT && count >= 3 {
            spec.insert(words[i + 2]);
        }
        if op == OP_TYPE_ARRAY && count >= 4 && spec.contains(&words[i + 3]) {
            return true;
        }
        i += count;
    }
    false
}

/// The interface of a module, read from its SPIR-V words.
fn scan(bytes: &[u8]) -> std::result::Result<Reflected, String> {
    use std::collections::{HashMap, HashSet};
    const OP_DECORATE: u32 = 71;
    const OP_MEMBER_DECORATE: u32 = 72;
    const OP_TYPE_POINTER: u32 = 32;
    const OP_TYPE_STRUCT: u32 = 30;
    const OP_VARIABLE: u32 = 59;
    const DEC_BINDING: u32 = 33;
    const DEC_SET: u32 = 34;
    const DEC_NON_WRITABLE: u32 = 24;
    const SC_STORAGE_BUFFER: u32 = 12;
    const SC_UNIFORM: u32 = 2;
    const SC_PUSH_CONSTANT: u32 = 9;
    const OP_EXECUTION_MODE: u32 = 16;
    const MODE_LOCAL_SIZE: u32 = 17;
    const OP_TYPE_INT: u32 = 21;
    const OP_TYPE_FLOAT: u32 = 22;
    const OP_TYPE_VECTOR: u32 = 23;
    const OP_TYPE_MATRIX: u32 = 24;
    const DEC_OFFSET: u32 = 35;
    let mut workgroup_size = [0u32; 3];
    let mut scalar_size: HashMap<u32, u32> = HashMap::new();
    let mut align: HashMap<u32, u32> = HashMap::new();
    let mut member_types: HashMap<u32, Vec<u32>> = HashMap::new();
    let mut member_offsets: HashMap<(u32, u32), u32> = HashMap::new();
    let mut push_ptr = None;
    const SC_UNIFORM_CONSTANT: u32 = 0;
    const OP_TYPE_IMAGE: u32 = 25;
    const OP_TYPE_SAMPLED_IMAGE: u32 = 27;
    const DIM_BUFFER: u32 = 5;
    let mut buffer_images = HashSet::new();
    let mut storage_images = HashSet::new();
    let words: Vec<u32> = bytes
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    if words.len() < 5 || words[0] != 0x0723_0203 {
        return Err("not a SPIR-V module".into());
    }
    let mut binding = HashMap::new();
    let mut set = HashMap::new();
    let mut nonwritable_var = HashSet::new();
    let mut nonwritable_members: HashMap<u32, HashSet<u32>> = HashMap::new();
    let mut struct_members = HashMap::new();
    let mut pointee = HashMap::new();
    let mut vars = Vec::new();
    let mut i = 5;
    while i < words.len() {
        let (count, op) = ((words[i] >> 16) as usize, words[i] & 0xffff);
        if count == 0 || i + count > words.len() {
            return Err(format!("malformed instruction at word {i}"));
        }
        let w = &words[i + 1..i + count];
        match op {
            OP_DECORATE if w.len() >= 2 => match w[1] {
                DEC_BINDING if w.len() >= 3 => {
                    binding.insert(w[0], w[2]);
                }
                DEC_SET if w.len() >= 3 => {
                    set.insert(w[0], w[2]);
                }
                DEC_NON_WRITABLE => {
                    nonwritable_var.insert(w[0]);
                }
                _ => {}
            },
            OP_MEMBER_DECORATE if w.len() >= 3 && w[2] == DEC_NON_WRITABLE => {
                nonwritable_members.entry(w[0]).or_default().insert(w[1]);
            }
            OP_MEMBER_DECORATE if w.len() >= 4 && w[2] == DEC_OFFSET => {
                member_offsets.insert((w[0], w[1]), w[3]);
            }
            OP_TYPE_STRUCT if !w.is_empty() => {
                struct_members.insert(w[0], (w.len() - 1) as u32);
                member_types.insert(w[0], w[1..].to_vec());
            }
            OP_TYPE_INT | OP_TYPE_FLOAT if w.len() >= 2 => {
                scalar_size.insert(w[0], w[1] / 8);
                align.insert(w[0], w[1] / 8);
            }
            OP_TYPE_VECTOR if w.len() >= 3 => {
                let c = scalar_size.get(&w[1]).copied().unwrap_or(0);
                scalar_size.insert(w[0], c * w[2]);
                // std430: vec2 aligns to 2 components, vec3 and vec4 to 4.
                align.insert(w[0], c * if w[2] == 2 { 2 } else { 4 });
            }
            // Columns are vectors; for the mat4 the raster passes push, the
            // column stride equals the column size.
            OP_TYPE_MATRIX if w.len() >= 3 => {
                let c = scalar_size.get(&w[1]).copied().unwrap_or(0);
                scalar_size.insert(w[0], c * w[2]);
                align.insert(w[0], align.get(&w[1]).copied().unwrap_or(4));
            }
            OP_EXECUTION_MODE if w.len() >= 5 && w[1] == MODE_LOCAL_SIZE => {
                workgroup_size = [w[2], w[3], w[4]];
            }
            OP_VARIABLE if w.len() >= 3 && w[2] == SC_PUSH_CONSTANT => push_ptr = Some(w[0]),
            OP_TYPE_POINTER if w.len() >= 3 => {
                pointee.insert(w[0], w[2]);
            }
            OP_TYPE_IMAGE if w.len() >= 7 && w[2] == DIM_BUFFER => {
                // Sampled = 2: a storage image (imageBuffer); 1: sampled (samplerBuffer).
                if w[6] == 2 {
                    storage_images.insert(w[0]);
                }
                buffer_images.insert(w[0]);
            }
            OP_TYPE_SAMPLED_IMAGE if w.len() >= 2 && buffer_images.contains(&w[1]) => {
                buffer_images.insert(w[0]);
            }
            OP_VARIABLE if w.len() >= 3 && (w[2] == SC_STORAGE_BUFFER || w[2] == SC_UNIFORM) => vars.push((
                w[0],
                w[1],
                if w[2] == SC_UNIFORM {
                    BindingKind::Uniform
                } else {
                    BindingKind::Storage
                },
            )),
            OP_VARIABLE if w.len() >= 3 && w[2] == SC_UNIFORM_CONSTANT => vars.push((w[0], w[1], BindingKind::Texel)),
            _ => {}
        }
        i += count;
    }
    let mut push_constant_size = 0;
    let mut struct_align = 4;
    if let Some(ptr) = push_ptr {
        let st = pointee
            .get(&ptr)
            .copied()
            .ok_or("push constant without a pointer type")?;
        let members = member_types.get(&st).ok_or("push constant block is not a struct")?;
        for (m, ty) in members.iter().enumerate() {
            let size = scalar_size
                .get(ty)
                .copied()
                .ok_or("push constant member is not a scalar, vector or matrix")?;
            let off = member_offsets
                .get(&(st, m as u32))
                .copied()
                .ok_or("push constant member without Offset")?;
            push_constant_size = push_constant_size.max(off + size);
            struct_align = struct_align.max(align.get(ty).copied().unwrap_or(4));
        }
        // A struct's size is rounded up to its alignment (as naga and std430 do).
        push_constant_size = push_constant_size.next_multiple_of(struct_align);
    }
    let mut out = Vec::new();
    for (ty, id, mut kind) in vars {
        let pt = pointee.get(&ty).copied().unwrap_or(0);
        if kind == BindingKind::Texel {
            if !buffer_images.contains(&pt) {
                continue; // some other opaque type; odah's passes use none
            }
            if storage_images.contains(&pt) {
                kind = BindingKind::StorageTexel;
            }
        }
        let b = *binding.get(&id).ok_or("storage buffer without a binding")?;
        let st = pointee.get(&ty).copied().unwrap_or(0);
        let members = struct_members.get(&st).copied().unwrap_or(0);
        let ro_members = nonwritable_members.get(&st).map_or(0, |m| m.len() as u32);
        let readonly = nonwritable_var.contains(&id) || (members > 0 && ro_members == members);
        out.push(BindingDecl {
            set: set.get(&id).copied().unwrap_or(0),
            binding: b,
            writable: !readonly && matches!(kind, BindingKind::Storage | BindingKind::StorageTexel),
            kind,
        });
    }
    Ok(Reflected {
        bindings: out,
        push_constant_size,
        workgroup_size,
        naga_checked: false,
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
        Err(Error::Gpu(format!("{}: {}", decl.shader, problems.join("; "))))
    }
}
