//! ImageStreamIO interop: the reference C library (vendor/ImageStreamIO, built here into
//! `shm/reference_peer.c` with the system C compiler) writes frames that cmws reads, and
//! reads the coefficients that cmws writes, field by field; each side waits on its own
//! semaphore.

use cmws::io::shm::{DataType, Keyword, Stream, Value, Wait, VERSION};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// This process's stream directory, set before the library first reads `MILK_SHM_DIR` (it
/// keeps the first directory it finds): every test calls this before any stream call, and
/// the peers are given the same.
pub fn shm_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d =
            PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("shm-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::env::set_var("MILK_SHM_DIR", &d);
        d
    })
}

/// The reference peer, compiled once from the vendored sources.
fn peer() -> &'static Path {
    static PEER: OnceLock<PathBuf> = OnceLock::new();
    PEER.get_or_init(|| {
        let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("reference_peer");
        let vendor = Path::new(ROOT).join("vendor/ImageStreamIO");
        let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
        let status = Command::new(&cc)
            .args(["-O2", "-DNDEBUG", "-I"])
            .arg(&vendor)
            .arg(vendor.join("ImageStreamIO.c"))
            .arg(Path::new(ROOT).join("tests/integration/shm/reference_peer.c"))
            .arg("-o")
            .arg(&out)
            .args(["-lpthread", "-lm"])
            .status()
            .unwrap_or_else(|e| panic!("running the C compiler `{cc}`: {e}"));
        assert!(status.success(), "building the reference peer");
        out
    })
}

pub fn peer_cmd() -> Command {
    let mut c = Command::new(peer());
    c.env("MILK_SHM_DIR", shm_dir());
    c
}

/// `cmws simulate` of the lab scenario (one frame per setting) playing into stream `name`.
pub fn producer(name: &str, rate: &str, seconds: &str, stdout: Stdio) -> std::process::Child {
    Command::new(assert_cmd::cargo::cargo_bin("cmws"))
        .env("MILK_SHM_DIR", shm_dir())
        .args(["--no-progress", "simulate"])
        .arg(Path::new(ROOT).join("data/scenarios/lab-calibration.toml"))
        .args([
            "--frames",
            "1",
            "--to",
            &format!("shm:{name}"),
            "--rate",
            rate,
        ])
        .args(["--seconds", seconds])
        .stdout(stdout)
        .spawn()
        .unwrap()
}

/// Stream `name` once its producer has made it (the frames are made first).
pub fn opened(name: &str) -> Stream {
    let start = Instant::now();
    loop {
        match Stream::open(name) {
            Ok(s) => return s,
            Err(_) if start.elapsed() < Duration::from_secs(60) => {
                std::thread::sleep(Duration::from_millis(10))
            }
            Err(e) => panic!("{e}"),
        }
    }
}

