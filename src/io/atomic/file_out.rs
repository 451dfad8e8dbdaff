//! The one rule for a command's single-file outputs (`noll --out`, `atmosphere stats --out`,
//! `response-curve --out/--plot`, `stream --to mcap:`): the path must be absent, or a file
//! that an earlier run of the same command wrote, recognised by its first bytes. A folder,
//! a link, a file of anything else, and a file that a cmws product in the same folder lists
//! as its own are refused (bad input) before anything is computed. The parent folder is
//! created, as folder products create theirs; the file itself is then written atomically
//! ([`super::write_file`]).

use super::{product_files, refused};
use crate::io::IoError;
use std::path::Path;

/// What a single output file is: its name in messages, and how an earlier output of the same
/// command is recognised (`None`: never replaced, the file is written anew each run).
#[derive(Clone, Copy)]
pub struct OutFile {
    pub what: &'static str,
    pub earlier: Option<fn(&[u8]) -> bool>,
}

/// A picture cmws draws: PNG by its signature, SVG by its root element.
pub const PICTURE: OutFile = OutFile {
    what: "picture",
    earlier: Some(|head| {
        head.starts_with(b"\x89PNG\r\n\x1a\n") || head.windows(4).any(|w| w == b"<svg")
    }),
};

/// Checks that `path` (given as `flag`) may receive a `kind` file and creates its folder.
pub fn check_file_out(path: &Path, flag: &'static str, kind: OutFile) -> Result<(), IoError> {
    let what = kind.what;
    if let Some(owner) = owning_product(path) {
        return Err(refused(
            flag,
            path,
            format!(
                "is a file of the cmws {owner} product in that folder; nothing was written \
                 (give another path for the {what})"
            ),
        ));
    }
    match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(IoError::file(path, e)),
        Ok(meta) if !meta.is_file() => {
            return Err(refused(
                flag,
                path,
                format!("is a folder or a link, not a {what}; nothing was written"),
            ))
        }
        Ok(_) => {
            let Some(looks_like) = kind.earlier else {
                return Err(refused(
                    flag,
                    path,
                    format!("exists; a {what} is written to a new file, nothing was written"),
                ));
            };
            let mut head = vec![0u8; 256];
            let n = std::fs::File::open(path)
                .and_then(|mut f| std::io::Read::read(&mut f, &mut head))
                .map_err(|e| IoError::file(path, e))?;
            if !looks_like(&head[..n]) {
                return Err(refused(
                    flag,
                    path,
                    format!("is an existing file that is not a cmws {what}; nothing was written"),
                ));
            }
        }
    }
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| IoError::file(parent, e))?;
    }
    Ok(())
}

/// The kind of the cmws product in `path`'s folder that lists `path` as one of its files.
fn owning_product(path: &Path) -> Option<&'static str> {
    let name = path.file_name()?.to_string_lossy().into_owned();
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let kind = super::product_kind(dir)?;
    let own = product_files(dir)?;
    (own.files.contains(&name) || name == "manifest.json").then(|| kind.name())
}
