//! Readers and writers for the file formats people already use. Every reader
//! reports errors with the file and the line, element or array involved.

pub mod mot;
pub mod npy;
pub mod osim;
pub mod pickle;
pub mod trc;

use crate::{Error, Result};
use std::io::Write;
use std::path::Path;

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
