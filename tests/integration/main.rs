//! Integration tests: the real `cmws` binary on the shipped designs and on broken ones.

mod bad_files;
mod bad_input;
mod design_build;
mod out_safety;
mod reduce;
mod response_curve;
mod simulate;

use std::path::PathBuf;

/// A shipped design file.
pub fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("data/designs")
        .join(name)
}

/// The `cmws` binary, quiet and without progress bars.
pub fn cmws() -> assert_cmd::Command {
    let mut c = assert_cmd::Command::cargo_bin("cmws").expect("binary built");
    c.arg("--no-progress");
    c
}