#[test]
fn frames_written_by_the_reference_library_are_read_field_by_field() {
    shm_dir();
    let name = format!("interop-frames-{}", std::process::id());
    let mut writer = peer_cmd()
        .args(["write", &name, "400", "10"])
        .spawn()
        .unwrap();
    let start = Instant::now();
    let mut stream = loop {
        match Stream::open(&name) {
            Ok(s) if s.info().cnt0 > 0 => break s,
            _ if start.elapsed() < Duration::from_secs(10) => {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(e) => panic!("{e}"),
            Ok(_) => panic!("no frame in 10 s"),
        }
    };
    let info = stream.expect(&[DataType::U16], (32, 16)).unwrap();
    assert_eq!(info.version, VERSION);
    assert_eq!(info.name, name);
    assert_eq!(
        (info.naxis, info.nelement, info.semaphores, info.keywords),
        (2, 512, 4, 2)
    );
    let mut frame = vec![0u8; 1024];
    for _ in 0..5 {
        assert_eq!(stream.wait(Duration::from_secs(5)).unwrap(), Wait::Posted);
        let got = stream.read(&mut frame, Duration::from_millis(100)).unwrap();
        let i = got.cnt0 - 1;
        for (k, px) in frame.chunks_exact(2).enumerate() {
            let v = u16::from_ne_bytes([px[0], px[1]]);
            assert_eq!(
                u64::from(v),
                (i * 7 + k as u64) % 65536,
                "frame {i} pixel {k}"
            );
        }
        let kw = &stream.keywords()[0];
        assert_eq!(
            (kw.name.as_str(), &kw.value),
            ("FRAME", &Value::Int(i as i64))
        );
        assert_eq!(kw.comment, "frame index");
        assert!(got.writetime_ns > 0 && got.writetime_ns <= cmws::io::shm::now_ns());
    }
    writer.kill().ok();
    writer.wait().unwrap();
    drop(stream);
    std::fs::remove_file(Stream::path_of(&name).unwrap()).ok();
}

#[test]
fn coefficients_written_by_cmws_are_read_by_the_reference_library() {
    shm_dir();
    let name = format!("interop-modes-{}", std::process::id());
    let mut stream = Stream::create(&name, (6, 1), DataType::F32, 3, 3, 0).unwrap();
    let mut reader = peer_cmd()
        .args(["read", &name])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(reader.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready", "the peer claimed its semaphore");
    let coeffs: [f32; 6] = [0.5, -0.25, 0.125, 1e-3, -7.5, 3.0];
    let bytes: Vec<u8> = coeffs.iter().flat_map(|c| c.to_ne_bytes()).collect();
    let kws = [
        Keyword {
            name: "FRAMECNT".into(),
            value: Value::Int(1234),
            comment: "input frame counter".into(),
        },
        Keyword {
            name: "FRAMETS".into(),
            value: Value::Float(1.5e9),
            comment: "input frame time".into(),
        },
        Keyword {
            name: "DESIGN".into(),
            value: Value::Text("hmws-zernike6".into()),
            comment: String::new(),
        },
    ];
    let cnt0 = stream.write(&bytes, &kws, None).unwrap();
    let wrote = stream.info();
    let text: Vec<String> = out.lines().map(|l| l.unwrap()).collect();
    assert!(reader.wait().unwrap().success(), "{text:?}");
    let field = |k: &str| {
        text.iter()
            .find_map(|l| l.strip_prefix(&format!("{k}=")))
            .unwrap_or_else(|| panic!("no {k} in {text:?}"))
            .to_string()
    };
    assert_eq!(field("version"), VERSION);
    assert_eq!(field("name"), name);
    assert_eq!(field("datatype"), "9");
    assert_eq!((field("naxis"), field("size")), ("1".into(), "6,0".into()));
    assert_eq!(field("nelement"), "6");
    assert_eq!(field("cnt0"), cnt0.to_string());
    assert_eq!(
        (field("write"), field("NBkw"), field("sem")),
        ("0".into(), "3".into(), "3".into())
    );
    let ts = format!(
        "{}.{:09}",
        wrote.writetime_ns / 1_000_000_000,
        wrote.writetime_ns % 1_000_000_000
    );
    assert_eq!(field("writetime"), ts);
    let kw: Vec<&String> = text.iter().filter(|l| l.starts_with("kw=")).collect();
    assert_eq!(
        kw,
        [
            "kw=FRAMECNT:L:1234",
            "kw=FRAMETS:D:1500000000",
            "kw=DESIGN:S:hmws-zernike6"
        ]
    );
    let data: Vec<f32> = field("data")
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(data, coeffs);
    stream.destroy().unwrap();
}

#[test]
fn the_producer_plays_a_scenario_at_its_rate_with_counters_and_times() {
    shm_dir();
    let name = format!("interop-play-{}", std::process::id());
    let producer = producer(&name, "200", "3", Stdio::piped());
    let mut stream = opened(&name);
    let info = stream.expect(&[DataType::U16], (256, 256)).unwrap();
    assert_eq!(info.keywords, 3);
    let mut frame = vec![0u8; stream.frame_bytes()];
    let mut seen: Vec<(i64, i64, i64)> = Vec::new();
    let mut received: Vec<i64> = Vec::new();
    while seen.len() < 20 {
        assert_eq!(stream.wait(Duration::from_secs(5)).unwrap(), Wait::Posted);
        let got = stream.read(&mut frame, Duration::from_millis(100)).unwrap();
        let count = match stream.keywords()[0].value {
            Value::Int(k) => k,
            ref v => panic!("FRAMECNT {v:?}"),
        };
        // posted no earlier than its deadline
        assert!(got.writetime_ns >= got.atime_ns, "{got:?}");
        // a semaphore counts posts: those made before this reader waited (the producer
        // runs ahead on a loaded machine) wake it for a frame it has already read
        if seen.last().is_some_and(|s| s.2 == got.cnt0 as i64) {
            continue;
        }
        seen.push((count, got.atime_ns, got.cnt0 as i64));
        received.push(cmws::io::shm::now_ns());
    }
    for w in seen.windows(2) {
        let ((k0, t0, c0), (k1, t1, c1)) = (w[0], w[1]);
        assert!(k1 > k0 && c1 - c0 == k1 - k0, "{seen:?}");
        // deadlines k / 200 Hz after the start, to the nanosecond's rounding
        assert!(((t1 - t0) - (k1 - k0) * 5_000_000).abs() <= 1, "{seen:?}");
    }
    // when the frames were actually there, by this reader's reading of the streams' clock
    // (not the producer's stamps): never before their deadline, so the producer plays at its
    // rate rather than as fast as it can (which would have put all twenty here within a few
    // milliseconds of the first); on a loaded machine a frame may come late, never early
    for ((k, deadline, _), at) in seen.iter().zip(&received) {
        assert!(
            at >= deadline,
            "frame {k} read {} ns before its deadline",
            deadline - at
        );
    }
    let out = producer.wait_with_output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("600 frames played"), "{text}");
    drop(stream);
    std::fs::remove_file(Stream::path_of(&name).unwrap()).ok();
}

#[test]
fn a_producer_asked_for_a_bad_rate_or_sink_stops_with_exit_2() {
    let scenario = Path::new(ROOT).join("data/scenarios/lab-calibration.toml");
    for (args, says) in [
        (vec!["--to", "shm:x", "--rate", "5"], "--rate 5"),
        (vec!["--to", "x"], "shm:NAME"),
        (vec!["--out", "unused", "--rate", "100"], "go with --to"),
    ] {
        let out = crate::cmws()
            .arg("simulate")
            .arg(&scenario)
            .args(&args)
            .env("MILK_SHM_DIR", shm_dir())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(says),
            "{args:?}"
        );
        assert!(!Path::new("unused").exists());
    }
}

