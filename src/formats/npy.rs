//! NumPy `.npy` arrays and `.npz` archives, the container of SMPL / SMPL-X body
//! models and of smplx's reference outputs.
//!
//! Numeric arrays of either byte order (f2/f4/f8, signed and unsigned
//! integers, bool) in C or Fortran order decode to f64 in C order; fixed-width
//! strings (`U`, `S`) decode to text. Anything else (object arrays, which are
//! pickles; complex or structured dtypes) is an error naming the array and the
//! dtype found — but only when that array is asked for: [`Npz`] lists an
//! archive's entries from their headers and reads just the ones a caller needs.

use crate::{Error, Result};
use std::io::{Read, Seek, Write};
use std::path::Path;

/// The element types a numeric array may be stored with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    /// `f2` (IEEE half).
    F16,
    /// `f4`
    F32,
    /// `f8`
    F64,
    /// `i1`
    I8,
    /// `i2`
    I16,
    /// `i4`
    I32,
    /// `i8`
    I64,
    /// `u2`
    U16,
    /// `u4`
    U32,
    /// `u8`
    U64,
    /// `u1`
    U8,
    /// `b1`
    Bool,
}

/// How a header's `descr` stores its elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Element {
    /// A number, big-endian when `.1`.
    Number(DType, bool),
    /// Fixed-width text: `U` (UTF-32, `.1` big-endian) of `.0` characters.
    Unicode(usize, bool),
    /// Fixed-width bytes (`S`) of `.0` bytes.
    Bytes(usize),
}

impl Element {
    fn parse(descr: &str) -> Option<Element> {
        let (order, rest) = match descr.chars().next()? {
            c @ ('<' | '>' | '=' | '|') => (c, &descr[1..]),
            _ => ('|', descr),
        };
        let big = order == '>';
        let kind = rest.chars().next()?;
        let width: usize = rest[kind.len_utf8()..].parse().ok()?;
        let number = |t: DType| (t.size() == width).then_some(Element::Number(t, big && width > 1));
        match kind {
            'f' => [DType::F16, DType::F32, DType::F64].into_iter().find_map(number),
            'i' => [DType::I8, DType::I16, DType::I32, DType::I64]
                .into_iter()
                .find_map(number),
            'u' => [DType::U8, DType::U16, DType::U32, DType::U64]
                .into_iter()
                .find_map(number),
            'b' => number(DType::Bool),
            'U' => Some(Element::Unicode(width, big)),
            'S' => Some(Element::Bytes(width)),
            _ => None,
        }
    }

    fn size(self) -> usize {
        match self {
            Element::Number(t, _) => t.size(),
            Element::Unicode(n, _) => 4 * n,
            Element::Bytes(n) => n,
        }
    }
}

impl DType {
    pub(crate) fn size(self) -> usize {
        match self {
            DType::U8 | DType::I8 | DType::Bool => 1,
            DType::F16 | DType::I16 | DType::U16 => 2,
            DType::F32 | DType::I32 | DType::U32 => 4,
            DType::F64 | DType::I64 | DType::U64 => 8,
        }
    }

    /// The little-endian descr odah writes.
    pub(crate) fn descr(self) -> &'static str {
        match self {
            DType::F16 => "<f2",
            DType::F32 => "<f4",
            DType::F64 => "<f8",
            DType::I8 => "|i1",
            DType::I16 => "<i2",
            DType::I32 => "<i4",
            DType::I64 => "<i8",
            DType::U16 => "<u2",
            DType::U32 => "<u4",
            DType::U64 => "<u8",
            DType::U8 => "|u1",
            DType::Bool => "|b1",
        }
    }

    /// One element from its bytes in file order.
    fn decode(self, b: &[u8], big: bool) -> f64 {
        let mut le = [0u8; 8];
        let n = self.size();
        le[..n].copy_from_slice(b);
        if big {
            le[..n].reverse();
        }
        match self {
            DType::F16 => half_to_f64(u16::from_le_bytes([le[0], le[1]])),
            DType::F32 => f32::from_le_bytes([le[0], le[1], le[2], le[3]]) as f64,
            DType::F64 => f64::from_le_bytes(le),
            DType::I8 => le[0] as i8 as f64,
            DType::I16 => i16::from_le_bytes([le[0], le[1]]) as f64,
            DType::I32 => i32::from_le_bytes([le[0], le[1], le[2], le[3]]) as f64,
            DType::I64 => i64::from_le_bytes(le) as f64,
            DType::U16 => u16::from_le_bytes([le[0], le[1]]) as f64,
            DType::U32 => u32::from_le_bytes([le[0], le[1], le[2], le[3]]) as f64,
            DType::U64 => u64::from_le_bytes(le) as f64,
            DType::U8 | DType::Bool => le[0] as f64,
        }
    }
}

