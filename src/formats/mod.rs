//! Readers and writers for the file formats people already use. Every reader
//! reports errors with the file and the line, element or array involved.

pub mod mot;
pub mod npy;
pub mod osim;
pub mod pickle;
pub(crate) mod setup_xml;
pub mod trc;

use crate::{Error, Result};
use std::io::Write;
use std::path::{Component, Path, PathBuf};

/// Creates the folder an output goes into. OpenSim 4.6 does not (its IK
/// tool then silently fails to write the .mot while reporting success);
/// odah creates it, and any failure is an error naming the folder.
pub fn ensure_parent(path: &Path) -> Result<()> {
    match path.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(dir) if !dir.is_dir() => std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e)),
        _ => Ok(()),
    }
}

/// Writes `value` as pretty JSON to `path` (atomically, its folder made),
/// for the stage reports.
pub fn write_json<T: serde::Serialize>(value: &T, path: &Path) -> Result<()> {
    let json = serde_json::to_string_pretty(value).map_err(|e| Error::Invalid(e.to_string()))?;
    ensure_parent(path)?;
    atomic_write(path, |w| w.write_all(json.as_bytes()))
}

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

/// Whether `name` is one plain file or folder name: not empty, not `.` or
/// `..`, no separator. Names read back from a dataset (job ids, trial and
/// subject names) become parts of output paths; anything else could reach
/// outside the dataset.
pub fn plain_name(name: &str) -> bool {
    !name.is_empty() && name != "." && name != ".." && !name.contains(['/', '\\', '\0'])
}

/// Whether `p` is a relative path that stays below its base: only plain
/// components, so joining it to a dataset folder can never leave that folder
/// (no root, no `..`, not empty).
pub fn stays_inside(p: &Path) -> bool {
    p.components().next().is_some()
        && p.components()
            .all(|c| matches!(c, Component::Normal(n) if n.to_str().is_some_and(plain_name)))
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
        Ok(()) if staging(|s| s.push((tmp.clone(), path.to_path_buf()))) => Ok(()),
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

thread_local! {
    /// The files [`all_or_nothing`] holds back: (temporary, target).
    static STAGED: std::cell::RefCell<Option<Vec<(PathBuf, PathBuf)>>> = const { std::cell::RefCell::new(None) };
}

/// Runs `f` on the staging list if one is open; false if none is.
fn staging(f: impl FnOnce(&mut Vec<(PathBuf, PathBuf)>)) -> bool {
    STAGED.with(|s| s.borrow_mut().as_mut().map(f).is_some())
}

/// Runs a command whose outputs must appear together or not at all: every
/// [`atomic_write`] inside `run` leaves its complete temporary file in place,
/// and only when `run` succeeds are they all renamed over their targets. A
/// command that wrote its main output and then failed on a second one (a
/// report in a missing folder, say) would otherwise leave the first behind,
/// or replace a good file from an earlier run. Not for commands that read
/// back what they wrote.
pub fn all_or_nothing<T>(run: impl FnOnce() -> Result<T>) -> Result<T> {
    let outer = STAGED.with(|s| s.borrow_mut().replace(Vec::new()));
    let result = run();
    let staged = STAGED
        .with(|s| std::mem::replace(&mut *s.borrow_mut(), outer))
        .unwrap_or_default();
    let discard = |from: usize| {
        for (tmp, _) in &staged[from..] {
            let _ = std::fs::remove_file(tmp);
        }
    };
    let value = match result {
        Ok(v) => v,
        Err(e) => {
            discard(0);
            return Err(e);
        }
    };
    // A folder in a target's place fails the rename: find it before any rename.
    if let Some((_, path)) = staged.iter().find(|(_, p)| p.is_dir()) {
        discard(0);
        return Err(Error::Invalid(format!(
            "output '{}' is a folder; name a file",
            path.display()
        )));
    }
    for (i, (tmp, path)) in staged.iter().enumerate() {
        if let Err(e) = std::fs::rename(tmp, path) {
            discard(i);
            return Err(Error::io(path, e));
        }
    }
    Ok(value)
}
