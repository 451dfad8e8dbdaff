//! What becomes of the other entries of a product folder when a new product replaces it.
//! The earlier product's manifest says which entries its command wrote. The rest (a user's
//! notes, `report`'s pages, a `response-curve` table written beside a design) are carried
//! over into the new product by hard links (a copy where linking fails) and named; a run
//! that would write an entry of the same name is refused. The earlier product's own files
//! that the new one does not write (a single run's `focus_fit.json` under a merge) are
//! refused too, naming them, unless the command was given `--force`. Everything is decided
//! before the swap, so a refusal leaves the earlier product as it was.

use super::{product_files, refused, ProductKind};
use crate::io::IoError;
use std::path::Path;

/// Whether the earlier product's own files that the new one does not write may go.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DropOld {
    /// Never (the command has no `--force`).
    Refused,
    /// Not without the command's `--force`, which was not given.
    ForceOffered,
    /// `--force` was given: they are removed with the earlier product.
    Allowed,
}

/// Carries the entries of `target` that its product did not write into `staging`, or
/// refuses (bad input) as the module docs say; `to_come` are the files the commit writes
/// after (they clash as the staged ones do).
pub(super) fn carry_over(
    target: &Path,
    staging: &Path,
    kind: ProductKind,
    drop_old: DropOld,
    to_come: &[&str],
) -> Result<(), IoError> {
    let Ok(entries) = std::fs::read_dir(target) else {
        return Ok(());
    };
    // an empty folder, or an earlier product written without a manifest listing
    let Some(written) = product_files(target) else {
        return Ok(());
    };
    let (mut carried, mut clashing, mut dropped) = (Vec::new(), Vec::new(), Vec::new());
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        // the product's own without being listed: its manifest, and its processing log
        // (a file of that name that is not one is a user's)
        if name == "manifest.json"
            || (name == crate::io::runlog::FILE && crate::io::runlog::is_log(&e.path()))
        {
            continue;
        }
        let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
        let replaced = to_come.contains(&name.as_str())
            || std::fs::symlink_metadata(staging.join(&name)).is_ok();
        match (written.owns(&name, is_dir), replaced) {
            (true, true) => {}
            (true, false) => dropped.push(name),
            (false, true) => clashing.push(name),
            (false, false) => carried.push(name),
        }
    }
    for list in [&mut carried, &mut clashing, &mut dropped] {
        list.sort();
    }
    let kind = kind.name();
    if !clashing.is_empty() {
        return Err(refused(
            "--out",
            target,
            format!(
                "holds {}, which the earlier {kind} did not write (yours, or another command's) \
                 and this run would replace; move them out of the folder or choose another \
                 --out (nothing was replaced)",
                clashing.join(", ")
            ),
        ));
    }
    let way_out = match drop_old {
        DropOld::Allowed => None,
        DropOld::ForceOffered => Some("pass --force to replace the product without them"),
        DropOld::Refused => Some("remove them yourself to replace the product without them"),
    };
    if let (false, Some(way_out)) = (dropped.is_empty(), way_out) {
        return Err(refused(
            "--out",
            target,
            format!(
                "holds {}, which the earlier {kind} wrote and this run does not; {way_out}, or \
                 choose another --out (nothing was replaced)",
                dropped.join(", ")
            ),
        ));
    }
    for name in &carried {
        link_tree(&target.join(name), &staging.join(name))?;
    }
    if !carried.is_empty() {
        log::warn!(
            "{}: kept {} (not written by the {kind} it replaces)",
            target.display(),
            carried.join(", ")
        );
    }
    Ok(())
}

/// Makes `to` the same tree as `from`: folders made, files hard-linked (copied where the
/// file system cannot link), links re-created.
fn link_tree(from: &Path, to: &Path) -> Result<(), IoError> {
    let meta = std::fs::symlink_metadata(from).map_err(|e| IoError::file(from, e))?;
    if meta.file_type().is_symlink() {
        let points_to = std::fs::read_link(from).map_err(|e| IoError::file(from, e))?;
        return std::os::unix::fs::symlink(points_to, to).map_err(|e| IoError::file(to, e));
    }
    if meta.is_dir() {
        std::fs::create_dir(to).map_err(|e| IoError::file(to, e))?;
        for e in std::fs::read_dir(from).map_err(|e| IoError::file(from, e))? {
            let e = e.map_err(|x| IoError::file(from, x))?;
            link_tree(&e.path(), &to.join(e.file_name()))?;
        }
        return Ok(());
    }
    if std::fs::hard_link(from, to).is_err() {
        std::fs::copy(from, to).map_err(|e| IoError::file(from, e))?;
    }
    Ok(())
}
