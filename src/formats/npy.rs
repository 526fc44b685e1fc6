//! NumPy `.npy` arrays and `.npz` archives, the container of SMPL / SMPL-X body
//! models and of smplx's reference outputs.
//!
//! Only what body models and our outputs use is supported: little-endian (or
//! byte-order-free) numeric dtypes, C or Fortran order. Anything else is an error
//! that names the array and the dtype found, never a silent reinterpretation.

use crate::{Error, Result};
use std::io::{Read, Seek, Write};
use std::path::Path;

/// The element types an array may be stored with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    /// `<f4`
    F32,
    /// `<f8`
    F64,
    /// `<i4`
    I32,
    /// `<i8`
    I64,
    /// `<u4`
    U32,
    /// `<u8`
    U64,
    /// `|u1`
    U8,
    /// `|b1`
    Bool,
}

impl DType {
    fn parse(descr: &str) -> Option<DType> {
        Some(match descr {
            "<f4" | "=f4" => DType::F32,
            "<f8" | "=f8" => DType::F64,
            "<i4" | "=i4" => DType::I32,
            "<i8" | "=i8" => DType::I64,
            "<u4" | "=u4" => DType::U32,
            "<u8" | "=u8" => DType::U64,
            "|u1" | "<u1" | "=u1" => DType::U8,
            "|b1" => DType::Bool,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            DType::F32 | DType::I32 | DType::U32 => 4,
            DType::F64 | DType::I64 | DType::U64 => 8,
            DType::U8 | DType::Bool => 1,
        }
    }
    fn descr(self) -> &'static str {
        match self {
            DType::F32 => "<f4",
            DType::F64 => "<f8",
            DType::I32 => "<i4",
            DType::I64 => "<i8",
            DType::U32 => "<u4",
            DType::U64 => "<u8",
            DType::U8 => "|u1",
            DType::Bool => "|b1",
        }
    }
}

/// A decoded array: shape and data in C order, widened to f64 so that f32 and f64
/// files follow the same path (integers up to 2^53 are exact in f64).
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
    /// Elements in C (row-major) order.
    pub data: Vec<f64>,
    /// The dtype the file stored.
    pub dtype: DType,
}

impl Array {
    /// An array from C-order data; panics only on a programming error (length mismatch).
    pub fn new(shape: Vec<usize>, data: Vec<f64>, dtype: DType) -> Array {
        assert_eq!(shape.iter().product::<usize>(), data.len());
        Array { shape, data, dtype }
    }
}

fn bad(name: &str, msg: impl std::fmt::Display) -> Error {
    Error::Invalid(format!("array '{name}': {msg}"))
}

