//! The dataset's bookkeeping: per-job markers (what a finished job wrote)
//! and the manifest (every file of the dataset with its size and SHA-256).

use super::{Plan, Shard, STATE};
use crate::formats::atomic_write;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Read;
use std::path::{Path, PathBuf};

/// One file, by its path relative to the dataset folder (`/`-separated).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileEntry {
    /// Relative path.
    pub path: String,
    /// Size.
    pub bytes: u64,
    /// SHA-256, lower-case hex.
    pub sha256: String,
}

/// SHA-256 of a file, hex.
pub fn sha256_file(path: &Path) -> Result<(u64, String)> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut n = 0u64;
    loop {
        let k = f.read(&mut buf).map_err(|e| Error::io(path, e))?;
        if k == 0 {
            break;
        }
        h.update(&buf[..k]);
        n += k as u64;
    }
    let d = h.finalize();
    Ok((n, d.iter().map(|b| format!("{b:02x}")).collect()))
}

fn rel_string(p: &Path) -> String {
    p.components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("/")
}

/// Whether `name` matches `glob`, where `*` stands for any run of characters.
pub fn glob_match(glob: &str, name: &str) -> bool {
    let parts: Vec<&str> = glob.split('*').collect();
    if parts.len() == 1 {
        return glob == name;
    }
    let (first, last) = (parts[0], parts[parts.len() - 1]);
    if !name.starts_with(first) || name.len() < first.len() + last.len() || !name.ends_with(last) {
        return false;
    }
    let mut rest = &name[first.len()..name.len() - last.len()];
    for p in &parts[1..parts.len() - 1] {
        match rest.find(p) {
            Some(i) => rest = &rest[i + p.len()..],
            None => return false,
        }
    }
    true
}

/// The entries of a folder an owned pattern (`dir/prefix*suffix`) names.
fn pattern_matches(dir: &Path, glob: &str, temporaries: bool) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = rd
        .flatten()
        .filter(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            // A killed writer's temporaries: `.name.tmp…` (atomic_write) and
            // `name.part` (ffmpeg's output before its rename).
            let temp_of = n
                .strip_prefix('.')
                .and_then(|m| m.split(".tmp").next())
                .or_else(|| n.strip_suffix(".part"));
            let finished = !n.starts_with('.') && !n.ends_with(".part") && glob_match(glob, &n);
            finished || (temporaries && temp_of.is_some_and(|b| glob_match(glob, b)))
        })
        .map(|e| e.path())
        .collect();
    v.sort();
    v
}

/// The existing folders the parent of an owned path names, where a `*` in
/// any part matches a run of characters in a folder's name (the render jobs
/// own `video/*/setup<S>`: one set-up's folder in every trial's). With
/// `refuse_links`, a symbolic link on the way is an error, so that a removal
/// never reaches outside the dataset; the owned entry itself may be a link.
fn owned_parents(out: &Path, owned: &Path, refuse_links: bool) -> Result<Vec<PathBuf>> {
    let mut dirs = vec![out.to_path_buf()];
    for c in owned.parent().into_iter().flat_map(Path::components) {
        let part = c.as_os_str().to_string_lossy().into_owned();
        let mut next = Vec::new();
        for d in &dirs {
            let candidates = if part.contains('*') {
                pattern_matches(d, &part, false)
            } else {
                vec![d.join(&part)]
            };
            for p in candidates {
                let Ok(md) = std::fs::symlink_metadata(&p) else {
                    continue;
                };
                if md.file_type().is_symlink() && refuse_links {
                    return Err(Error::Invalid(format!(
                        "{} is a symbolic link: odah removes and writes only inside the dataset; \
                         replace the link with a folder",
                        p.display()
                    )));
                }
                if p.is_dir() {
                    next.push(p);
                }
            }
        }
        dirs = next;
    }
    Ok(dirs)
}

/// The existing entries an owned path names: in every folder its parent
/// matches, the entry of its last part, or those its `*` pattern matches
/// (with `temporaries`, also a killed writer's leftovers of them).
fn owned_entries(out: &Path, owned: &Path, temporaries: bool, refuse_links: bool) -> Result<Vec<PathBuf>> {
    let last = owned
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut v = Vec::new();
    for dir in owned_parents(out, owned, refuse_links)? {
        if last.contains('*') {
            v.extend(pattern_matches(&dir, &last, temporaries));
        } else {
            v.push(dir.join(&last));
        }
    }
    Ok(v)
}

