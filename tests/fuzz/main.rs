//! The fuzzer: seeded mutations of real inputs fed to cmws's readers in-process, on the stable
//! toolchain. The seeds are simulated on the spot (a focus-scan FITS cube and its MCAP stream)
//! or shipped (the pipeline, design and scenario files); each mutant stacks 1-8 mutations:
//! bit flips, interesting bytes, insertions, deletions, duplicated or truncated blocks, and
//! for FITS headers and TOML text, values swapped for awkward ones (negative, zero, huge,
//! NaN, strings where numbers go). A reader may refuse a mutant with an error; it must not
//! panic, abort or hang.
//!
//! - `cargo test --test fuzz` (in `make test`): every input in `tests/fuzz/corpus/<reader>/`
//!   (crashes found earlier, kept as regression tests), each under a watchdog that fails the
//!   run if one takes over 10 s, then a short fresh run per reader; a fresh mutant that
//!   panics fails the test and is kept under `target/tmp/fuzz-found/<reader>/`, not in the
//!   source tree.
//! - `cargo test --test fuzz -- --seconds S [--reader R] [--seed N]` (`make fuzz`; the test
//!   profile, whose overflow checks and debug assertions turn silent wrap-arounds into finds):
//!   each reader for `S` seconds in a child process the parent watches; a panic, abort or
//!   signal saves the mutant to the corpus as `crash-<hash>`, one over 10 s as `hang-<hash>`,
//!   and the run goes on with the next seed. Prints executions, refusals and findings, and
//!   exits 1 if it found any (`make fuzz` fails).
//! - `... -- --mutants N [--binary target/release/cmws] [--seed N] [--mutator structural]`:
//!   see [`mutants`]; exits 1
//!   on a panic, hang, staging leftover or wrongly accepted frame (`make fuzz-mutants`).

mod mutants;
mod mutate;
mod targets;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};
use targets::Target;

/// An execution over this long is a hang.
const HANG: Duration = Duration::from_secs(10);

fn corpus_dir(reader: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fuzz/corpus")
        .join(reader)
}

struct Args {
    seconds: Option<f64>,
    readers: Vec<String>,
    seed: u64,
    child: bool,
    mutants: Option<usize>,
    binary: Option<PathBuf>,
    only: Vec<usize>,
    structural: bool,
}

fn args() -> Args {
    let mut a = Args {
        seconds: None,
        readers: targets::NAMES.iter().map(|s| s.to_string()).collect(),
        seed: 1,
        child: std::env::var_os("CMWS_FUZZ_CHILD").is_some(),
        mutants: None,
        binary: None,
        only: Vec::new(),
        structural: false,
    };
    let v: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < v.len() {
        let next = v.get(i + 1).cloned().unwrap_or_default();
        match v[i].as_str() {
            "--seconds" => a.seconds = next.parse().ok(),
            "--reader" => a.readers = vec![next],
            "--seed" => a.seed = next.parse().unwrap_or(1),
            "--mutants" => a.mutants = next.parse().ok(),
            "--binary" => a.binary = Some(PathBuf::from(next)),
            "--only" => a.only = next.split(',').filter_map(|x| x.parse().ok()).collect(),
            "--mutator" => a.structural = next == "structural",
            _ => {
                i += 1;
                continue;
            }
        }
        i += 2;
    }
    a
}

fn main() {
    let a = args();
    if let Some(n) = a.mutants {
        let binary = a
            .binary
            .unwrap_or_else(|| PathBuf::from("target/release/cmws"));
        let found = mutants::run(n, &binary, a.seed, &a.only, a.structural);
        // a finding fails `make fuzz-mutants`
        std::process::exit(i32::from(found > 0));
    }
    let work = tempfile::tempdir().expect("a temporary folder");
    if a.child {
        // a caught panic is reported (with where it happened) and saved, not printed
        std::panic::set_hook(Box::new(remember_location));
        let reader = &a.readers[0];
        let target = Target::new(reader, work.path());
        let seconds = a.seconds.unwrap_or(1.0);
        let stats = fuzz(&target, a.seed, Duration::from_secs_f64(seconds), true);
        println!("STATS {} {}", stats.0, stats.1);
        return;
    }
    match a.seconds {
        None => regression(work.path()),
        Some(s) => {
            let found: usize = a.readers.iter().map(|r| supervise(r, a.seed, s)).sum();
            // a crash or hang fails `make fuzz` (each saved to the corpus)
            std::process::exit(i32::from(found > 0));
        }
    }
}

