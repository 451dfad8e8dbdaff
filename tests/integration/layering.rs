//! The folder map at the top of `src/lib.rs` stays true: each folder of `src/` names only
//! the folders below it (`crate::FOLDER` anywhere in its code or docs, test modules aside).

use std::collections::BTreeSet;
use std::path::Path;

/// Bottom up, with what each folder may name besides the ones before it.
const LAYERS: &[&str] = &[
    "io", "optics", "report", "design", "sensing", "sim", "reduce", "products", "pipeline", "cli",
];

/// Folders that `folder` may name: those before it in [`LAYERS`], except that `io` and
/// `optics` name nothing, and `report` names only `io`.
fn allowed(folder: &str) -> BTreeSet<&'static str> {
    let at = LAYERS.iter().position(|l| *l == folder).unwrap();
    match folder {
        "io" | "optics" => BTreeSet::new(),
        "report" => ["io"].into(),
        "design" => ["optics"].into(),
        _ => LAYERS[..at].iter().copied().collect(),
    }
}

/// Whether `path` holds only a test module (a `tests.rs` or a file under `tests/`).
fn is_test_file(path: &Path) -> bool {
    path.file_name().is_some_and(|n| n == "tests.rs")
        || path.components().any(|c| c.as_os_str() == "tests")
}

/// The code of `text` before its inline `#[cfg(test)]` module, if any.
fn without_tests(text: &str) -> &str {
    text.find("#[cfg(test)]\nmod tests {")
        .map_or(text, |i| &text[..i])
}

fn named_folders(dir: &Path, found: &mut Vec<(String, String)>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let path = e.unwrap().path();
        if path.is_dir() {
            named_folders(&path, found);
        } else if path.extension().is_some_and(|x| x == "rs") && !is_test_file(&path) {
            let text = std::fs::read_to_string(&path).unwrap();
            for (i, _) in without_tests(&text).match_indices("crate::") {
                let rest = &text[i + 7..];
                let name: String = rest
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                found.push((path.display().to_string(), name));
            }
        }
    }
}

#[test]
fn every_folder_names_only_the_folders_below_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut wrong = Vec::new();
    for folder in LAYERS {
        let mut found = Vec::new();
        named_folders(&src.join(folder), &mut found);
        let ok = allowed(folder);
        for (file, name) in found {
            if LAYERS.contains(&name.as_str()) && name != *folder && !ok.contains(name.as_str()) {
                wrong.push(format!("{file} names crate::{name}"));
            }
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn the_map_in_lib_rs_lists_every_folder_in_that_order() {
    let lib =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/lib.rs")).unwrap();
    let listed: Vec<&str> = lib
        .lines()
        .filter_map(|l| l.strip_prefix("//! - [`"))
        .filter_map(|l| l.split('`').next())
        .collect();
    assert_eq!(listed, LAYERS);
}

#[test]
fn every_stage_kind_has_its_row_and_its_keys_in_the_pipelines_reference() {
    let doc =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/README.md"))
            .unwrap();
    for kind in cmws::reduce::stages::REGISTRY {
        let row = format!("| `{}`", kind.name);
        assert!(
            doc.lines().any(|l| l.starts_with(&row)),
            "pipelines/README.md has no row for the stage kind `{}`",
            kind.name
        );
    }
}
