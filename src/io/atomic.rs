//! Atomic products. A file is written to a hidden sibling and renamed into place; an output
//! directory is filled in a hidden sibling and swapped into place on [`StagedDir::commit`],
//! so a failed run leaves no partial product and an earlier complete one stays untouched.
//!
//! Every product directory holds a `manifest.json` naming its [`ProductKind`]. `--out` may
//! replace only a product of the same kind (or an empty folder): an existing file, a
//! symbolic link, a folder that is not a cmws product, and a folder that is or holds one of
//! the run's inputs are refused before anything is written ([`IoError::Refused`]).
//!
//! Replacement is crash-safe. The new directory and the old one are exchanged in one
//! `renameat2(RENAME_EXCHANGE)`, so at every instant one complete product is at `--out`;
//! the old one, now under the staging name, is then removed. Where the file system cannot
//! exchange, the old product is first renamed to `.NAME.old-PID`; a run killed between the
//! two renames leaves it there and the next run puts it back. Staging folders and old
//! products left by killed runs (their process gone) are cleaned up by the next run.
//!
//! Testing hook: `CMWS_FAULT_AT=<step>` aborts the process at that step, as `kill -9`
//! would: `staged` (staging folder made), `commit` (product complete, before the swap),
//! `swapped` (new product in place, old one not yet removed), `moved-old` (fallback only).

use super::IoError;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

mod carry;
mod file_out;
use carry::DropOld;
pub use file_out::{check_file_out, OutFile, PICTURE};

/// Writes `bytes` to `path` through a temporary sibling and a rename.
/// An error names `path`, never the temporary.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    remove_abandoned_temporaries(path);
    let tmp = sibling(path, "tmp");
    std::fs::write(&tmp, bytes).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        IoError::file(path, e)
    })?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        IoError::file(path, e)
    })
}

/// What a product directory is; recorded as `"product"` in its `manifest.json`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProductKind {
    /// `reduce`, `calibrate`, `merge`.
    Reduction,
    /// `simulate`.
    Archive,
    /// `design build`.
    Design,
    /// `closed-loop`.
    ClosedLoop,
    /// `convergence-map`.
    ConvergenceMap,
    /// `paper`.
    Paper,
    /// `design optimise`.
    LayoutOptimisation,
    /// `stream`.
    Stream,
    /// `simulate --dm` (a loop through the streams).
    StreamLoop,
    /// `ncpa` (open, closed and oracle loops on the science frames).
    Ncpa,
}

impl ProductKind {
    const ALL: [Self; 10] = [
        Self::Reduction,
        Self::Archive,
        Self::Design,
        Self::ClosedLoop,
        Self::ConvergenceMap,
        Self::Paper,
        Self::LayoutOptimisation,
        Self::Stream,
        Self::StreamLoop,
        Self::Ncpa,
    ];

    /// The name written to `manifest.json`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Reduction => "reduction",
            Self::Archive => "archive",
            Self::Design => "design",
            Self::ClosedLoop => "closed-loop",
            Self::ConvergenceMap => "convergence-map",
            Self::Paper => "paper",
            Self::LayoutOptimisation => "layout-optimisation",
            Self::Stream => "stream",
            Self::StreamLoop => "stream-loop",
            Self::Ncpa => "ncpa",
        }
    }

    fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

