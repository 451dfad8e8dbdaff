//! What is fuzzed: each reader with its seeds. `fits` and `mcap` open a mutated focus-scan
//! archive as `cmws reduce` does (header checks, the memory bound, every chunk read, every
//! frame surveyed); `pipeline`, `design` and `scenario` read mutated shipped files through
//! their validating readers.

use crate::mutate::{Kind, Rng};
use cmws::pipeline::inputs::{resolve, Reader};
use std::path::{Path, PathBuf};

pub const NAMES: &[&str] = &["fits", "mcap", "pipeline", "design", "scenario"];

pub struct Target {
    pub name: &'static str,
    pub kind: Kind,
    pub work: PathBuf,
    seeds: Vec<Vec<u8>>,
    /// The file name a mutant is written under (its extension picks the reader).
    file: &'static str,
}

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// A shipped TOML file with its relative `design = "..."` made absolute, so the mutant
/// resolves it from the work folder.
fn shipped(path: &Path) -> Vec<u8> {
    let text = std::fs::read_to_string(path).expect("a shipped file");
    let base = path.parent().unwrap();
    text.lines()
        .map(|l| match l.strip_prefix("design = \"") {
            Some(rest) => format!(
                "design = \"{}\"",
                base.join(rest.trim_end_matches('"')).display()
            ),
            None => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n")
        .into_bytes()
}

fn toml_files(dir: &str) -> Vec<Vec<u8>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(repo(dir))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files.iter().map(|p| shipped(p)).collect()
}

/// A 3-frame focus-scan archive simulated into `dir`, in both containers.
fn archive(dir: &Path) -> PathBuf {
    let out = dir.join("seed-archive");
    if !out.exists() {
        let mut s = cmws::sim::scenario::Scenario::from_file(
            &repo("data/scenarios/defocus-scan.toml"),
            false,
        )
        .expect("the shipped scenario");
        s.limit_frames(3);
        cmws::products::archive::simulate(s, &out, cmws::products::archive::Format::Both, &|_| {})
            .expect("a seed archive");
    }
    out
}

/// The bytes of `file` in the seed archive.
fn from_archive(work: &Path, file: &str) -> Vec<u8> {
    std::fs::read(archive(work).join(file)).expect("the seed archive's file")
}

impl Target {
    pub fn new(name: &str, work: &Path) -> Self {
        let (name, kind, file, seeds): (&'static str, Kind, &'static str, Vec<Vec<u8>>) = match name
        {
            "fits" => (
                "fits",
                Kind::Fits,
                "m.fits",
                vec![from_archive(work, "focus_04.fits")],
            ),
            "mcap" => (
                "mcap",
                Kind::Binary,
                "m.mcap",
                vec![from_archive(work, "archive.mcap")],
            ),
            "pipeline" => ("pipeline", Kind::Text, "m.toml", toml_files("pipelines")),
            "design" => ("design", Kind::Text, "m.toml", toml_files("data/designs")),
            "scenario" => (
                "scenario",
                Kind::Text,
                "m.toml",
                toml_files("data/scenarios"),
            ),
            other => panic!("no reader {other}: one of {NAMES:?}"),
        };
        Self {
            name,
            kind,
            work: work.to_path_buf(),
            seeds,
            file,
        }
    }

    pub fn seed_for(&self, rng: &mut Rng) -> &[u8] {
        &self.seeds[rng.below(self.seeds.len())]
    }

    /// Runs the reader on `bytes`: `Ok(true)` read, `Ok(false)` refused with an error,
    /// `Err` a panic (its message).
    pub fn run_caught(&self, bytes: &[u8]) -> Result<bool, String> {
        let path = self.work.join(self.file);
        std::fs::write(&path, bytes).map_err(|e| format!("writing the mutant: {e}"))?;
        std::panic::catch_unwind(|| self.run(&path)).map_err(|p| crate::panic_text(&*p))
    }

    fn run(&self, path: &Path) -> bool {
        match self.name {
            "fits" | "mcap" => read_frames(path),
            "pipeline" => {
                cmws::pipeline::PipelineConfig::from_file(path, &Default::default()).is_ok()
            }
            "design" => cmws::design::Design::from_file(path).is_ok(),
            _ => cmws::sim::scenario::Scenario::from_file(path, false).is_ok(),
        }
    }
}

/// Opens and reads every frame of the source at `path` as a reduction does.
fn read_frames(path: &Path) -> bool {
    let Ok(sources) = resolve(&[path.to_path_buf()]) else {
        return false;
    };
    for s in &sources {
        let Ok((mut reader, _)) = Reader::open(s, Some("FOCUSPOS")) else {
            return false;
        };
        if reader.check_memory(32, 3, "chunk_frames").is_err() {
            return false;
        }
        loop {
            match reader.chunk(32) {
                Ok(c) if c.is_empty() => break,
                Ok(c) => {
                    for f in c {
                        let Ok((image, _)) = f.plane.decode() else {
                            return false;
                        };
                        let _ = cmws::with_pixels!(&image, img => {
                            cmws::reduce::stages::detrend::level::survey(img, 4095.0)
                        });
                    }
                }
                Err(_) => return false,
            }
        }
    }
    true
}
