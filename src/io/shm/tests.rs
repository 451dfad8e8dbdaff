//! Streams made and read in this process, in a directory of their own.

use super::*;
use std::sync::OnceLock;

/// `MILK_SHM_DIR` for this test process, set before the library first reads it (it keeps
/// the directory it found for the life of the process).
fn shm_dir() -> &'static std::path::Path {
    static DIR: OnceLock<std::path::PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("cmws-shm-unit-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::env::set_var("MILK_SHM_DIR", &d);
        d
    })
}

pub(super) fn name(tag: &str) -> String {
    shm_dir();
    format!("cmws-unit-{tag}-{}", std::process::id())
}

fn u16_frame(nx: usize, ny: usize, seed: u16) -> Vec<u8> {
    (0..nx * ny)
        .flat_map(|i| (i as u16).wrapping_mul(31).wrapping_add(seed).to_ne_bytes())
        .collect()
}

#[test]
fn a_frame_written_is_read_back_with_its_metadata_and_keywords() {
    let n = name("roundtrip");
    let mut w = Stream::create(&n, (16, 8), DataType::U16, 3, 4, 0).unwrap();
    let frame = u16_frame(16, 8, 7);
    let kws = [
        Keyword {
            name: "FRAMECNT".into(),
            value: Value::Int(41),
            comment: "producer's frame".into(),
        },
        Keyword {
            name: "EXPTIME".into(),
            value: Value::Float(0.02),
            comment: "s".into(),
        },
        Keyword {
            name: "SCEN".into(),
            value: Value::Text("demo".into()),
            comment: String::new(),
        },
    ];
    let before = now_ns();
    assert_eq!(w.write(&frame, &kws, None).unwrap(), 1);
    let r = Stream::open(&n).unwrap();
    let info = r.expect(&[DataType::U16], (16, 8)).unwrap();
    assert_eq!(info.version, VERSION);
    assert_eq!(info.name, n);
    assert_eq!((info.naxis, info.size, info.nelement), (2, [16, 8, 0], 128));
    assert_eq!((info.semaphores, info.keywords, info.cnt0), (3, 4, 1));
    assert!(!info.write);
    assert!(info.writetime_ns >= before && info.writetime_ns <= now_ns());
    let mut out = vec![0u8; frame.len()];
    let got = r.read(&mut out, Duration::from_millis(10)).unwrap();
    assert_eq!(out, frame);
    assert_eq!((got.cnt0, got.writetime_ns), (1, info.writetime_ns));
    assert_eq!(r.keywords(), kws.to_vec());
    w.write(&frame, &[], Some(12_345)).unwrap();
    assert_eq!((r.info().cnt0, r.info().atime_ns), (2, 12_345));
    drop(r);
    assert_eq!(
        Stream::path_of(&n).unwrap(),
        shm_dir().join(format!("{n}.im.shm"))
    );
    w.destroy().unwrap();
    assert!(!shm_dir().join(format!("{n}.im.shm")).exists());
}

#[test]
fn a_reader_sleeps_on_its_semaphore_until_a_frame_is_posted() {
    let n = name("wait");
    let mut w = Stream::create(&n, (4, 1), DataType::F32, 2, 0, 0).unwrap();
    w.write(&[0u8; 16], &[], None).unwrap();
    let mut r = Stream::open(&n).unwrap();
    // the frame posted before the reader claimed its semaphore is drained
    assert_eq!(r.wait(Duration::from_millis(20)).unwrap(), Wait::TimedOut);
    let writer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(30));
        w.write(&[1u8; 16], &[], None).unwrap();
        w
    });
    assert_eq!(r.wait(Duration::from_secs(5)).unwrap(), Wait::Posted);
    let mut out = [0u8; 16];
    assert_eq!(r.read(&mut out, Duration::ZERO).unwrap().cnt0, 2);
    assert_eq!(out, [1u8; 16]);
    drop(r);
    writer.join().unwrap().destroy().unwrap();
}