fn manifest_tag(dir: &Path) -> Option<ManifestTag> {
    let text = std::fs::read_to_string(dir.join("manifest.json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// The kind of product in `dir`, read from its `manifest.json`. A reduction written before
/// manifests named their kind is recognised by its fingerprint and product list.
pub fn product_kind(dir: &Path) -> Option<ProductKind> {
    let tag = manifest_tag(dir)?;
    match (tag.product, tag.fingerprint, tag.products) {
        (Some(p), _, _) => ProductKind::from_name(&p),
        (None, Some(_), Some(_)) => Some(ProductKind::Reduction),
        _ => None,
    }
}

/// What a product folder's manifest says its command wrote there (`manifest.json` aside).
pub(crate) struct Written {
    pub files: BTreeSet<String>,
    /// `None` for a manifest written before folders were recorded: every folder in it is
    /// then taken as the product's own.
    pub folders: Option<BTreeSet<String>>,
}

impl Written {
    /// Whether the entry `name` (a folder if `is_dir`) is the product's own.
    pub fn owns(&self, name: &str, is_dir: bool) -> bool {
        match (is_dir, &self.folders) {
            (false, _) => self.files.contains(name),
            (true, Some(folders)) => folders.contains(name),
            (true, None) => true,
        }
    }
}

/// The entries the product in `dir` wrote, from its manifest (a reduction's `products`, a
/// generic manifest's `files` and `folders`; reductions write no folders).
pub(crate) fn product_files(dir: &Path) -> Option<Written> {
    let tag = manifest_tag(dir)?;
    let names = |m: BTreeMap<String, u64>| m.into_keys().collect::<BTreeSet<_>>();
    match (tag.products, tag.files) {
        (Some(products), _) => Some(Written {
            files: names(products),
            folders: Some(BTreeSet::new()),
        }),
        (None, Some(files)) => Some(Written {
            files: names(files),
            folders: tag.folders.map(|f| f.into_iter().collect()),
        }),
        (None, None) => None,
    }
}

/// The generic `manifest.json` of a product folder whose writer writes none of its own
/// (a reduction's is `products::schema::ReductionManifest`). Fields in key order, as the
/// JSON products are written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProductManifest {
    pub cmws_version: String,
    /// Every file's size in bytes.
    pub files: BTreeMap<String, u64>,
    /// The folders the product wrote (absent in manifests written before they were listed).
    #[serde(default)]
    pub folders: Vec<String>,
    /// The [`ProductKind`]'s name.
    pub product: String,
}

/// What the `--out` checks read of any manifest: its kind (or, for a reduction written
/// before kinds were recorded, its fingerprint and product list) and what it lists.
#[derive(Deserialize)]
struct ManifestTag {
    product: Option<String>,
    fingerprint: Option<String>,
    products: Option<BTreeMap<String, u64>>,
    files: Option<BTreeMap<String, u64>>,
    folders: Option<Vec<String>>,
}

fn refused(flag: &'static str, path: &Path, reason: impl Into<String>) -> IoError {
    IoError::Refused {
        flag,
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

/// Refuses `target` as the output of a `kind` product unless it is absent, an empty folder
/// or a product of that kind.
pub fn check_out(target: &Path, kind: ProductKind) -> Result<(), IoError> {
    let meta = match std::fs::symlink_metadata(target) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(IoError::file(target, e)),
        Ok(m) => m,
    };
    let kind_name = kind.name();
    if meta.file_type().is_symlink() {
        return Err(refused(
            "--out",
            target,
            "is a symbolic link; give the folder it points to, or another path",
        ));
    }
    if !meta.is_dir() {
        return Err(refused(
            "--out",
            target,
            format!("is an existing file, not a cmws {kind_name} folder; nothing was written"),
        ));
    }
    let mut entries = std::fs::read_dir(target).map_err(|e| IoError::file(target, e))?;
    if entries.next().is_none() {
        return Ok(());
    }
    match product_kind(target) {
        Some(k) if k == kind => Ok(()),
        Some(k) => Err(refused(
            "--out",
            target,
            format!(
                "holds a cmws {} product, not a {kind_name}; nothing was written: choose another --out",
                k.name()
            ),
        )),
        None => Err(refused(
            "--out",
            target,
            format!(
                "exists and is not a cmws {kind_name} product (no manifest.json naming one); \
                 nothing was written: choose another --out or remove the folder yourself"
            ),
        )),
    }
}

/// Refuses `target` if it is one of `inputs` or a folder that holds one (glob patterns are
/// judged by their folder).
pub fn check_inputs(target: &Path, inputs: &[&Path]) -> Result<(), IoError> {
    let Ok(out) = target.canonicalize() else {
        return Ok(());
    };
    for input in inputs {
        let resolved = input.canonicalize().or_else(|_| {
            input
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new("."))
                .canonicalize()
        });
        let Ok(resolved) = resolved else { continue };
        if resolved == out {
            return Err(refused(
                "--out",
                target,
                format!("is the input {}; nothing was written", input.display()),
            ));
        }
        if resolved.starts_with(&out) {
            return Err(refused(
                "--out",
                target,
                format!("holds the input {}; nothing was written", input.display()),
            ));
        }
    }
    Ok(())
}

fn sibling(path: &Path, tag: &str) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{tag}-{}", std::process::id()))
}

/// Removes the `.NAME.tmp-PID` files of `path` that a killed writer left (its process gone).
fn remove_abandoned_temporaries(path: &Path) {
    let (Some(name), parent) = (path.file_name(), path.parent()) else {
        return;
    };
    let parent = parent
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let prefix = format!(".{}.tmp-", name.to_string_lossy());
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for e in entries.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        let pid = n.strip_prefix(&prefix).and_then(|p| p.parse::<u32>().ok());
        if pid.is_some_and(|p| !process_alive(p)) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

fn process_alive(pid: u32) -> bool {
    pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists()
}

fn exists(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok()
}

/// Cleans up after runs on `target` that were killed (their process is gone): staging
/// folders are removed; an old product moved aside by the two-rename fallback is put back
/// if nothing took its place, else removed.
fn recover_abandoned(target: &Path) {
    let (Some(parent), Some(name)) = (target.parent(), target.file_name()) else {
        return;
    };
    let parent = if parent.as_os_str().is_empty() {
        Path::new(".")
    } else {
        parent
    };
    let name = name.to_string_lossy();
    let (partial, old) = (format!(".{name}.partial-"), format!(".{name}.old-"));
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    let mut leftovers: Vec<_> = entries.flatten().map(|e| e.path()).collect();
    leftovers.sort();
    for path in leftovers {
        let n = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let (is_old, pid) = match (n.strip_prefix(&partial), n.strip_prefix(&old)) {
            (Some(p), _) => (false, p),
            (_, Some(p)) => (true, p),
            _ => continue,
        };
        let Ok(pid) = pid.parse::<u32>() else {
            continue;
        };
        if process_alive(pid) {
            continue;
        }
        if is_old && !exists(target) {
            log::warn!(
                "{}: restoring the product an interrupted run had moved aside",
                target.display()
            );
            let _ = std::fs::rename(&path, target);
        } else {
            let _ = std::fs::remove_dir_all(&path);
        }
    }
}

/// Test hook: aborts the process at `step` when `CMWS_FAULT_AT` names it.
fn fault_point(step: &str) {
    if std::env::var_os("CMWS_FAULT_AT").is_some_and(|v| v == step) {
        std::process::abort();
    }
}

/// Swaps the two paths in one step (Linux `renameat2` with `RENAME_EXCHANGE`).
#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let ca = std::ffi::CString::new(a.as_os_str().as_bytes())?;
    let cb = std::ffi::CString::new(b.as_os_str().as_bytes())?;
    // SAFETY: both pointers are valid NUL-terminated paths that outlive the call.
    let r = unsafe {
        libc::syscall(
            libc::SYS_renameat2,
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange(_: &Path, _: &Path) -> std::io::Result<()> {
    Err(std::io::ErrorKind::Unsupported.into())
}

/// Replaces `target` by `staging` with two renames, the old product parked at
/// `.NAME.old-PID` in between (where [`recover_abandoned`] finds it after a kill).
fn replace_by_renames(staging: &Path, target: &Path) -> Result<(), IoError> {
    let old = sibling(target, "old");
    std::fs::rename(target, &old).map_err(|e| IoError::file(target, e))?;
    fault_point("moved-old");
    if let Err(e) = std::fs::rename(staging, target) {
        let _ = std::fs::rename(&old, target);
        return Err(IoError::file(target, e));
    }
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

/// Every staging folder this process made, with its `--out`: an error met while writing
/// into one names the file as `--out`'s, which is what the user gave ([`in_user_terms`]).
static STAGED: std::sync::Mutex<Vec<(PathBuf, PathBuf)>> = std::sync::Mutex::new(Vec::new());

/// `message` with every staging folder of this process replaced by its `--out` (the staging
/// folder is gone by the time an error is shown, and nothing was replaced).
pub fn in_user_terms(message: &str) -> String {
    let staged = STAGED.lock().unwrap_or_else(|p| p.into_inner());
    staged
        .iter()
        .fold(message.to_string(), |m, (staging, target)| {
            m.replace(
                &staging.display().to_string(),
                &target.display().to_string(),
            )
        })
}

/// An output directory under construction; removed unless committed.
pub struct StagedDir {
    target: PathBuf,
    staging: PathBuf,
    kind: ProductKind,
    /// Whether the files of the earlier product that this one does not write may be
    /// removed (`--force`); otherwise the commit is refused naming them.
    drop_old: DropOld,
    committed: bool,
    /// When it was begun, for its processing log.
    started: jiff::Timestamp,
}

impl StagedDir {
    /// Starts staging a `kind` product at `target` (its parent must exist or be creatable),
    /// after checking that `target` may be replaced and holds none of `inputs`.
    pub fn new(target: &Path, kind: ProductKind, inputs: &[&Path]) -> Result<Self, IoError> {
        check_inputs(target, inputs)?;
        recover_abandoned(target);
        check_out(target, kind)?;
        if let Some(parent) = target.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| IoError::file(parent, e))?;
        }
        let staging = sibling(target, "partial");
        if staging.exists() {
            std::fs::remove_dir_all(&staging).map_err(|e| IoError::file(&staging, e))?;
        }
        std::fs::create_dir(&staging).map_err(|e| IoError::file(&staging, e))?;
        STAGED
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push((staging.clone(), target.to_path_buf()));
        fault_point("staged");
        Ok(Self {
            target: target.to_path_buf(),
            staging,
            kind,
            drop_old: DropOld::Refused,
            committed: false,
            started: jiff::Timestamp::now(),
        })
    }

    /// For a command with `--force` (`force` given or not): with it, the commit removes the
    /// files of the earlier product at `--out` that this one does not write; files the
    /// earlier product did not write are carried over all the same.
    pub fn with_force(mut self, force: bool) -> Self {
        self.drop_old = if force {
            DropOld::Allowed
        } else {
            DropOld::ForceOffered
        };
        self
    }

    /// Path of `name` inside the staging directory.
    pub fn path(&self, name: &str) -> PathBuf {
        self.staging.join(name)
    }

    /// The files staged so far (top level, sorted; folders left out) with their sizes in bytes.
    pub fn files(&self) -> Result<BTreeMap<String, u64>, IoError> {
        Ok(self.entries()?.0)
    }

    /// The top-level files with their sizes, and the folders (sorted).
    fn entries(&self) -> Result<(BTreeMap<String, u64>, Vec<String>), IoError> {
        let (mut files, mut folders) = (BTreeMap::new(), Vec::new());
        let entries =
            std::fs::read_dir(&self.staging).map_err(|e| IoError::file(&self.staging, e))?;
        for e in entries.flatten() {
            let meta = e.metadata().map_err(|x| IoError::file(&e.path(), x))?;
            let name = e.file_name().to_string_lossy().into_owned();
            if meta.is_file() {
                files.insert(name, meta.len());
            } else if meta.is_dir() {
                folders.push(name);
            }
        }
        folders.sort();
        Ok((files, folders))
    }

    /// Writes the generic `manifest.json` (kind, version, files and sizes) unless the
    /// writer wrote its own.
    fn ensure_manifest(&self) -> Result<(), IoError> {
        let path = self.path("manifest.json");
        if path.exists() {
            return Ok(());
        }
        let (files, folders) = self.entries()?;
        let manifest = ProductManifest {
            cmws_version: crate::VERSION.into(),
            files,
            folders,
            product: self.kind.name().into(),
        };
        let text = serde_json::to_string_pretty(&manifest).expect("JSON values serialise");
        write_file(&path, text.as_bytes())
    }

    /// Moves the finished directory into place, replacing an earlier product of its kind;
    /// what else is in that folder is carried over or the commit refused ([`carry`]).
    pub fn commit(mut self) -> Result<PathBuf, IoError> {
        self.ensure_manifest()?;
        fault_point("commit");
        check_out(&self.target, self.kind)?;
        carry::carry_over(
            &self.target,
            &self.staging,
            self.kind,
            self.drop_old,
            &[super::runlog::FILE],
        )?;
        // last, so that it holds every warning, the carrying over's too; like the manifest
        // it is the product's own without being listed
        super::runlog::write(
            &self.path(super::runlog::FILE),
            self.kind.name(),
            self.started,
        )?;
        if !exists(&self.target) {
            std::fs::rename(&self.staging, &self.target)
                .map_err(|e| IoError::file(&self.target, e))?;
        } else {
            match exchange(&self.staging, &self.target) {
                Ok(()) => {
                    fault_point("swapped");
                    if let Err(e) = std::fs::remove_dir_all(&self.staging) {
                        log::warn!("{}: old product left behind: {e}", self.staging.display());
                    }
                }
                Err(_) => replace_by_renames(&self.staging, &self.target)?,
            }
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
mod tests;
