//! Readers and writers for the file formats people already use. Every reader
//! reports errors with the file and the line, element or array involved.

pub mod mot;
pub mod npy;
pub mod osim;
pub mod pickle;
pub mod trc;

use crate::{Error, Result};
use std::io::Write;
use std::path::{Component, Path, PathBuf};

/// `path` as seen from the folder `base`, so that files naming other files
/// (fit.json naming its model and motions, selection.json its trials) stay
/// valid when a dataset is moved, and two runs into different folders write
/// the same bytes. Falls back to `path` as given when either side cannot be
/// resolved (it does not exist) or they share no root.
pub fn relative_to(path: &Path, base: &Path) -> PathBuf {
    let (Ok(p), Ok(b)) = (std::fs::canonicalize(path), std::fs::canonicalize(base)) else {
        return path.to_path_buf();
    };
    let (pc, bc): (Vec<Component>, Vec<Component>) = (p.components().collect(), b.components().collect());
    let common = pc.iter().zip(&bc).take_while(|(a, b)| a == b).count();
    if common == 0 {
        return p;
    }
    let mut r = PathBuf::new();
    for _ in common..bc.len() {
        r.push("..");
    }
    for c in &pc[common..] {
        r.push(c);
    }
    r
}

/// Resolves a path a file names relative to that file's folder (absolute
/// paths pass through).
pub fn resolve_from(base: &Path, named: &str) -> PathBuf {
    let p = Path::new(named);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

/// Writes a file so that it either appears complete or not at all: the content
/// goes to a temporary file in the same directory, which is renamed over the
/// target only after `fill` succeeded and the data is flushed. On error the
/// temporary file is removed, so no half-written output is left behind.
pub fn atomic_write(
    path: &Path,
    fill: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let fname = path
        .file_name()
        .ok_or_else(|| Error::Invalid(format!("output path '{}' has no file name", path.display())))?;
    // Unique per process and call, so concurrent writers of one target never
    // share a temporary file; the last rename wins with a complete file.
    static SEQ: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let seq = SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = dir.join(format!(".{}.tmp{}-{seq}", fname.to_string_lossy(), std::process::id()));
    let result = (|| {
        let f = std::fs::File::create(&tmp)?;
        let mut w = std::io::BufWriter::new(f);
        fill(&mut w)?;
        w.flush()?;
        w.get_ref().sync_all()?;
        Ok(())
    })();
    match result {
        Ok(()) => std::fs::rename(&tmp, path).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            Error::io(path, e)
        }),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(Error::io(path, e))
        }
    }
}
