//! The two pickles odah writes, both a dict of numpy arrays:
//! - what `np.save(path, {name: array})` produces (a 0-d object array
//!   holding the dict), because the two-view kinematics network (Lin et al.
//!   2024) reads its cameras with `np.load(..., allow_pickle=True).item()`;
//! - a plain `pickle.dump({name: array})`, the layout of SMPL's
//!   `SMPL_NEUTRAL.pkl`, because smplx's loaders read nothing else.
//!
//! Protocol 3 opcodes, no memo; the globals are `numpy.core.*`, which numpy
//! 1.x and 2.x both resolve. Arrays are written in their own dtype so a
//! reader sees the integers SMPL's files hold as integers.

use super::npy::{encode_values, Array};
use crate::{Error, Result};
use std::io::Write;
use std::path::Path;

fn global(out: &mut Vec<u8>, module: &str, name: &str) {
    out.push(b'c');
    out.extend(module.as_bytes());
    out.push(b'\n');
    out.extend(name.as_bytes());
    out.push(b'\n');
}

fn short_str(out: &mut Vec<u8>, s: &str) {
    // SHORT_BINUNICODE is protocol 4; BINUNICODE (X) is protocol 1+.
    out.push(b'X');
    out.extend((s.len() as u32).to_le_bytes());
    out.extend(s.as_bytes());
}

fn int(out: &mut Vec<u8>, v: i32) {
    if (0..256).contains(&v) {
        out.extend([b'K', v as u8]);
    } else {
        out.push(b'J');
        out.extend(v.to_le_bytes());
    }
}

/// `_reconstruct(ndarray, (0,), b'b')`, the start of every pickled array.
fn array_head(out: &mut Vec<u8>) {
    global(out, "numpy.core.multiarray", "_reconstruct");
    global(out, "numpy", "ndarray");
    int(out, 0);
    out.push(0x85); // TUPLE1
    out.extend([b'C', 1, b'b']); // SHORT_BINBYTES b'b'
    out.push(0x87); // TUPLE3
    out.push(b'R');
}

/// `dtype(code, False, True)` with its state (byte order, alignment flags).
fn dtype(out: &mut Vec<u8>, code: &str, order: &str, flags: i32) {
    global(out, "numpy", "dtype");
    short_str(out, code);
    out.extend([0x89, 0x88, 0x87, b'R']); // False, True, TUPLE3, REDUCE
    out.push(b'(');
    int(out, 3);
    short_str(out, order);
    out.extend([b'N', b'N', b'N']);
    int(out, -1);
    int(out, -1);
    int(out, flags);
    out.extend([b't', b'b']);
}

/// A protocol-3 pickle's BINBYTES holds at most 4 GiB: refused before
/// anything is written.
fn check_sizes(items: &[(&str, &Array)]) -> Result<()> {
    for (name, a) in items {
        let bytes = a.data.len() * a.dtype.size();
        if u32::try_from(bytes).is_err() {
            return Err(Error::Invalid(format!(
                "array '{name}' is {bytes} bytes; a protocol-3 pickle holds at most 4 GiB per array"
            )));
        }
    }
    Ok(())
}

/// `{name: array, ...}` (EMPTY_DICT, MARK, pairs, SETITEMS), streamed: an
/// array's buffer goes to `out` as soon as it is encoded, so a model of
/// several hundred MB is never held twice.
fn dict(out: &mut impl Write, items: &[(&str, &Array)]) -> std::io::Result<()> {
    out.write_all(b"}(")?;
    for (name, a) in items {
        let bytes = encode_values(&a.data, a.dtype);
        let mut p = Vec::new();
        short_str(&mut p, name);
        array_head(&mut p);
        p.push(b'(');
        int(&mut p, 1);
        p.push(b'(');
        for &d in &a.shape {
            int(&mut p, d as i32);
        }
        p.push(b't');
        let descr = a.dtype.descr();
        dtype(&mut p, &descr[1..], &descr[..1], 0);
        p.push(0x89); // not Fortran order
        p.push(b'B'); // BINBYTES
        p.extend((bytes.len() as u32).to_le_bytes());
        out.write_all(&p)?;
        out.write_all(&bytes)?;
        out.write_all(b"tb")?;
    }
    out.write_all(b"u")
}

/// The bytes of a `.npy` file holding `{name: array}`.
fn npy_dict(out: &mut impl Write, items: &[(&str, &Array)]) -> std::io::Result<()> {
    let mut p = vec![0x80, 3];
    array_head(&mut p);
    p.push(b'(');
    int(&mut p, 1);
    p.push(b')'); // shape ()
    dtype(&mut p, "O8", "|", 63);
    p.push(0x89); // not Fortran order
    p.push(b']'); // the object array's one element follows
    let mut header = "{'descr': '|O', 'fortran_order': False, 'shape': (), }".to_string();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    out.write_all(b"\x93NUMPY\x01\x00")?;
    out.write_all(&(header.len() as u16).to_le_bytes())?;
    out.write_all(header.as_bytes())?;
    out.write_all(&p)?;
    dict(out, items)?;
    out.write_all(b"atb.") // APPEND, TUPLE, BUILD, STOP
}

/// Writes a `.npy` holding `{name: array}` atomically, as `np.save` of a
/// dict does.
pub fn write_npy_dict(path: &Path, items: &[(&str, &Array)]) -> Result<()> {
    check_sizes(items)?;
    super::atomic_write(path, |w| npy_dict(w, items))
}

/// Writes `pickle.dump({name: array})` atomically.
pub fn write_pickle_dict(path: &Path, items: &[(&str, &Array)]) -> Result<()> {
    check_sizes(items)?;
    super::atomic_write(path, |w| {
        w.write_all(&[0x80, 3])?;
        dict(w, items)?;
        w.write_all(b".")
    })
}