/// IEEE 754 half precision to f64, subnormals, infinities and NaN included.
fn half_to_f64(h: u16) -> f64 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = ((h >> 10) & 0x1f) as i32;
    let frac = (h & 0x3ff) as f64;
    sign * match exp {
        0 => frac * 2f64.powi(-24),
        31 if frac == 0.0 => f64::INFINITY,
        31 => f64::NAN,
        e => (1.0 + frac / 1024.0) * 2f64.powi(e - 15),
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
    /// The dtype the file stored (its byte order is not kept: odah writes
    /// little-endian).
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

/// What a `.npy` header says, before any element is read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// The dtype as the file spells it (`<f4`, `>f8`, `<U13`, `|O`, …).
    pub descr: String,
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
    /// Whether the elements are stored in Fortran (column-major) order.
    pub fortran_order: bool,
    /// Where the elements start, in bytes from the magic.
    pub data_offset: usize,
}

impl Header {
    /// Elements in the array.
    pub fn count(&self) -> usize {
        self.shape.iter().product()
    }
}

/// Reads a `.npy` header from the first bytes of the stream (all of it is
/// not needed: the header is at most its length field past the magic).
pub fn read_header(bytes: &[u8], name: &str) -> Result<Header> {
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
    let descr = descr.trim().trim_matches(|c| c == '\'' || c == '"').to_string();
    let fortran_order = match header_value(header, "fortran_order").map(str::trim) {
        Some("True") => true,
        Some("False") => false,
        _ => return Err(bad(name, "header lacks a valid 'fortran_order'")),
    };
    let shape_s = header_value(header, "shape").ok_or_else(|| bad(name, "header lacks 'shape'"))?;
    // numpy writes a tuple, `()` for a scalar; `'shape': 3` is not a header
    // numpy reads either.
    let shape_s = shape_s
        .trim()
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or_else(|| bad(name, format!("shape '{}' is not a tuple", shape_s.trim())))?;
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
    shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| bad(name, "shape overflows"))?;
    Ok(Header {
        descr,
        shape,
        fortran_order,
        data_offset: hend,
    })
}

/// The element bytes after the header, checked to be all there.
fn body<'a>(bytes: &'a [u8], h: &Header, size: usize, name: &str) -> Result<&'a [u8]> {
    let need = h
        .count()
        .checked_mul(size)
        .ok_or_else(|| bad(name, "shape overflows"))?;
    let body = &bytes[h.data_offset..];
    if body.len() < need {
        return Err(bad(
            name,
            format!(
                "truncated: shape {:?} of {} needs {need} bytes, file has {}",
                h.shape,
                h.descr,
                body.len()
            ),
        ));
    }
    Ok(&body[..need])
}

/// Parses one numeric `.npy` stream. `name` is used in error messages.
pub fn read_npy(bytes: &[u8], name: &str) -> Result<Array> {
    let h = read_header(bytes, name)?;
    let (dtype, big) = match Element::parse(&h.descr) {
        Some(Element::Number(t, big)) => (t, big),
        Some(_) => {
            return Err(bad(
                name,
                format!("dtype '{}' holds text, where numbers are expected", h.descr),
            ))
        }
        None => {
            return Err(bad(
                name,
                format!(
                "dtype '{}' is not supported (expected a number: f2/f4/f8, i1–i8, u1–u8 or b1, either byte order{})",
                h.descr,
                if h.descr.ends_with('O') {
                    "; 'O' is a pickled object array"
                } else {
                    ""
                }
            ),
            ))
        }
    };
    let s = dtype.size();
    let mut data: Vec<f64> = body(bytes, &h, s, name)?
        .chunks_exact(s)
        .map(|b| dtype.decode(b, big))
        .collect();
    if h.fortran_order && h.shape.len() > 1 {
        data = fortran_to_c(&data, &h.shape);
    }
    Ok(Array {
        shape: h.shape,
        data,
        dtype,
    })
}

/// Parses a fixed-width text `.npy` stream (`U` or `S` dtype): its shape and
/// the strings in C order, trailing NULs removed.
pub fn read_npy_strings(bytes: &[u8], name: &str) -> Result<(Vec<usize>, Vec<String>)> {
    let h = read_header(bytes, name)?;
    let el = Element::parse(&h.descr)
        .filter(|e| !matches!(e, Element::Number(..)))
        .ok_or_else(|| {
            bad(
                name,
                format!("dtype '{}' is not text (expected U or S, as numpy stores str)", h.descr),
            )
        })?;
    let size = el.size().max(1);
    let raw = body(bytes, &h, el.size(), name)?;
    let mut out = Vec::with_capacity(h.count());
    for (i, b) in raw.chunks(size).take(h.count()).enumerate() {
        let text = match el {
            Element::Unicode(_, big) => b
                .chunks_exact(4)
                .map(|c| {
                    let c: [u8; 4] = [c[0], c[1], c[2], c[3]];
                    if big {
                        u32::from_be_bytes(c)
                    } else {
                        u32::from_le_bytes(c)
                    }
                })
                .take_while(|&c| c != 0)
                .map(|c| char::from_u32(c).ok_or_else(|| bad(name, format!("element {i}: {c:#x} is not a character"))))
                .collect::<Result<String>>()?,
            _ => {
                let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
                String::from_utf8(b[..end].to_vec()).map_err(|_| bad(name, format!("element {i} is not UTF-8 text")))?
            }
        };
        out.push(text);
    }
    if h.fortran_order && h.shape.len() > 1 {
        let idx: Vec<f64> = (0..out.len()).map(|i| i as f64).collect();
        let order = fortran_to_c(&idx, &h.shape);
        out = order.iter().map(|&i| out[i as usize].clone()).collect();
    }
    Ok((h.shape, out))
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
    write_header_as(out, dtype.descr(), shape, false)
}