/// Parses one `.npy` stream. `name` is used in error messages.
pub fn read_npy(bytes: &[u8], name: &str) -> Result<Array> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad(name, "not a .npy array (missing \\x93NUMPY magic)"));
    }
    let major = bytes[6];
    let (hlen, hstart): (usize, usize) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(bad(name, "truncated header"));
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        v => return Err(bad(name, format!("unsupported .npy version {v}"))),
    };
    let hend = hstart
        .checked_add(hlen)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| bad(name, "truncated header"))?;
    let header = std::str::from_utf8(&bytes[hstart..hend]).map_err(|_| bad(name, "header is not text"))?;
    let descr = header_value(header, "descr").ok_or_else(|| bad(name, "header lacks 'descr'"))?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    let dtype = DType::parse(descr).ok_or_else(|| {
        bad(
            name,
            format!("dtype '{descr}' is not supported (expected little-endian f4/f8/i4/i8/u4/u8/u1/b1)"),
        )
    })?;
    let fortran = match header_value(header, "fortran_order").map(str::trim) {
        Some("True") => true,
        Some("False") => false,
        _ => return Err(bad(name, "header lacks a valid 'fortran_order'")),
    };
    let shape_s = header_value(header, "shape").ok_or_else(|| bad(name, "header lacks 'shape'"))?;
    let shape_s = shape_s.trim().trim_start_matches('(').trim_end_matches(')');
    let mut shape = Vec::new();
    for part in shape_s.split(',') {
        let p = part.trim();
        if p.is_empty() {
            continue;
        }
        shape.push(
            p.trim_end_matches('L')
                .parse::<usize>()
                .map_err(|_| bad(name, format!("shape entry '{p}' is not a non-negative integer")))?,
        );
    }
    let count = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| bad(name, "shape overflows"))?;
    let body = &bytes[hend..];
    let need = count
        .checked_mul(dtype.size())
        .ok_or_else(|| bad(name, "shape overflows"))?;
    if body.len() < need {
        return Err(bad(
            name,
            format!(
                "truncated: shape {:?} of {} needs {need} bytes, file has {}",
                shape,
                dtype.descr(),
                body.len()
            ),
        ));
    }
    let mut data = Vec::with_capacity(count);
    let s = dtype.size();
    for i in 0..count {
        let b = &body[i * s..(i + 1) * s];
        data.push(match dtype {
            DType::F32 => f32::from_le_bytes(b.try_into().unwrap()) as f64,
            DType::F64 => f64::from_le_bytes(b.try_into().unwrap()),
            DType::I32 => i32::from_le_bytes(b.try_into().unwrap()) as f64,
            DType::I64 => i64::from_le_bytes(b.try_into().unwrap()) as f64,
            DType::U32 => u32::from_le_bytes(b.try_into().unwrap()) as f64,
            DType::U64 => u64::from_le_bytes(b.try_into().unwrap()) as f64,
            DType::U8 | DType::Bool => b[0] as f64,
        });
    }
    if fortran && shape.len() > 1 {
        data = fortran_to_c(&data, &shape);
    }
    Ok(Array { shape, data, dtype })
}

fn fortran_to_c(data: &[f64], shape: &[usize]) -> Vec<f64> {
    let n = data.len();
    let mut out = vec![0.0; n];
    let nd = shape.len();
    let mut idx = vec![0usize; nd];
    for (c, slot) in out.iter_mut().enumerate() {
        // c-index -> multi-index -> fortran linear index
        let mut rem = c;
        for d in (0..nd).rev() {
            idx[d] = rem % shape[d];
            rem /= shape[d];
        }
        let mut f = 0;
        let mut stride = 1;
        for d in 0..nd {
            f += idx[d] * stride;
            stride *= shape[d];
        }
        *slot = data[f];
    }
    out
}

/// Extracts the text of `'key': value` from a Python dict literal header.
fn header_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat1 = format!("'{key}':");
    let pat2 = format!("\"{key}\":");
    let start = header
        .find(&pat1)
        .map(|i| i + pat1.len())
        .or_else(|| header.find(&pat2).map(|i| i + pat2.len()))?;
    let rest = &header[start..];
    let rest_trim = rest.trim_start();
    let off = rest.len() - rest_trim.len();
    let end = if rest_trim.starts_with('(') {
        rest_trim.find(')')? + 1
    } else {
        rest_trim.find([',', '}']).unwrap_or(rest_trim.len())
    };
    Some(&rest[off..off + end])
}

/// The header of a `.npy` array of `shape` and `dtype`, for writers that
/// stream the values after it (in C order, little-endian).
pub fn write_npy_header(out: &mut impl Write, shape: &[usize], dtype: DType) -> std::io::Result<()> {
    let shape_s = match shape.len() {
        1 => format!("({},)", shape[0]),
        _ => format!(
            "({})",
            shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")
        ),
    };
    let mut header = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}",
        dtype.descr(),
        shape_s
    );
    // Pad so that data starts on a 64-byte boundary, as numpy does.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    out.write_all(b"\x93NUMPY\x01\x00")?;
    out.write_all(&(header.len() as u16).to_le_bytes())?;
    out.write_all(header.as_bytes())?;
    Ok(())
}

