//! The products' bytes held across commits: a design build, a closed loop, a small simulated
//! focus scan and its reduction, each file's SHA-256 against `tests/golden/products.sha256`.
//! A change meant to alter them regenerates the file with
//!
//! ```sh
//! CMWS_BLESS=1 cargo test --test integration golden
//! ```
//!
//! and its commit says why. Left out: what names the run rather than the result (`log.json`,
//! `manifest.json` and `config.json`, which hold dates, paths and the inputs' mtimes in the
//! fingerprint) and the report pages; `coadd.fits` is held by its pixels (its header carries
//! that fingerprint).

use super::{cmws, repo};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::Path;

const RECORD: &str = "tests/golden/products.sha256";
const LEFT_OUT: [&str; 3] = ["log.json", "manifest.json", "config.json"];

fn hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Every file under `dir` (recursively) but those left out, `product/relative path` to hash.
fn hashes(product: &str, dir: &Path, into: &mut BTreeMap<String, String>) {
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            if LEFT_OUT.contains(&name.as_str()) {
                continue;
            }
            let rel = p.strip_prefix(dir).unwrap().display().to_string();
            let hash = if name == "coadd.fits" {
                let (dims, pixels) = cmws::io::fits::read_primary(&p).unwrap();
                let mut bytes: Vec<u8> = dims.iter().flat_map(|d| d.to_le_bytes()).collect();
                bytes.extend(pixels.iter().flat_map(|v| v.to_bits().to_le_bytes()));
                hex(&bytes)
            } else {
                hex(&std::fs::read(&p).unwrap())
            };
            into.insert(format!("{product}/{rel}"), hash);
        }
    }
}

#[test]
fn golden_products_keep_their_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let at = |p: &str| dir.path().join(p);
    // the inputs named as a user in the repository names them: a product that records its
    // input's path (`summary.json`'s `design_file`) holds the same bytes in any checkout
    let run = |args: &[&str], out: &str| {
        cmws()
            .current_dir(repo(""))
            .args(args)
            .arg("--out")
            .arg(at(out))
            .assert()
            .success();
    };
    run(
        &["design", "build", "data/designs/hmws-zernike6.toml"],
        "design",
    );
    run(
        &[
            "closed-loop",
            "data/designs/cmws-zernike6-app180.toml",
            "--amplitude",
            "0.8",
            "--gain",
            "0.8",
            "--seed",
            "3",
        ],
        "loop",
    );
    run(
        &[
            "simulate",
            "data/scenarios/defocus-scan.toml",
            "--frames",
            "3",
        ],
        "scan",
    );
    let scan = at("scan").display().to_string();
    run(
        &["reduce", "pipelines/defocus-scan.toml", "--input", &scan],
        "reduced",
    );
    let mut now = BTreeMap::new();
    for product in ["design", "loop", "scan", "reduced"] {
        hashes(product, &at(product), &mut now);
    }
    let text: String = now.iter().map(|(f, h)| format!("{h}  {f}\n")).collect();
    let record = repo(RECORD);
    if std::env::var_os("CMWS_BLESS").is_some() {
        std::fs::write(&record, &text).unwrap();
        return;
    }
    let held: BTreeMap<String, String> = std::fs::read_to_string(&record)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| l.split_once("  "))
        .map(|(h, f)| (f.to_string(), h.to_string()))
        .collect();
    let changed: Vec<String> = now
        .keys()
        .chain(held.keys())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .filter(|f| now.get(*f) != held.get(*f))
        .map(|f| {
            let what = match (held.get(f), now.get(f)) {
                (None, _) => "new",
                (_, None) => "gone",
                _ => "changed",
            };
            format!("{f} ({what})")
        })
        .collect();
    assert!(
        changed.is_empty(),
        "products differ from {RECORD}: {}; if the change is meant, regenerate it with \
         `CMWS_BLESS=1 cargo test --test integration golden` and say why in the commit",
        changed.join(", ")
    );
}