/// `make test`: the corpus replayed, then a short fresh run of each reader, in-process (a
/// panic fails the test with the mutant's seed in the message).
fn regression(work: &Path) {
    // a mutant's panic is caught and reported with its seed below, not printed where it is
    let quiet = std::panic::take_hook();
    std::panic::set_hook(Box::new(remember_location));
    let fail = move |why: String| -> ! {
        let _ = std::panic::take_hook();
        std::panic::set_hook(quiet);
        panic!("{why}");
    };
    // a corpus input that hangs again (the fix behind a `hang-*` file regressed) fails the
    // test instead of hanging it
    let running: std::sync::Arc<std::sync::Mutex<Option<(PathBuf, Instant)>>> = Default::default();
    {
        let running = running.clone();
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(500));
            if let Some((f, since)) = running.lock().expect("the watchdog's lock").as_ref() {
                if since.elapsed() > HANG {
                    eprintln!(
                        "{}: still running after {} s, a hang",
                        f.display(),
                        HANG.as_secs()
                    );
                    std::process::exit(1);
                }
            }
        });
    }
    let mut replayed = 0;
    for name in targets::NAMES {
        let target = Target::new(name, work);
        let dir = corpus_dir(name);
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map(|d| d.flatten().map(|e| e.path()).collect())
            .unwrap_or_default();
        files.retain(|p| p.file_name().is_some_and(|n| n != "README.md"));
        files.sort();
        for f in files {
            let bytes = std::fs::read(&f).expect("a corpus file");
            *running.lock().expect("the watchdog's lock") = Some((f.clone(), Instant::now()));
            let result = target.run_caught(&bytes);
            *running.lock().expect("the watchdog's lock") = None;
            if let Err(why) = result {
                fail(format!("{}: {why}", f.display()));
            }
            replayed += 1;
        }
        let (execs, refused) =
            match std::panic::catch_unwind(|| fuzz(&target, 1, Duration::from_secs(3), false)) {
                Ok(r) => r,
                Err(p) => fail(panic_text(&*p)),
            };
        println!("fuzz {name}: {execs} fresh mutants, {refused} refused, none crashed");
        assert!(execs > 0);
    }
    println!("fuzz: {replayed} corpus inputs replayed");
}

/// Mutants of `target`'s seeds for `budget`; `(executions, refusals)`. With `record`, the
/// mutant under test is written to the work folder first (the parent saves it if the process
/// dies) and a watchdog ends the process on a hang.
fn fuzz(target: &Target, seed: u64, budget: Duration, record: bool) -> (u64, u64) {
    let started = Instant::now();
    let current = std::env::var_os("CMWS_FUZZ_CURRENT")
        .map(PathBuf::from)
        .unwrap_or_else(|| target.work.join("current"));
    let beat = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    if record {
        let beat = beat.clone();
        let (current, reader) = (current.clone(), target.name.to_string());
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(500));
            let since = beat.load(std::sync::atomic::Ordering::Relaxed);
            let now = started.elapsed().as_millis() as u64;
            if since > 0 && now.saturating_sub(since) > HANG.as_millis() as u64 {
                save(
                    &reader,
                    "hang",
                    &std::fs::read(&current).unwrap_or_default(),
                );
                std::process::exit(3);
            }
        });
    }
    let mut rng = mutate::Rng::new(seed);
    let (mut execs, mut refused) = (0, 0);
    while started.elapsed() < budget {
        let original = target.seed_for(&mut rng);
        let mutant = mutate::mutant(&mut rng, original, target.kind);
        if record {
            std::fs::write(&current, &mutant).expect("the work folder");
            beat.store(
                started.elapsed().as_millis() as u64 + 1,
                std::sync::atomic::Ordering::Relaxed,
            );
        }
        match target.run_caught(&mutant) {
            Ok(true) => {}
            Ok(false) => refused += 1,
            Err(why) if !record => {
                // `make test` writes nothing into the source tree: the mutant is kept under
                // target/ for whoever moves it into the corpus with the fix
                let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
                    .join("fuzz-found")
                    .join(target.name);
                let kept = save_in(&dir, "crash", &mutant);
                panic!(
                    "{} mutant {execs} of seed {seed}: {why} (kept as {})",
                    target.name,
                    kept.display()
                );
            }
            Err(why) => {
                // kept for the regression replay
                save(target.name, "crash", &mutant);
                eprintln!("FOUND {why}");
            }
        }
        execs += 1;
    }
    beat.store(0, std::sync::atomic::Ordering::Relaxed);
    (execs, refused)
}