/// A `.npy` header with any `descr` as numpy spells it (`>f8`, `<U13`,
/// `|O`, …) and either order: for writers of dtypes odah does not write
/// itself, and for tests that build the files other tools write.
pub fn write_header_as(out: &mut impl Write, descr: &str, shape: &[usize], fortran: bool) -> std::io::Result<()> {
    let shape_s = match shape.len() {
        1 => format!("({},)", shape[0]),
        _ => format!(
            "({})",
            shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")
        ),
    };
    let mut header = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape_s}, }}",
        if fortran { "True" } else { "False" }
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
    out.write_all(&encode_values(data, dtype))
}

/// The elements in `dtype`, little-endian, C order: the bytes after a
/// `.npy` header, and the buffer of a pickled array.
pub(crate) fn encode_values(data: &[f64], dtype: DType) -> Vec<u8> {
    let mut buf = Vec::with_capacity(data.len() * dtype.size());
    for &v in data {
        match dtype {
            DType::F16 => buf.extend_from_slice(&f64_to_half(v).to_le_bytes()),
            DType::I8 => buf.push(v as i8 as u8),
            DType::I16 => buf.extend_from_slice(&(v as i16).to_le_bytes()),
            DType::U16 => buf.extend_from_slice(&(v as u16).to_le_bytes()),
            DType::F32 => buf.extend_from_slice(&(v as f32).to_le_bytes()),
            DType::F64 => buf.extend_from_slice(&v.to_le_bytes()),
            DType::I32 => buf.extend_from_slice(&(v as i32).to_le_bytes()),
            DType::I64 => buf.extend_from_slice(&(v as i64).to_le_bytes()),
            DType::U32 => buf.extend_from_slice(&(v as u32).to_le_bytes()),
            DType::U64 => buf.extend_from_slice(&(v as u64).to_le_bytes()),
            DType::U8 | DType::Bool => buf.push(v as u8),
        }
    }
    buf
}

/// Writes f32 data as `.npy` straight from an f32 slice (the common output case,
/// without widening to f64 first).
pub fn write_npy_f32(out: &mut impl Write, shape: &[usize], data: &[f32]) -> std::io::Result<()> {
    write_npy_header(out, shape, DType::F32)?;
    write_f32_values(out, data)
}

/// The most array bytes one `.npz` may hold, inflated.
pub const NPZ_LIMIT: u64 = 1 << 30;

/// Reads every array of an `.npz` archive, keyed by name (without `.npy`);
/// every entry must be numeric. For files that may hold other entries
/// (body models), open an [`Npz`] and read the arrays needed.
pub fn read_npz(path: &Path) -> Result<Vec<(String, Array)>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    read_npz_from(file, path)
}

/// Like [`read_npz`] on any seekable reader; `path` is only used in messages.
pub fn read_npz_from<R: Read + Seek>(reader: R, path: &Path) -> Result<Vec<(String, Array)>> {
    read_npz_within(reader, path, NPZ_LIMIT)
}

fn read_npz_within<R: Read + Seek>(reader: R, path: &Path, limit: u64) -> Result<Vec<(String, Array)>> {
    let mut npz = Npz::from_reader(reader, path, limit)?;
    let names = npz.names();
    names
        .into_iter()
        .map(|n| {
            let a = npz
                .array(&n)?
                .ok_or_else(|| Error::format(path, format!("array '{n}' vanished")))?;
            Ok((n, a))
        })
        .collect()
}

/// One entry of an archive as its header describes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EntryInfo {
    /// The array's name (the entry's, without `.npy`).
    pub name: String,
    /// Its header, or why it could not be read.
    pub header: std::result::Result<Header, String>,
}

impl EntryInfo {
    /// `name: dtype [shape]` for listings.
    pub fn describe(&self) -> String {
        match &self.header {
            Ok(h) => format!(
                "{} {} {:?}{}",
                self.name,
                h.descr,
                h.shape,
                if h.fortran_order { " (Fortran order)" } else { "" }
            ),
            Err(e) => format!("{} (unreadable header: {e})", self.name),
        }
    }
}

/// An open `.npz` archive whose arrays are read one by one, on request: an
/// entry nobody asks for is never parsed, whatever it holds.
pub struct Npz<R> {
    zip: zip::ZipArchive<R>,
    /// Each entry's array name (without `.npy`), by entry index.
    names: Vec<String>,
    path: std::path::PathBuf,
    /// Array bytes still allowed to be inflated, all reads together.
    budget: u64,
    limit: u64,
}

impl Npz<std::fs::File> {
    /// Opens `path`.
    pub fn open(path: &Path) -> Result<Npz<std::fs::File>> {
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        Npz::from_reader(file, path, NPZ_LIMIT)
    }
}