#[test]
fn frames_a_reader_fell_behind_on_are_kept_in_the_circular_buffer_until_overwritten() {
    let n = name("kept");
    let mut w = Stream::create(&n, (4, 1), DataType::F32, 1, 0, 4).unwrap();
    let r = Stream::open(&n).unwrap();
    assert_eq!(r.info().history, 4);
    let mut out = [0u8; 16];
    assert_eq!(r.read_kept(1, &mut out).unwrap(), None, "not yet written");
    let mut stamps = Vec::new();
    for k in 1..=6u8 {
        w.write(&[k; 16], &[], Some(1_000 * i64::from(k))).unwrap();
        stamps.push(r.info().writetime_ns);
    }
    assert_eq!(r.cnt0(), 6);
    // the last four of six writes are kept, each whole with its own times
    for c in 3..=6u64 {
        let f = r.read_kept(c, &mut out).unwrap().expect("kept");
        assert_eq!(out, [c as u8; 16]);
        assert_eq!(f.cnt0, c);
        assert_eq!(f.atime_ns, 1_000 * c as i64);
        assert_eq!(f.writetime_ns, stamps[c as usize - 1]);
    }
    for c in [1, 2, 7] {
        assert_eq!(r.read_kept(c, &mut out).unwrap(), None, "frame {c}");
    }
    // a stream without a buffer keeps nothing
    let m = name("unkept");
    let mut plain = Stream::create(&m, (4, 1), DataType::F32, 1, 0, 0).unwrap();
    plain.write(&[1; 16], &[], None).unwrap();
    assert_eq!(plain.read_kept(1, &mut out).unwrap(), None);
    plain.destroy().unwrap();
    drop(r);
    w.destroy().unwrap();
}

#[test]
fn a_writer_that_died_mid_write_is_named_and_nothing_is_read() {
    let n = name("stuck");
    let mut w = Stream::create(&n, (4, 1), DataType::U8, 1, 0, 0).unwrap();
    w.write(&[9, 9, 9, 9], &[], None).unwrap();
    w.mark_writing();
    let r = Stream::open(&n).unwrap();
    let mut out = [0u8; 4];
    let e = r.read(&mut out, Duration::from_millis(20)).unwrap_err();
    assert!(matches!(e, ShmError::WriterStuck { .. }), "{e}");
    assert!(
        e.to_string().contains(&n) && e.to_string().contains("`write`"),
        "{e}"
    );
    drop(r);
    w.destroy().unwrap();
}

#[test]
fn wrong_type_size_version_and_name_are_named() {
    let n = name("checks");
    let w = Stream::create(&n, (8, 8), DataType::F64, 1, 0, 0).unwrap();
    let r = Stream::open(&n).unwrap();
    let e = r
        .expect(&[DataType::U16, DataType::F32], (8, 8))
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("`datatype` is F64, expected U16 or F32"),
        "{e}"
    );
    let e = r.expect(&[DataType::F64], (256, 256)).unwrap_err();
    assert!(matches!(e, ShmError::Field { field: "size", .. }), "{e}");
    let mut small = [0u8; 8];
    let e = r.read(&mut small, Duration::ZERO).unwrap_err();
    assert!(
        matches!(
            e,
            ShmError::Field {
                field: "nelement",
                ..
            }
        ),
        "{e}"
    );
    drop(r);
    drop(w);
    // another structure version in the file's first bytes
    let file = shm_dir().join(format!("{n}.im.shm"));
    let mut bytes = std::fs::read(&file).unwrap();
    bytes[..4].copy_from_slice(b"1.99");
    std::fs::write(&file, &bytes).unwrap();
    let e = Stream::open(&n).err().expect("refused");
    assert!(
        matches!(
            e,
            ShmError::Field {
                field: "version",
                ..
            }
        ),
        "{e}"
    );
    // a file too short for its metadata
    std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
    let e = Stream::open(&n).err().expect("refused");
    assert!(e.to_string().contains(&n), "{e}");
    std::fs::remove_file(&file).unwrap();
    let e = Stream::open(&name("absent")).err().expect("refused");
    assert!(e.to_string().contains("no stream file"), "{e}");
    let e = Stream::open("a/b").err().expect("refused");
    assert!(matches!(e, ShmError::Field { field: "name", .. }), "{e}");
}
