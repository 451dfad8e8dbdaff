//! Atomic products. A file is written to a hidden sibling and renamed into place; an output
//! directory is filled in a hidden sibling and renamed into place on [`StagedDir::commit`],
//! so a failed run leaves no partial product and an earlier complete one stays untouched.

use super::IoError;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` through a temporary sibling and a rename.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let tmp = sibling(path, "tmp");
    std::fs::write(&tmp, bytes).map_err(|e| IoError::file(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        IoError::file(path, e)
    })
}

fn sibling(path: &Path, tag: &str) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{tag}-{}", std::process::id()))
}

/// Removes staging directories of `target` left by runs that were killed (their process is
/// gone), so a rerun starts clean.
fn remove_abandoned(target: &Path) {
    let (Some(parent), Some(name)) = (target.parent(), target.file_name()) else {
        return;
    };
    let parent = if parent.as_os_str().is_empty() {
        Path::new(".")
    } else {
        parent
    };
    let prefix = format!(".{}.partial-", name.to_string_lossy());
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for e in entries.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = n.strip_prefix(&prefix).and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// An output directory under construction; removed unless committed.
pub struct StagedDir {
    target: PathBuf,
    staging: PathBuf,
    committed: bool,
}

impl StagedDir {
    /// Starts staging `target` (its parent must exist or be creatable).
    pub fn new(target: &Path) -> Result<Self, IoError> {
        if let Some(parent) = target.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| IoError::file(parent, e))?;
        }
        remove_abandoned(target);
        let staging = sibling(target, "partial");
        if staging.exists() {
            std::fs::remove_dir_all(&staging).map_err(|e| IoError::file(&staging, e))?;
        }
        std::fs::create_dir(&staging).map_err(|e| IoError::file(&staging, e))?;
        Ok(Self {
            target: target.to_path_buf(),
            staging,
            committed: false,
        })
    }

    /// Path of `name` inside the staging directory.
    pub fn path(&self, name: &str) -> PathBuf {
        self.staging.join(name)
    }

    /// Moves the finished directory into place, replacing an earlier one.
    pub fn commit(mut self) -> Result<PathBuf, IoError> {
        if self.target.exists() {
            let old = sibling(&self.target, "old");
            std::fs::rename(&self.target, &old).map_err(|e| IoError::file(&self.target, e))?;
            std::fs::rename(&self.staging, &self.target)
                .map_err(|e| IoError::file(&self.target, e))?;
            std::fs::remove_dir_all(&old).map_err(|e| IoError::file(&old, e))?;
        } else {
            std::fs::rename(&self.staging, &self.target)
                .map_err(|e| IoError::file(&self.target, e))?;
        }
        self.committed = true;
        Ok(self.target.clone())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uncommitted_directories_vanish_and_committed_ones_replace() {
        let root = tempfile::tempdir().unwrap();
        let target = root.path().join("out");
        {
            let d = StagedDir::new(&target).unwrap();
            std::fs::write(d.path("a.txt"), "x").unwrap();
        }
        assert!(!target.exists());
        assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 0);
        let d = StagedDir::new(&target).unwrap();
        std::fs::write(d.path("b.txt"), "y").unwrap();
        d.commit().unwrap();
        let d = StagedDir::new(&target).unwrap();
        std::fs::write(d.path("c.txt"), "z").unwrap();
        d.commit().unwrap();
        assert!(target.join("c.txt").exists() && !target.join("b.txt").exists());
    }
}