impl<R: Read + Seek> Npz<R> {
    /// An archive over `reader` that may inflate at most `limit` bytes of
    /// arrays; `path` names it in messages.
    pub fn from_reader(reader: R, path: &Path, limit: u64) -> Result<Npz<R>> {
        let mut zip = zip::ZipArchive::new(reader)
            .map_err(|e| Error::format(path, format!("not a readable .npz (zip) archive: {e}")))?;
        let mut names = Vec::with_capacity(zip.len());
        for i in 0..zip.len() {
            let entry = zip
                .by_index_raw(i)
                .map_err(|e| Error::format(path, format!("zip entry {i}: {e}")))?;
            let name = entry
                .name()
                .map_err(|e| Error::format(path, format!("zip entry {i}: bad name ({e})")))?;
            names.push(name.strip_suffix(".npy").unwrap_or(&name).to_string());
        }
        Ok(Npz {
            zip,
            names,
            path: path.to_path_buf(),
            budget: limit,
            limit,
        })
    }

    /// The arrays' names, in archive order.
    pub fn names(&self) -> Vec<String> {
        self.names.clone()
    }

    /// Every entry with its header (read from the entry's first bytes only).
    pub fn entries(&mut self) -> Result<Vec<EntryInfo>> {
        let names = self.names();
        let mut out = Vec::with_capacity(names.len());
        for name in names {
            let header = self.header_of(&name)?.unwrap_or_else(|| Err("vanished".into()));
            out.push(EntryInfo { name, header });
        }
        Ok(out)
    }

    /// The header of `name` (none when absent), read from the entry's first
    /// bytes only.
    pub fn header(&mut self, name: &str) -> Result<Option<Header>> {
        let path = self.path.clone();
        match self.header_of(name)? {
            None => Ok(None),
            Some(h) => h.map(Some).map_err(|e| Error::format(&path, e)),
        }
    }

    /// The header of `name`, or why it cannot be read as one.
    fn header_of(&mut self, name: &str) -> Result<Option<std::result::Result<Header, String>>> {
        let path = self.path.clone();
        let Some(entry) = self.entry(name)? else {
            return Ok(None);
        };
        // A header is at most 64 KiB past its length field (version 1) or
        // what its 32-bit length says; body model headers are < 200 bytes.
        let mut head = Vec::new();
        entry
            .take(65_536 + 12)
            .read_to_end(&mut head)
            .map_err(|e| Error::format(&path, format!("array '{name}': truncated or corrupt ({e})")))?;
        Ok(Some(read_header(&head, name).map_err(|e| e.to_string())))
    }

    /// The entry holding `name`, or none when the archive lacks it.
    fn entry(&mut self, name: &str) -> Result<Option<zip::read::ZipFile<'_, R>>> {
        let Some(i) = self.names.iter().position(|n| n == name) else {
            return Ok(None);
        };
        let path = &self.path;
        self.zip
            .by_index(i)
            .map(Some)
            .map_err(|e| Error::format(path, format!("array '{name}': {e}")))
    }

    /// The raw `.npy` bytes of `name` (none when absent), within the budget.
    fn bytes(&mut self, name: &str) -> Result<Option<Vec<u8>>> {
        let (path, budget, limit) = (self.path.clone(), self.budget, self.limit);
        let too_big = || {
            Error::format(
                &path,
                format!(
                    "array '{name}' takes the archive past {} MiB of arrays (a body model holds a few hundred): \
                     not a body model or parameter file odah can read",
                    limit >> 20
                ),
            )
        };
        let Some(mut entry) = self.entry(name)? else {
            return Ok(None);
        };
        if entry.size() > budget {
            return Err(too_big());
        }
        // The declared size bounds the read: the zip reader refuses an entry
        // that inflates past it, the lie a zip bomb would tell
        // (`an_entry_that_lies_about_its_size_is_an_error`).
        let mut bytes = Vec::with_capacity(entry.size() as usize);
        entry
            .read_to_end(&mut bytes)
            .map_err(|e| Error::format(&path, format!("array '{name}': truncated or corrupt ({e})")))?;
        drop(entry);
        self.budget -= bytes.len() as u64;
        Ok(Some(bytes))
    }

    /// The numeric array `name`, or none when the archive lacks it.
    pub fn array(&mut self, name: &str) -> Result<Option<Array>> {
        let path = self.path.clone();
        match self.bytes(name)? {
            None => Ok(None),
            Some(b) => read_npy(&b, name)
                .map(Some)
                .map_err(|e| Error::format(&path, e.to_string())),
        }
    }

    /// The text array `name` (shape and strings), or none when absent.
    pub fn strings(&mut self, name: &str) -> Result<Option<(Vec<usize>, Vec<String>)>> {
        let path = self.path.clone();
        match self.bytes(name)? {
            None => Ok(None),
            Some(b) => read_npy_strings(&b, name)
                .map(Some)
                .map_err(|e| Error::format(&path, e.to_string())),
        }
    }
}