#[test]
fn the_stream_reduces_frames_as_they_arrive_and_posts_their_coefficients() {
    shm_dir();
    let (frames_in, modes_out) = (
        format!("interop-in-{}", std::process::id()),
        format!("interop-out-{}", std::process::id()),
    );
    let mut producer = producer(&frames_in, "100", "20", Stdio::null());
    drop(opened(&frames_in));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stream");
    let pipeline = crate::stream_files::lab_pipeline_at_the_star(dir.path());
    let run = crate::cmws()
        .env("MILK_SHM_DIR", shm_dir())
        .arg("stream")
        .arg(&pipeline)
        .args([
            "--from",
            &format!("shm:{frames_in}"),
            "--to",
            &format!("shm:{modes_out}"),
        ])
        .args(["--frames", "30", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{said} {}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(said.contains("30 frames from"), "{said}");
    // the coefficients' stream: six float32 values of the last frame, its counter and time
    let modes = Stream::open(&modes_out).unwrap();
    let info = modes.expect(&[DataType::F32], (6, 1)).unwrap();
    // the first frame (after the set-up) and the thirty after it, less any flagged
    assert!(info.cnt0 >= 1 && info.cnt0 <= 31, "{info:?}");
    let mut bytes = vec![0u8; 24];
    modes.read(&mut bytes, Duration::from_millis(100)).unwrap();
    let coeffs: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_ne_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    // the lab frames carry at most 0.3 rad per injected mode: a reading, not noise or NaN
    assert!(
        coeffs.iter().all(|c| c.is_finite() && c.abs() < 1.0),
        "{coeffs:?}"
    );
    let kw = modes.keywords();
    assert_eq!(kw[0].name, "FRAMECNT");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stream.json")).unwrap()).unwrap();
    assert_eq!(summary["frames"], 30);
    // at 100 Hz the producer's 64-frame buffer spans 0.64 s: a reader is never that far behind
    assert_eq!(summary["missed"], 0, "{summary}");
    assert!(
        summary["first_latency_ms"].as_f64().unwrap() > 0.0,
        "{summary}"
    );
    assert!(
        summary["latency_p50_us"].as_f64().unwrap() > 0.0,
        "{summary}"
    );
    // every frame's coefficients as `cmws reduce` reads the same scenario's archive: the
    // producer posts the scenario's frames (one a setting) in order, cycling, post c being
    // frame (c - 1) mod their count, made as `simulate` makes them
    let arch = dir.path().join("arch");
    crate::cmws()
        .arg("simulate")
        .arg(Path::new(ROOT).join("data/scenarios/lab-calibration.toml"))
        .args(["--frames", "1", "--out"])
        .arg(&arch)
        .assert()
        .success();
    let reduction = dir.path().join("reduced");
    crate::stream_files::reduced(&pipeline, &arch, &reduction);
    let by_file = crate::stream_files::coefficients(&[reduction.join("frames.parquet")]);
    let files = crate::str_column(&reduction.join("frames.parquet"), "file");
    let order = crate::str_column(&arch.join("truth.parquet"), "file");
    let streamed = crate::stream_files::numbered(&crate::stream_files::parts(&out));
    assert!(streamed.len() >= 30, "{}", streamed.len());
    let expected: Vec<Vec<f64>> = streamed
        .iter()
        .map(|(c, _)| {
            let file = &order[(*c as usize - 1) % order.len()];
            by_file[files.iter().position(|f| f == file).unwrap()].clone()
        })
        .collect();
    let got: Vec<Vec<f64>> = streamed.into_iter().map(|r| r.1).collect();
    crate::stream_files::assert_same("streamed against the archive", &got, &expected);
    // and the posted float32 values are the last frame's, to float32 rounding
    for (c, e) in coeffs.iter().zip(got.last().unwrap()) {
        assert!(
            (f64::from(*c) - e).abs() < 1e-6 * e.abs().max(1.0),
            "{coeffs:?} vs {e}"
        );
    }
    // each frame's latency is in the parts, the first (the set-up's) and the thirty after
    let latency: Vec<f64> = crate::stream_files::parts(&out)
        .iter()
        .flat_map(|p| crate::f64_column(p, "latency_us"))
        .collect();
    assert_eq!(latency.len(), 31);
    assert!(
        latency.iter().all(|l| l.is_finite() && *l > 0.0),
        "{latency:?}"
    );
    assert!(!out.join("latency.parquet").exists());
    drop(modes);
    producer.kill().ok();
    producer.wait().unwrap();
    for n in [&frames_in, &modes_out] {
        std::fs::remove_file(Stream::path_of(n).unwrap()).ok();
    }
}

#[test]
fn a_stream_that_is_not_there_or_not_frames_is_named_with_exit_2() {
    shm_dir();
    let name = format!("interop-bad-{}", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let pipeline = Path::new(ROOT).join("pipelines/stream-lab.toml");
    let stream = |from: &str| {
        crate::cmws()
            .env("MILK_SHM_DIR", shm_dir())
            .arg("stream")
            .arg(&pipeline)
            .args([
                "--from",
                from,
                "--to",
                "shm:unused-out",
                "--frames",
                "1",
                "--timeout",
                "0.5",
                "--out",
            ])
            .arg(dir.path().join("out"))
            .timeout(Duration::from_secs(30))
            .output()
            .unwrap()
    };
    // an absent stream is waited for (its producer may be starting), here for 0.5 s
    let absent = stream(&format!("shm:{name}"));
    let err = String::from_utf8_lossy(&absent.stderr);
    assert_eq!(absent.status.code(), Some(3), "{err}");
    assert!(
        err.contains("no stream file") && err.contains("no frame for 0.5 s"),
        "{err}"
    );
    // a stream of 64-bit integers is not a frame stream
    let s = Stream::create(&name, (16, 16), DataType::I64, 1, 0, 0).unwrap();
    let wrong = stream(&format!("shm:{name}"));
    assert_eq!(wrong.status.code(), Some(2));
    let err = String::from_utf8_lossy(&wrong.stderr);
    assert!(err.contains(&name) && err.contains("`datatype`"), "{err}");
    assert!(!dir.path().join("out").exists(), "no half-written product");
    s.destroy().unwrap();
}