/// Where the last panic happened (the hook's record, since the caught payload has none).
static LOCATION: std::sync::Mutex<String> = std::sync::Mutex::new(String::new());

fn remember_location(info: &std::panic::PanicHookInfo) {
    if let (Some(l), Ok(mut at)) = (info.location(), LOCATION.lock()) {
        *at = l.to_string();
    }
}

/// A caught panic's message, and where it happened.
pub fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    let text = p
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "a panic".into());
    let at = LOCATION.lock().map(|l| l.clone()).unwrap_or_default();
    format!("{text} at {at}")
}

/// Saves a finding to the reader's corpus under its content's hash.
fn save(reader: &str, what: &str, bytes: &[u8]) -> PathBuf {
    save_in(&corpus_dir(reader), what, bytes)
}

/// Saves `bytes` in `dir` as `<what>-<hash>`; returns the file's path.
fn save_in(dir: &Path, what: &str, bytes: &[u8]) -> PathBuf {
    let _ = std::fs::create_dir_all(dir);
    let hash = bytes.iter().fold(0xcbf29ce484222325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x100000001b3)
    });
    let path = dir.join(format!("{what}-{hash:016x}"));
    let _ = std::fs::write(&path, bytes);
    path
}

/// `make fuzz`: `reader` for `seconds` in child processes, restarted with the next seed when
/// one dies; the mutant that killed it is saved. Returns the crashes and hangs found.
fn supervise(reader: &str, seed: u64, seconds: f64) -> usize {
    let started = Instant::now();
    let exe = std::env::current_exe().expect("the fuzzer's own path");
    let work = tempfile::tempdir().expect("a temporary folder");
    let current = work.path().join("current");
    let (mut execs, mut refused, mut deaths, mut seed) = (0u64, 0u64, 0, seed);
    while started.elapsed().as_secs_f64() < seconds {
        let left = seconds - started.elapsed().as_secs_f64();
        let out = Command::new(&exe)
            .env("CMWS_FUZZ_CHILD", "1")
            .env("CMWS_FUZZ_CURRENT", &current)
            .args(["--reader", reader, "--seed", &seed.to_string()])
            .args(["--seconds", &format!("{left:.1}")])
            .output()
            .expect("the fuzzer runs itself");
        let text = String::from_utf8_lossy(&out.stdout);
        if let Some(line) = text.lines().find(|l| l.starts_with("STATS ")) {
            let v: Vec<u64> = line[6..]
                .split(' ')
                .filter_map(|x| x.parse().ok())
                .collect();
            execs += v.first().copied().unwrap_or(0);
            refused += v.get(1).copied().unwrap_or(0);
        }
        let stderr = String::from_utf8_lossy(&out.stderr);
        for l in stderr.lines().filter(|l| l.starts_with("FOUND ")) {
            deaths += 1;
            eprintln!("{reader}: {}", &l[6..]);
        }
        if !out.status.success() {
            deaths += 1;
            // exit code 3 is a hang the child saved itself; anything else killed it
            if out.status.code() != Some(3) {
                save(
                    reader,
                    "crash",
                    &std::fs::read(&current).unwrap_or_default(),
                );
            }
            eprintln!("{reader}: seed {seed} ended {}", out.status);
        }
        seed += 1;
    }
    println!(
        "fuzz {reader}: {execs} mutants in {:.0} s, {refused} refused, {deaths} crashes or hangs",
        started.elapsed().as_secs_f64()
    );
    deaths
}