/// f64 to IEEE half through f32, rounding to nearest even (for writing
/// test data; a value between two halves may round twice).
fn f64_to_half(v: f64) -> u16 {
    let x = (v as f32).to_bits();
    let sign = ((x >> 16) & 0x8000) as u16;
    let exp = ((x >> 23) & 0xff) as i32;
    let mant = x & 0x7f_ffff;
    if exp == 0xff {
        return sign | 0x7c00 | if mant != 0 { 0x200 } else { 0 };
    }
    let e = exp - 127 + 15;
    if e >= 0x1f {
        return sign | 0x7c00;
    }
    let round = |value: u32, rem: u32, mid: u32| {
        if rem > mid || (rem == mid && value & 1 == 1) {
            value + 1
        } else {
            value
        }
    };
    if e <= 0 {
        if e < -10 {
            return sign;
        }
        let m = mant | 0x80_0000;
        let shift = (14 - e) as u32;
        return sign | round(m >> shift, m & ((1 << shift) - 1), 1 << (shift - 1)) as u16;
    }
    sign | round(((e as u32) << 10) | (mant >> 13), mant & 0x1fff, 0x1000) as u16
}

/// Writes arrays into an `.npz` archive (stored, not compressed: fast and exact).
/// The file appears only when complete: it is written beside the target and renamed.
pub fn write_npz(path: &Path, arrays: &[(&str, &Array)]) -> Result<()> {
    write_npz_with_text(path, arrays, None)
}

/// [`write_npz`] with one text array after the numeric ones (as numpy
/// stores a list of str: `<U` of the longest, UTF-32, NUL-padded).
pub fn write_npz_with_text(path: &Path, arrays: &[(&str, &Array)], text: Option<(&str, &[String])>) -> Result<()> {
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
        if let Some((name, strings)) = text {
            zip.start_file(format!("{name}.npy"), opts)
                .map_err(std::io::Error::other)?;
            write_npy_strings(&mut zip, strings)?;
        }
        let cursor = zip.finish().map_err(std::io::Error::other)?;
        w.write_all(cursor.get_ref())
    })
}

