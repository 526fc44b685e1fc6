//! The one pickle odah writes: what `np.save(path, {name: float64 array})`
//! produces — a 0-d object array holding a dict of arrays — because the
//! two-view kinematics network (Lin et al. 2024) reads its cameras with
//! `np.load(..., allow_pickle=True).item()`. Protocol 3 opcodes, no memo;
//! the globals are `numpy.core.*`, which numpy 1.x and 2.x both resolve.

use crate::Result;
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

/// The bytes of a `.npy` file holding `{name: array}` (float64, C order).
pub fn npy_dict_of_arrays(items: &[(&str, Vec<usize>, Vec<f64>)]) -> Vec<u8> {
    let mut p = vec![0x80, 3];
    array_head(&mut p);
    p.push(b'(');
    int(&mut p, 1);
    p.push(b')'); // shape ()
    dtype(&mut p, "O8", "|", 63);
    p.push(0x89); // not Fortran order
    p.extend([b']', b'}', b'(']); // [ {  MARK
    for (name, shape, data) in items {
        short_str(&mut p, name);
        array_head(&mut p);
        p.push(b'(');
        int(&mut p, 1);
        p.push(b'(');
        for &d in shape {
            int(&mut p, d as i32);
        }
        p.push(b't');
        dtype(&mut p, "f8", "<", 0);
        p.push(0x89);
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        p.push(b'B'); // BINBYTES
        p.extend((bytes.len() as u32).to_le_bytes());
        p.extend(bytes);
        p.extend([b't', b'b']);
    }
    p.extend([b'u', b'a', b't', b'b', b'.']); // SETITEMS, APPEND, TUPLE, BUILD, STOP
    let mut header = "{'descr': '|O', 'fortran_order': False, 'shape': (), }".to_string();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((header.len() as u16).to_le_bytes());
    out.extend(header.as_bytes());
    out.extend(p);
    out
}

/// Writes [`npy_dict_of_arrays`] atomically.
pub fn write_npy_dict(path: &Path, items: &[(&str, Vec<usize>, Vec<f64>)]) -> Result<()> {
    let bytes = npy_dict_of_arrays(items);
    super::atomic_write(path, |w| std::io::Write::write_all(w, &bytes))
}