/// float32 values as a `.npy` body (after [`write_npy_header`]).
pub fn write_f32_values(out: &mut impl Write, data: &[f32]) -> std::io::Result<()> {
    let mut buf = Vec::with_capacity(data.len() * 4);
    for &v in data {
        buf.extend_from_slice(&v.to_le_bytes());
    }
    out.write_all(&buf)
}

/// Encodes an array as `.npy` (version 1.0) in the given dtype.
pub fn write_npy(out: &mut impl Write, shape: &[usize], data: &[f64], dtype: DType) -> std::io::Result<()> {
    write_npy_header(out, shape, dtype)?;
    let mut buf = Vec::with_capacity(data.len() * dtype.size());
    for &v in data {
        match dtype {
            DType::F32 => buf.extend_from_slice(&(v as f32).to_le_bytes()),
            DType::F64 => buf.extend_from_slice(&v.to_le_bytes()),
            DType::I32 => buf.extend_from_slice(&(v as i32).to_le_bytes()),
            DType::I64 => buf.extend_from_slice(&(v as i64).to_le_bytes()),
            DType::U32 => buf.extend_from_slice(&(v as u32).to_le_bytes()),
            DType::U64 => buf.extend_from_slice(&(v as u64).to_le_bytes()),
            DType::U8 | DType::Bool => buf.push(v as u8),
        }
    }
    out.write_all(&buf)
}

/// Writes f32 data as `.npy` straight from an f32 slice (the common output case,
/// without widening to f64 first).
pub fn write_npy_f32(out: &mut impl Write, shape: &[usize], data: &[f32]) -> std::io::Result<()> {
    write_npy_header(out, shape, DType::F32)?;
    write_f32_values(out, data)
}

/// The most array bytes one `.npz` may hold, inflated.
pub const NPZ_LIMIT: u64 = 1 << 30;

/// Reads every array of an `.npz` archive, keyed by name (without `.npy`).
pub fn read_npz(path: &Path) -> Result<Vec<(String, Array)>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    read_npz_from(file, path)
}

/// Like [`read_npz`] on any seekable reader; `path` is only used in messages.
pub fn read_npz_from(reader: impl Read + Seek, path: &Path) -> Result<Vec<(String, Array)>> {
    read_npz_within(reader, path, NPZ_LIMIT)
}

fn read_npz_within(reader: impl Read + Seek, path: &Path, limit: u64) -> Result<Vec<(String, Array)>> {
    let mut zip = zip::ZipArchive::new(reader)
        .map_err(|e| Error::format(path, format!("not a readable .npz (zip) archive: {e}")))?;
    let mut out = Vec::new();
    // What the archive may inflate to, all entries together: a deflated
    // array of zeros declares gigabytes in a few megabytes of file. SMPL-X
    // files hold about 250 MB of arrays.
    let mut budget = limit;
    for i in 0..zip.len() {
        let mut entry = zip
            .by_index(i)
            .map_err(|e| Error::format(path, format!("zip entry {i}: {e}")))?;
        let name = entry
            .name()
            .map_err(|e| Error::format(path, format!("zip entry {i}: bad name ({e})")))?
            .trim_end_matches(".npy")
            .to_string();
        let too_big = || {
            Error::format(
                path,
                format!(
                    "array '{name}' takes the archive past {} MiB of arrays (a body model holds a few hundred): \
                     not a body model or parameter file odah can read",
                    limit >> 20
                ),
            )
        };
        if entry.size() > budget {
            return Err(too_big());
        }
        // The declared size may lie: read at most one byte past the budget.
        let mut bytes = Vec::with_capacity(entry.size() as usize);
        (&mut entry)
            .take(budget + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| Error::format(path, format!("array '{name}': truncated or corrupt ({e})")))?;
        if bytes.len() as u64 > budget {
            return Err(too_big());
        }
        budget -= bytes.len() as u64;
        let arr = read_npy(&bytes, &name).map_err(|e| Error::format(path, e.to_string()))?;
        out.push((name, arr));
    }
    Ok(out)
}