/// A 1-D text array as `.npy` (`<U` of the longest string, as numpy).
pub fn write_npy_strings(out: &mut impl Write, strings: &[String]) -> std::io::Result<()> {
    let width = strings.iter().map(|s| s.chars().count()).max().unwrap_or(0).max(1);
    write_header_as(out, &format!("<U{width}"), &[strings.len()], false)?;
    let mut buf = Vec::with_capacity(strings.len() * width * 4);
    for s in strings {
        let n = s.chars().count();
        for c in s.chars() {
            buf.extend_from_slice(&(c as u32).to_le_bytes());
        }
        buf.resize(buf.len() + 4 * (width - n), 0);
    }
    out.write_all(&buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `.npy` stream with any descr and raw element bytes, as numpy
    /// would write it.
    pub(crate) fn raw_npy(descr: &str, shape: &[usize], fortran: bool, body: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        write_header_as(&mut out, descr, shape, fortran).unwrap();
        out.extend_from_slice(body);
        out
    }

    /// An archive of `entries` (name, bytes), each stored with `method`.
    fn zipped(entries: &[(&str, &[u8])], method: zip::CompressionMethod) -> Vec<u8> {
        let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        let opts = zip::write::SimpleFileOptions::default().compression_method(method);
        for (name, bytes) in entries {
            zip.start_file(*name, opts).unwrap();
            zip.write_all(bytes).unwrap();
        }
        zip.finish().unwrap().into_inner()
    }

    #[test]
    fn big_endian_arrays_read_as_their_values() {
        let vals = [1.5f64, -2.25, 1e300];
        let be: Vec<u8> = vals.iter().flat_map(|v| v.to_be_bytes()).collect();
        assert_eq!(read_npy(&raw_npy(">f8", &[3], false, &be), "x").unwrap().data, vals);
        let be32: Vec<u8> = [7i32, -9].iter().flat_map(|v| v.to_be_bytes()).collect();
        assert_eq!(
            read_npy(&raw_npy(">i4", &[2], false, &be32), "x").unwrap().data,
            [7.0, -9.0]
        );
        let be16: Vec<u8> = [0x3c00u16, 0xc000].iter().flat_map(|v| v.to_be_bytes()).collect();
        assert_eq!(
            read_npy(&raw_npy(">f2", &[2], false, &be16), "x").unwrap().data,
            [1.0, -2.0]
        );
    }

    #[test]
    fn odd_descrs_are_refused_not_panicked_on() {
        for d in [
            "",
            "<",
            ">",
            "|",
            "<é4",
            "é",
            "<f",
            "<f99999999999999999999",
            "<x4",
            "O",
        ] {
            assert!(Element::parse(d).is_none(), "{d:?}");
            let e = read_npy(&raw_npy(d, &[1], false, &[0; 8]), "x");
            assert!(e.is_err(), "{d:?} read as an array");
        }
    }

    #[test]
    fn half_floats_decode_exactly() {
        // numpy: np.array([1, -2, 65504, 2**-24, 2**-14, inf], dtype='<f2').view('<u2')
        let bits = [0x3c00u16, 0xc000, 0x7bff, 0x0001, 0x0400, 0x7c00];
        let want = [1.0, -2.0, 65504.0, 2f64.powi(-24), 2f64.powi(-14), f64::INFINITY];
        let le: Vec<u8> = bits.iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(read_npy(&raw_npy("<f2", &[6], false, &le), "x").unwrap().data, want);
        assert!(half_to_f64(0x7e00).is_nan());
        for (&b, &w) in bits.iter().zip(&want) {
            assert_eq!(f64_to_half(w), b, "{w}");
        }
    }

    /// Every half round-trips through f64, and a value between two halves
    /// rounds to the nearer, to the even one at the midpoint: the writer of
    /// f2 arrays checked against the reader over all 65,536 bit patterns.
    #[test]
    fn halves_are_written_to_the_nearest_even_over_every_bit_pattern() {
        for h in 0..=u16::MAX {
            let v = half_to_f64(h);
            if v.is_nan() {
                assert_eq!(f64_to_half(v) & 0x7fff, 0x7e00, "{h:#06x}: a quiet NaN");
                continue;
            }
            assert_eq!(f64_to_half(v), h, "{h:#06x} = {v}");
            let mag = h & 0x7fff;
            if mag >= 0x7bff {
                continue; // the largest finite half and infinity: no next half
            }
            let next = half_to_f64(h + 1);
            let mid = 0.5 * (v + next); // exact: both are halves, far from f64's limits
            let even = if h & 1 == 0 { h } else { h + 1 };
            assert_eq!(f64_to_half(mid), even, "midpoint of {h:#06x} and the next");
            let above = mid + (next - v) / 64.0;
            let below = mid - (next - v) / 64.0;
            assert_eq!(f64_to_half(above), h + 1, "just above the midpoint of {h:#06x}");
            assert_eq!(f64_to_half(below), h, "just below the midpoint of {h:#06x}");
        }
        // Past the largest half (65504) by half a step or more: infinity; a
        // magnitude below half the smallest subnormal: zero, signed.
        assert_eq!(f64_to_half(65_519.0), 0x7bff);
        assert_eq!(f64_to_half(65_520.0), 0x7c00);
        assert_eq!(f64_to_half(-1e10), 0xfc00);
        assert_eq!(f64_to_half(2f64.powi(-25)), 0x0000, "a tie rounds to even: zero");
        assert_eq!(f64_to_half(2f64.powi(-25) * 1.5), 0x0001);
        assert_eq!(f64_to_half(-2f64.powi(-26)), 0x8000);
        assert_eq!(f64_to_half(-f64::INFINITY), 0xfc00);
    }

    #[test]
    fn text_arrays_read_as_strings() {
        // numpy: np.array(['pelvis', 'left_hip']) is '<U8', UTF-32 padded with NULs
        let mut u = Vec::new();
        for w in ["pelvis", "left_hip"] {
            let mut cs: Vec<u32> = w.chars().map(|c| c as u32).collect();
            cs.resize(8, 0);
            u.extend(cs.iter().flat_map(|c| c.to_le_bytes()));
        }
        let (shape, names) = read_npy_strings(&raw_npy("<U8", &[2], false, &u), "n").unwrap();
        assert_eq!(
            (shape, names),
            (vec![2], vec!["pelvis".to_string(), "left_hip".to_string()])
        );
        let (_, b) = read_npy_strings(&raw_npy("|S4", &[2], false, b"ab\0\0wxyz"), "n").unwrap();
        assert_eq!(b, ["ab", "wxyz"]);
        // Text where numbers are expected, and an object array, are named errors.
        let e = read_npy(&raw_npy("<U8", &[2], false, &u), "joint_names")
            .unwrap_err()
            .to_string();
        assert!(e.contains("'joint_names'") && e.contains("text"), "{e}");
        let e = read_npy(&raw_npy("|O", &[1], false, b"\x80\x02N."), "meta")
            .unwrap_err()
            .to_string();
        assert!(e.contains("'meta'") && e.contains("pickled object"), "{e}");
    }

    #[test]
    fn npy_round_trip_all_dtypes() {
        for dt in [
            DType::F16,
            DType::F32,
            DType::F64,
            DType::I8,
            DType::I16,
            DType::I32,
            DType::I64,
            DType::U16,
            DType::U32,
            DType::U64,
            DType::U8,
            DType::Bool,
        ] {
            let data: Vec<f64> = (0..24)
                .map(|i| if dt == DType::Bool { (i % 2) as f64 } else { i as f64 })
                .collect();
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
        let body: Vec<u8> = [0., 3., 1., 4., 2., 5.]
            .iter()
            .flat_map(|v: &f64| v.to_le_bytes())
            .collect();
        let a = read_npy(&raw_npy("<f8", &[2, 3], true, &body), "x").unwrap();
        assert_eq!((a.shape, a.data), (vec![2, 3], vec![0., 1., 2., 3., 4., 5.]));
        // Three axes: element (i, j, k) sits at i + 2j + 6k in the file.
        let f: Vec<f64> = (0..24)
            .map(|n| ((n % 2) * 100 + (n / 2 % 3) * 10 + n / 6) as f64)
            .collect();
        let body: Vec<u8> = f.iter().flat_map(|v| v.to_le_bytes()).collect();
        let a = read_npy(&raw_npy("<f8", &[2, 3, 4], true, &body), "x").unwrap();
        let c: Vec<f64> = (0..24)
            .map(|n| ((n / 12) * 100 + (n / 4 % 3) * 10 + n % 4) as f64)
            .collect();
        assert_eq!(a.data, c);
    }

    /// Text arrays of two axes, as numpy stores `np.array([[...], [...]])`
    /// (C order) and its `np.asfortranarray`.
    #[test]
    fn text_arrays_of_two_axes_read_in_c_order() {
        let utf32 = |words: &[&str]| -> Vec<u8> {
            words
                .iter()
                .flat_map(|w| {
                    let mut cs: Vec<u32> = w.chars().map(|c| c as u32).collect();
                    cs.resize(2, 0);
                    cs.into_iter().flat_map(|c| c.to_le_bytes())
                })
                .collect()
        };
        let c = ["a", "b", "c", "d", "e", "f"];
        let (shape, got) = read_npy_strings(&raw_npy("<U2", &[2, 3], false, &utf32(&c)), "n").unwrap();
        assert_eq!((shape, got), (vec![2, 3], c.map(String::from).to_vec()));
        let fortran = ["a", "d", "b", "e", "c", "f"];
        let (_, got) = read_npy_strings(&raw_npy("<U2", &[2, 3], true, &utf32(&fortran)), "n").unwrap();
        assert_eq!(got, c);
        let (_, got) = read_npy_strings(&raw_npy("<U2", &[3], true, &utf32(&c[..3])), "n").unwrap();
        assert_eq!(got, ["a", "b", "c"]);
    }

    /// The header bytes numpy 2.4 writes for these arrays (`np.save`), which
    /// odah's writer matches: the dict, spaces to a 64-byte boundary, `\n`.
    #[test]
    fn headers_are_numpys_to_the_byte() {
        let numpy = |dict: &str| {
            let mut h = b"\x93NUMPY\x01\x00v\x00".to_vec();
            h.extend_from_slice(dict.as_bytes());
            h.resize(127, b' ');
            h.push(b'\n');
            h
        };
        for (shape, dtype, dict) in [
            (
                vec![3],
                DType::F64,
                "{'descr': '<f8', 'fortran_order': False, 'shape': (3,), }",
            ),
            (
                vec![2, 3],
                DType::F32,
                "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }",
            ),
            (
                vec![],
                DType::F64,
                "{'descr': '<f8', 'fortran_order': False, 'shape': (), }",
            ),
            (
                vec![0],
                DType::U8,
                "{'descr': '|u1', 'fortran_order': False, 'shape': (0,), }",
            ),
            (
                vec![1, 2, 3],
                DType::I64,
                "{'descr': '<i8', 'fortran_order': False, 'shape': (1, 2, 3), }",
            ),
            (
                vec![2],
                DType::Bool,
                "{'descr': '|b1', 'fortran_order': False, 'shape': (2,), }",
            ),
        ] {
            let mut h = Vec::new();
            write_npy_header(&mut h, &shape, dtype).unwrap();
            assert_eq!(
                String::from_utf8_lossy(&h),
                String::from_utf8_lossy(&numpy(dict)),
                "{shape:?}"
            );
        }
        // A longer header pads to the next boundary, never past it.
        let mut shape = vec![0];
        shape.extend([123_456_789; 7]);
        let mut h = Vec::new();
        write_npy_header(&mut h, &shape, DType::F64).unwrap();
        assert_eq!(h.len(), 192);
        assert_eq!(read_header(&h, "x").unwrap().data_offset, 192);
        let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        let dict = format!(
            "{{'descr': '<f8', 'fortran_order': False, 'shape': ({}), }}",
            dims.join(", ")
        );
        assert_eq!(&h[10..10 + dict.len()], dict.as_bytes());
        assert!(h[10 + dict.len()..191].iter().all(|&c| c == b' ') && h[191] == b'\n');
    }

    /// Headers other writers produce: version 2 (a header past 64 KiB),
    /// double-quoted keys, a version-1 header of the largest length; and the
    /// smallest streams that are still headers.
    #[test]
    fn headers_of_version_2_and_double_quoted_keys_read() {
        let dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }\n";
        let body: Vec<u8> = [1.5f64, -2.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        let mut v2 = b"\x93NUMPY\x02\x00".to_vec();
        v2.extend_from_slice(&(dict.len() as u32).to_le_bytes());
        v2.extend_from_slice(dict.as_bytes());
        v2.extend_from_slice(&body);
        let a = read_npy(&v2, "x").unwrap();
        assert_eq!((a.shape, a.data), (vec![2], vec![1.5, -2.0]));
        let e = |b: &[u8]| read_header(b, "x").unwrap_err().to_string();
        assert!(
            e(&v2[..12]).ends_with("array 'x': truncated header"),
            "{}",
            e(&v2[..12])
        );
        assert!(
            e(&v2[..11]).ends_with("array 'x': truncated header"),
            "{}",
            e(&v2[..11])
        );
        let mut v2_empty = v2[..8].to_vec();
        v2_empty.extend_from_slice(&[0; 4]);
        assert!(e(&v2_empty).ends_with("header lacks 'descr'"), "{}", e(&v2_empty));
        // Ten bytes of version 1 are a header, empty: no magic is missing.
        let e10 = e(b"\x93NUMPY\x01\x00\x00\x00");
        assert!(e10.ends_with("array 'x': header lacks 'descr'"), "{e10}");
        let e9 = e(b"\x93NUMPY\x01\x00\x00");
        assert!(e9.contains("missing \\x93NUMPY magic"), "{e9}");
        let quoted = "{\"descr\": \"<f8\", \"fortran_order\": False, \"shape\": (2,)}\n";
        let mut q = b"\x93NUMPY\x01\x00".to_vec();
        q.extend_from_slice(&(quoted.len() as u16).to_le_bytes());
        q.extend_from_slice(quoted.as_bytes());
        q.extend_from_slice(&body);
        assert_eq!(read_npy(&q, "x").unwrap().data, [1.5, -2.0]);
        let mut bare = raw_npy("<f8", &[2], false, &body);
        let at = bare.windows(4).position(|w| w == b"(2,)").unwrap();
        bare[at..at + 4].copy_from_slice(b"2   ");
        assert!(e(&bare).ends_with("shape '2' is not a tuple"), "{}", e(&bare));
        // The largest version-1 header, read from its entry's first bytes.
        let mut big = b"\x93NUMPY\x01\x00\xff\xff".to_vec();
        big.extend_from_slice(dict.trim_end().as_bytes());
        big.resize(10 + 65_534, b' ');
        big.push(b'\n');
        big.extend_from_slice(&body);
        let archive = zipped(&[("big.npy", &big)], zip::CompressionMethod::default());
        let mut npz = Npz::from_reader(std::io::Cursor::new(archive), Path::new("h.npz"), NPZ_LIMIT).unwrap();
        let h = npz.header("big").unwrap().unwrap();
        assert_eq!((h.shape, h.data_offset), (vec![2], 65_545));
        assert_eq!(npz.array("big").unwrap().unwrap().data, [1.5, -2.0]);
    }

    #[test]
    fn f32_writers_and_npz_files_read_back() {
        let mut buf = Vec::new();
        write_npy_f32(&mut buf, &[2, 2], &[1.5, -0.25, 3.0, f32::MAX]).unwrap();
        let a = read_npy(&buf, "x").unwrap();
        assert_eq!((a.shape, a.dtype), (vec![2, 2], DType::F32));
        assert_eq!(a.data, [1.5, -0.25, 3.0, f32::MAX as f64]);
        let dir = std::env::temp_dir().join(format!("odah-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.npz");
        let (x, y) = (
            Array::new(vec![3], vec![1.0, 2.0, 3.0], DType::F64),
            Array::new(vec![1, 2], vec![1.0, 0.0], DType::Bool),
        );
        write_npz(&path, &[("x", &x), ("y", &y)]).unwrap();
        let want = vec![("x".to_string(), x), ("y".to_string(), y)];
        assert_eq!(read_npz(&path).unwrap(), want);
        let file = std::fs::File::open(&path).unwrap();
        assert_eq!(read_npz_from(file, &path).unwrap(), want);
        std::fs::remove_dir_all(&dir).ok();
    }

    /// An entry whose zip headers claim fewer bytes than it inflates to is
    /// an error, not read to its end: the budget checks the declared size.
    #[test]
    fn an_entry_that_lies_about_its_size_is_an_error() {
        let mut npy = Vec::new();
        write_npy_header(&mut npy, &[1 << 17], DType::F64).unwrap();
        npy.resize(npy.len() + (1 << 20), 0);
        let mut archive = zipped(&[("a.npy", &npy)], zip::CompressionMethod::Deflated);
        // The uncompressed size: local header offset 22, central directory 24.
        let truth = (npy.len() as u32).to_le_bytes();
        let sites: Vec<usize> = archive
            .windows(4)
            .enumerate()
            .filter(|(_, w)| *w == truth)
            .map(|(i, _)| i)
            .collect();
        assert_eq!(sites.len(), 2, "the size is in both headers");
        for i in sites {
            archive[i..i + 4].copy_from_slice(&100u32.to_le_bytes());
        }
        let e = read_npz_within(std::io::Cursor::new(&archive), Path::new("l.npz"), 4096)
            .unwrap_err()
            .to_string();
        assert!(e.contains("l.npz: array 'a': truncated or corrupt"), "{e}");
    }

    /// An entry exactly the size of what the budget has left is read; one
    /// byte more is not.
    #[test]
    fn an_entry_the_size_of_the_budget_fits_it() {
        let mut npy = Vec::new();
        write_npy(&mut npy, &[4], &[1.0; 4], DType::F64).unwrap();
        let archive = zipped(&[("a.npy", &npy)], zip::CompressionMethod::default());
        let read = |limit: usize| read_npz_within(std::io::Cursor::new(&archive), Path::new("l.npz"), limit as u64);
        assert_eq!(read(npy.len()).unwrap()[0].1.data, [1.0; 4]);
        let e = read(npy.len() - 1).unwrap_err().to_string();
        assert!(e.contains("array 'a' takes the archive past"), "{e}");
    }

    /// A deflated array inflates far past its file: the archive's total is
    /// capped whatever its entries declare, and the cap counts every entry.
    #[test]
    fn an_npz_past_its_limit_is_refused_before_it_is_inflated() {
        let zeros = |n: usize| {
            let mut npy = Vec::new();
            write_npy_header(&mut npy, &[n / 8], DType::F64).unwrap();
            npy.resize(npy.len() + n, 0);
            let entries = [("a0.npy", &npy[..]), ("a1.npy", &npy), ("a2.npy", &npy)];
            zipped(&entries, zip::CompressionMethod::Deflated)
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