/// Every file under `owned` (a file or folder relative to `out`; `*` in any
/// of its parts matches a run of characters), hashed, sorted by path.
pub fn hash_tree(out: &Path, owned: &Path) -> Result<Vec<FileEntry>> {
    let mut files = Vec::new();
    for p in owned_entries(out, owned, false, false)? {
        walk(&p, &mut files)?;
    }
    let mut v = files
        .into_iter()
        .map(|p| {
            let (bytes, sha256) = sha256_file(&p)?;
            Ok(FileEntry {
                path: rel_string(p.strip_prefix(out).unwrap_or(&p)),
                bytes,
                sha256,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    v.sort_by(|a, b| a.path.cmp(&b.path));
    Ok(v)
}

fn walk(p: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let Ok(md) = std::fs::symlink_metadata(p) else {
        return Ok(());
    };
    if md.is_dir() {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(p)
            .map_err(|e| Error::io(p, e))?
            .map(|e| e.map(|e| e.path()).map_err(|e| Error::io(p, e)))
            .collect::<Result<_>>()?;
        entries.sort();
        for e in entries {
            walk(&e, out)?;
        }
    } else if md.is_file() {
        out.push(p.to_path_buf());
    }
    Ok(())
}

/// Removes a file, or a folder with everything in it.
fn remove_path(p: &Path) -> Result<()> {
    let dir = std::fs::symlink_metadata(p).is_ok_and(|m| m.is_dir());
    if dir {
        std::fs::remove_dir_all(p)
    } else {
        std::fs::remove_file(p)
    }
    .map_err(|e| Error::io(p, e))
}

/// Removes what a job owns and the temporary siblings a killed run of it
/// may have left (`.<name>.partial-*`, `.<name>.tmp*`).
pub fn remove_owned(out: &Path, owned: &Path) -> Result<()> {
    if !crate::formats::stays_inside(owned) {
        return Err(Error::Invalid(format!(
            "refusing to remove '{}': not a path inside the dataset {}",
            owned.display(),
            out.display()
        )));
    }
    // A symbolic link on the way (the dataset's `stage1` linked to a user's
    // folder, say) would make the removal happen outside the dataset.
    let pattern = owned.file_name().is_some_and(|n| n.to_string_lossy().contains('*'));
    for p in owned_entries(out, owned, true, true)? {
        if std::fs::symlink_metadata(&p).is_ok() {
            remove_path(&p)?;
        }
        // An atomic writer's leftovers of a plain entry (`.<name>.partial-*`,
        // `.<name>.tmp*`); a pattern's are among its matches already.
        if let (false, Some(dir), Some(name)) = (pattern, p.parent(), p.file_name()) {
            let prefix = format!(".{}.", name.to_string_lossy());
            if let Ok(rd) = std::fs::read_dir(dir) {
                for e in rd.flatten() {
                    if e.file_name().to_string_lossy().starts_with(&prefix) {
                        let _ = remove_path(&e.path());
                    }
                }
            }
        }
    }
    Ok(())
}

/// What a finished job wrote.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JobMarker {
    /// The job.
    pub id: String,
    /// Its files.
    pub files: Vec<FileEntry>,
}

impl JobMarker {
    fn path(out: &Path, id: &str) -> PathBuf {
        out.join(STATE).join("jobs").join(format!("{id}.json"))
    }

    /// The marker of `id`, if the job finished.
    pub fn load(out: &Path, id: &str) -> Result<Option<JobMarker>> {
        let p = Self::path(out, id);
        let m: JobMarker = match std::fs::read(&p) {
            Ok(b) => serde_json::from_slice(&b)
                .map_err(|e| Error::format(&p, format!("damaged job marker ({e}); delete it to redo the job")))?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(Error::io(&p, e)),
        };
        // The files it lists go into the manifest and are copied by merge:
        // a marker naming another job, or a path outside the dataset, is no
        // marker odah wrote.
        if m.id != id {
            return Err(Error::format(
                &p,
                format!(
                    "marker of job '{}' in the file of job '{id}'; delete it to redo the job",
                    m.id
                ),
            ));
        }
        if let Some(f) = m
            .files
            .iter()
            .find(|f| !crate::formats::stays_inside(Path::new(&f.path)))
        {
            return Err(Error::format(
                &p,
                format!(
                    "lists '{}', which is not a path inside the dataset; delete it to redo the job",
                    f.path
                ),
            ));
        }
        Ok(Some(m))
    }

    /// Writes it (atomically: a job is finished exactly when this exists).
    pub fn save(&self, out: &Path) -> Result<()> {
        let b = serde_json::to_vec_pretty(self).map_err(|e| Error::Invalid(e.to_string()))?;
        atomic_write(&Self::path(out, &self.id), |w| std::io::Write::write_all(w, &b))
    }

    /// Whether every file it lists is still there with its size (a cheap
    /// check; the manifest's hashes are the thorough one).
    pub fn intact(&self, out: &Path) -> bool {
        self.files.iter().all(|f| {
            std::fs::metadata(out.join(&f.path))
                .map(|m| m.len() == f.bytes)
                .unwrap_or(false)
        })
    }
}

/// The dataset's manifest.json.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    /// The software that made it.
    pub odah: String,
    /// The shard, for a shard's manifest; `null` for a whole dataset.
    pub shard: Option<Shard>,
    /// Jobs whose outputs are listed, in plan order.
    pub jobs: Vec<String>,
    /// Every file (config.toml and the jobs' outputs), sorted by path.
    pub files: Vec<FileEntry>,
}

impl Manifest {
    /// The manifest of the selected jobs, from their markers.
    pub fn collect(out: &Path, plan: &Plan, selected: &[usize], shard: Option<Shard>) -> Result<Manifest> {
        let mut files = vec![{
            let (bytes, sha256) = sha256_file(&out.join("config.toml"))?;
            FileEntry {
                path: "config.toml".into(),
                bytes,
                sha256,
            }
        }];
        let mut jobs = Vec::new();
        for &j in selected {
            let id = &plan.jobs[j].id;
            let m = JobMarker::load(out, id)?
                .ok_or_else(|| Error::Invalid(format!("job {id} has not finished; rerun the pipeline")))?;
            files.extend(m.files);
            jobs.push(id.clone());
        }
        files.sort_by(|a, b| a.path.cmp(&b.path));
        files.dedup_by(|a, b| a.path == b.path);
        Ok(Manifest {
            odah: env!("CARGO_PKG_VERSION").into(),
            shard,
            jobs,
            files,
        })
    }

    /// Writes manifest.json.
    pub fn save(&self, out: &Path) -> Result<()> {
        let b = serde_json::to_vec_pretty(self).map_err(|e| Error::Invalid(e.to_string()))?;
        atomic_write(&out.join("manifest.json"), |w| std::io::Write::write_all(w, &b))
    }

    /// Reads a dataset's or shard's manifest.json.
    pub fn load(dir: &Path) -> Result<Manifest> {
        let p = dir.join("manifest.json");
        let b = std::fs::read(&p).map_err(|e| Error::io(&p, e))?;
        let m: Manifest =
            serde_json::from_slice(&b).map_err(|e| Error::format(&p, format!("not an odah manifest: {e}")))?;
        // Job ids name the markers merge copies.
        if let Some(id) = m.jobs.iter().find(|id| !crate::formats::plain_name(id)) {
            return Err(Error::format(&p, format!("job id '{id}' is not a plain name")));
        }
        Ok(m)
    }

    /// Up to ten of `paths`, for a message that lists what failed.
    pub fn preview(paths: &[String]) -> String {
        paths.iter().take(10).cloned().collect::<Vec<_>>().join(", ")
    }

    /// Re-hashes every file: the paths that are missing or differ, then the
    /// files in `dir` the manifest does not list (besides manifest.json, the
    /// run's bookkeeping in .odah/ and its logs/). A manifest entry that
    /// leaves the dataset (absolute, or through `..`) is an error: verifying
    /// a file elsewhere would vouch for something that is not in the dataset.
    pub fn verify(&self, dir: &Path) -> Result<(Vec<String>, Vec<String>)> {
        let mut bad = Vec::new();
        for f in &self.files {
            if !crate::formats::stays_inside(Path::new(&f.path)) {
                return Err(Error::format(
                    dir.join("manifest.json"),
                    format!("entry '{}' is not a path inside the dataset", f.path),
                ));
            }
            match sha256_file(&dir.join(&f.path)) {
                Ok((n, h)) if n == f.bytes && h == f.sha256 => {}
                _ => bad.push(f.path.clone()),
            }
        }
        let listed: std::collections::HashSet<&str> = self.files.iter().map(|f| f.path.as_str()).collect();
        let mut all = Vec::new();
        walk(dir, &mut all)?;
        let unlisted = all
            .iter()
            .map(|p| rel_string(p.strip_prefix(dir).unwrap_or(p)))
            .filter(|r| r != "manifest.json" && !r.starts_with(".odah/") && !r.starts_with("logs/"))
            .filter(|r| !listed.contains(r.as_str()))
            .collect();
        Ok((bad, unlisted))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn owned_patterns_match_their_files_and_temporaries_only() {
        assert!(glob_match("*-setup1-rig*", "P1_T01-fast-setup1-rig03_camera_info.npy"));
        assert!(!glob_match("*-setup1-rig*", "P1_T01-fast-setup2-rig03_camera_info.npy"));
        assert!(glob_match(
            "ik_*-setup1-rig*_radians.mot",
            "ik_T01-setup1-rig03_radians.mot"
        ));
        assert!(!glob_match(
            "ik_*-setup1-rig*_radians.mot",
            "ik_T01-setup1-rig03_degrees.mot"
        ));
        assert!(glob_match("*-setup1-rig*", "T01-setup1-rig03_front.mp4"));
        assert!(!glob_match("a*a", "a"));
        let d = std::env::temp_dir().join(format!("odah-owned-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        for n in [
            "T01-setup1-rig03_front.mp4",
            "T01-setup1-rig03_side.mp4.part",
            ".T02-setup1-rig01_front.mp4.tmp77-1",
            "T01-setup2-rig03_front.mp4",
        ] {
            std::fs::write(d.join(n), n).unwrap();
        }
        let owned = PathBuf::from("*-setup1-rig*");
        let listed: Vec<String> = hash_tree(&d, &owned).unwrap().into_iter().map(|f| f.path).collect();
        assert_eq!(listed, vec!["T01-setup1-rig03_front.mp4"]);
        remove_owned(&d, &owned).unwrap();
        let mut left: Vec<String> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, vec!["T01-setup2-rig03_front.mp4"]);
        let _ = std::fs::remove_dir_all(&d);
    }

    /// A render job owns one set-up's folder in every trial's
    /// (`video/*/setup1`): those and nothing of the other set-ups, and never
    /// through a linked trial folder.
    #[test]
    fn a_star_inside_an_owned_path_matches_folders_on_the_way() {
        let d = std::env::temp_dir().join(format!("odah-owned-mid-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        for f in [
            "video/T01/setup1/rig00/L.mp4",
            "video/T02/setup1/rig01/R.mp4",
            "video/T01/setup2/rig00/L.mp4",
        ] {
            std::fs::create_dir_all(d.join(f).parent().unwrap()).unwrap();
            std::fs::write(d.join(f), f).unwrap();
        }
        let owned = PathBuf::from("video/*/setup1");
        let listed: Vec<String> = hash_tree(&d, &owned).unwrap().into_iter().map(|f| f.path).collect();
        assert_eq!(
            listed,
            vec!["video/T01/setup1/rig00/L.mp4", "video/T02/setup1/rig01/R.mp4"]
        );
        remove_owned(&d, &owned).unwrap();
        assert!(!d.join("video/T01/setup1").exists() && !d.join("video/T02/setup1").exists());
        assert!(d.join("video/T01/setup2/rig00/L.mp4").is_file());
        let outside = d.join("outside");
        std::fs::create_dir_all(outside.join("setup1")).unwrap();
        std::os::unix::fs::symlink(&outside, d.join("video/T03")).unwrap();
        let err = remove_owned(&d, &owned).unwrap_err().to_string();
        assert!(err.contains("symbolic link"), "{err}");
        assert!(outside.join("setup1").is_dir(), "removed through a link");
        let _ = std::fs::remove_dir_all(&d);
    }
}