/// Writes arrays into an `.npz` archive (stored, not compressed: fast and exact).
/// The file appears only when complete: it is written beside the target and renamed.
pub fn write_npz(path: &Path, arrays: &[(&str, &Array)]) -> Result<()> {
    crate::formats::atomic_write(path, |w| {
        let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored)
            .large_file(false);
        for (name, arr) in arrays {
            zip.start_file(format!("{name}.npy"), opts)
                .map_err(std::io::Error::other)?;
            write_npy(&mut zip, &arr.shape, &arr.data, arr.dtype)?;
        }
        let cursor = zip.finish().map_err(std::io::Error::other)?;
        w.write_all(cursor.get_ref())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trip_all_dtypes() {
        for dt in [DType::F32, DType::F64, DType::I32, DType::I64, DType::U32, DType::U8] {
            let data: Vec<f64> = (0..24).map(|i| i as f64).collect();
            let mut buf = Vec::new();
            write_npy(&mut buf, &[2, 3, 4], &data, dt).unwrap();
            let a = read_npy(&buf, "x").unwrap();
            assert_eq!(a.shape, vec![2, 3, 4]);
            assert_eq!(a.data, data);
            assert_eq!(a.dtype, dt);
        }
    }

    #[test]
    fn fortran_order_is_transposed() {
        // numpy: np.asfortranarray(np.arange(6).reshape(2,3)) stores 0,3,1,4,2,5
        let mut buf = Vec::new();
        write_npy(&mut buf, &[2, 3], &[0., 3., 1., 4., 2., 5.], DType::F64).unwrap();
        let s = String::from_utf8_lossy(&buf).replace("'fortran_order': False", "'fortran_order': True ");
        let a = read_npy(s.as_bytes(), "x");
        // replacing changes header text length only by padding, keep byte-exact version:
        let mut b2 = buf.clone();
        let pos = b2.windows(5).position(|w| w == b"False").unwrap();
        b2[pos..pos + 5].copy_from_slice(b"True ");
        let a2 = read_npy(&b2, "x").unwrap();
        assert_eq!(a2.data, vec![0., 1., 2., 3., 4., 5.]);
        drop(a);
    }

    /// A deflated array inflates far past its file: the archive's total is
    /// capped whatever its entries declare, and the cap counts every entry.
    #[test]
    fn an_npz_past_its_limit_is_refused_before_it_is_inflated() {
        let zeros = |n: usize| {
            let mut npy = Vec::new();
            write_npy_header(&mut npy, &[n / 8], DType::F64).unwrap();
            npy.resize(npy.len() + n, 0);
            let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
            let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
            for k in 0..3 {
                zip.start_file(format!("a{k}.npy"), opts).unwrap();
                zip.write_all(&npy).unwrap();
            }
            zip.finish().unwrap().into_inner()
        };
        let mib = 1 << 20;
        // Three 0.4 MiB arrays fit 2 MiB; three 1 MiB ones do not, though each alone would.
        let small = zeros(400_000);
        assert_eq!(
            read_npz_within(std::io::Cursor::new(&small), Path::new("b.npz"), 2 * mib)
                .unwrap()
                .len(),
            3
        );
        let big = zeros(1 << 20);
        assert!(big.len() < 64 * 1024, "the bomb is {} bytes", big.len());
        let e = read_npz_within(std::io::Cursor::new(&big), Path::new("b.npz"), 2 * mib)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("b.npz") && e.contains("array 'a1'") && e.contains("past 2 MiB"),
            "{e}"
        );
    }

    #[test]
    fn truncated_npy_is_an_error() {
        let mut buf = Vec::new();
        write_npy(&mut buf, &[10], &[1.0; 10], DType::F64).unwrap();
        buf.truncate(buf.len() - 3);
        let e = read_npy(&buf, "v_template").unwrap_err().to_string();
        assert!(e.contains("v_template") && e.contains("truncated"), "{e}");
    }
}
