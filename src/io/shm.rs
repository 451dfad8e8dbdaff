//! milk/cacao ImageStreamIO shared-memory streams (`$MILK_SHM_DIR/<name>.im.shm`, structure
//! version "2.00"), through the vendored reference implementation and a flat C shim
//! (`shm/shim.c`): create, open, the writer protocol (`write = 1`, copy, keywords, `cnt0++`,
//! `writetime`, `write = 0`, every semaphore posted), a reader's semaphore wait, and a copy
//! out that refuses a frame being written.

use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::fmt;
use std::sync::Once;
use std::time::{Duration, Instant};

/// The structure version this build reads and writes.
pub const VERSION: &str = "2.00";

/// An ImageStreamIO element type (`_DATATYPE_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataType {
    U8 = 1,
    I8 = 2,
    U16 = 3,
    I16 = 4,
    U32 = 5,
    I32 = 6,
    U64 = 7,
    I64 = 8,
    F32 = 9,
    F64 = 10,
}

impl DataType {
    /// The type with ImageStreamIO code `code`, if cmws handles it.
    pub fn from_code(code: u8) -> Option<Self> {
        use DataType::*;
        [U8, I8, U16, I16, U32, I32, U64, I64, F32, F64]
            .into_iter()
            .find(|t| *t as u8 == code)
    }

    /// Bytes per element.
    pub fn size(self) -> usize {
        use DataType::*;
        match self {
            U8 | I8 => 1,
            U16 | I16 => 2,
            U32 | I32 | F32 => 4,
            U64 | I64 | F64 => 8,
        }
    }
}

/// What can go wrong with a stream; every variant names the stream.
#[derive(Debug, Clone, PartialEq)]
pub enum ShmError {
    /// The library refused a call (`what` is the call, `detail` its own message).
    Library {
        stream: String,
        what: &'static str,
        code: i32,
        detail: String,
    },
    /// A metadata field holds a value cmws cannot use.
    Field {
        stream: String,
        field: &'static str,
        found: String,
        expected: String,
    },
    /// `write` stayed at 1 for longer than the reader's patience: the writer died mid-write
    /// or stalled.
    WriterStuck { stream: String, waited: Duration },
}

impl fmt::Display for ShmError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Library {
                stream,
                what,
                code,
                detail,
            } => {
                write!(
                    f,
                    "stream `{stream}`: {what} failed (ImageStreamIO code {code})"
                )?;
                if !detail.is_empty() {
                    write!(f, ": {detail}")?;
                }
                Ok(())
            }
            Self::Field {
                stream,
                field,
                found,
                expected,
            } => write!(
                f,
                "stream `{stream}`: field `{field}` is {found}, expected {expected}"
            ),
            Self::WriterStuck { stream, waited } => write!(
                f,
                "stream `{stream}`: field `write` stayed 1 for {:.0} ms: its writer died or \
                 stalled mid-write; no frame read",
                waited.as_secs_f64() * 1e3
            ),
        }
    }
}

impl std::error::Error for ShmError {}

#[repr(C)]
struct Image {
    _opaque: [u8; 0],
}

#[repr(C)]
struct RawInfo {
    version: [c_char; 32],
    name: [c_char; 80],
    naxis: u8,
    size: [u32; 3],
    datatype: u8,
    shared: u8,
    write: u8,
    sem: u16,
    nbkw: u16,
    nelement: u64,
    cnt0: u64,
    cnt1: u64,
    writetime_sec: i64,
    writetime_nsec: i64,
    atime_sec: i64,
    atime_nsec: i64,
    creator_pid: i32,
    cb_size: u32,
}

#[repr(C)]
struct RawKeyword {
    name: [c_char; 16],
    kind: c_char,
    numl: i64,
    numf: f64,
    valstr: [c_char; 16],
    comment: [c_char; 80],
}

extern "C" {
    fn cmws_isio_last_error() -> *const c_char;
    fn cmws_isio_quiet();
    fn cmws_isio_new() -> *mut Image;
    fn cmws_isio_free(image: *mut Image);
    fn cmws_isio_create(
        image: *mut Image,
        name: *const c_char,
        nx: u32,
        ny: u32,
        datatype: u8,
        nsem: c_int,
        nkw: c_int,
        history: u32,
    ) -> c_int;
    fn cmws_isio_open(image: *mut Image, name: *const c_char) -> c_int;
    fn cmws_isio_close(image: *mut Image) -> c_int;
    fn cmws_isio_destroy(image: *mut Image) -> c_int;
    fn cmws_isio_info_of(image: *const Image, out: *mut RawInfo);
    fn cmws_isio_bytes(image: *const Image) -> u64;
    fn cmws_isio_now_ns() -> i64;
    fn cmws_isio_write(
        image: *mut Image,
        data: *const c_void,
        bytes: u64,
        kws: *const RawKeyword,
        nkw: c_int,
        atime_ns: i64,
    ) -> c_int;
    fn cmws_isio_cnt0(image: *const Image) -> u64;
    fn cmws_isio_read_kept(
        image: *mut Image,
        cnt0: u64,
        dst: *mut c_void,
        bytes: u64,
        writetime_ns: *mut i64,
        atime_ns: *mut i64,
    ) -> c_int;
    fn cmws_isio_mark_writing(image: *mut Image);
    fn cmws_isio_semindex(image: *mut Image) -> c_int;
    fn cmws_isio_wait(image: *mut Image, index: c_int, timeout_ns: i64) -> c_int;
    fn cmws_isio_flush(image: *mut Image, index: c_int);
    fn cmws_isio_read(
        image: *mut Image,
        dst: *mut c_void,
        bytes: u64,
        cnt0: *mut u64,
        writetime_ns: *mut i64,
        atime_ns: *mut i64,
    ) -> c_int;
    fn cmws_isio_filename(name: *const c_char, out: *mut c_char, len: usize) -> c_int;
    fn cmws_isio_keyword_at(image: *const Image, k: c_int, out: *mut RawKeyword) -> c_int;
    fn cmws_isio_layout(
        path: *const c_char,
        file_size: *mut u64,
        expected_size: *mut u64,
        imdatamemsize: *mut u64,
        data_bytes: *mut u64,
    ) -> c_int;
}

/// A stream file's layout as this build's structures read it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Layout {
    file_size: u64,
    /// What this build's structures make of the file's metadata (0: it cannot be sized).
    expected_size: u64,
    imdatamemsize: u64,
    /// `nelement` times the element size.
    data_bytes: u64,
}

impl Layout {
    fn of(path: &std::path::Path) -> Option<Self> {
        let c = CString::new(path.as_os_str().as_encoded_bytes()).ok()?;
        let mut l = Layout {
            file_size: 0,
            expected_size: 0,
            imdatamemsize: 0,
            data_bytes: 0,
        };
        // SAFETY: a C string and four outputs; the shim maps the file read-only
        let code = unsafe {
            cmws_isio_layout(
                c.as_ptr(),
                &mut l.file_size,
                &mut l.expected_size,
                &mut l.imdatamemsize,
                &mut l.data_bytes,
            )
        };
        (code == 0).then_some(l)
    }

    /// The mismatch a producer of another build (other fields, `DAO_COMPAT`, write
    /// history) leaves, naming both numbers; `None` if the layout is this build's.
    fn mismatch(&self, stream: &str) -> Option<ShmError> {
        let field = |field, found, expected| {
            Some(ShmError::Field {
                stream: stream.into(),
                field,
                found,
                expected,
            })
        };
        if self.imdatamemsize != self.data_bytes {
            return field(
                "imdatamemsize",
                format!("{} bytes", self.imdatamemsize),
                format!(
                    "{} (nelement x the element size): the producer lays out the metadata \
                     otherwise than structure version \"{VERSION}\" here",
                    self.data_bytes
                ),
            );
        }
        if self.file_size != self.expected_size {
            return field(
                "file size",
                format!("{} bytes", self.file_size),
                format!(
                    "{} bytes, as structure version \"{VERSION}\" lays out this stream: the \
                     producer's build adds or drops fields (DAO_COMPAT, write history) without \
                     changing the version",
                    self.expected_size
                ),
            );
        }
        None
    }
}

/// The streams' clock (`CLOCK_TAI` where the system has it), in nanoseconds: the clock of
/// every `writetime`.
pub fn now_ns() -> i64 {
    // SAFETY: reads the clock
    unsafe { cmws_isio_now_ns() }
}

fn text(raw: &[c_char]) -> String {
    let bytes: Vec<u8> = raw
        .iter()
        .take_while(|c| **c != 0)
        .map(|c| *c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

fn fixed<const N: usize>(s: &str) -> [c_char; N] {
    let mut out = [0 as c_char; N];
    for (o, b) in out.iter_mut().zip(s.bytes().take(N - 1)) {
        *o = b as c_char;
    }
    out
}

/// A stream's metadata, as read.
#[derive(Debug, Clone, PartialEq)]
pub struct Info {
    pub version: String,
    pub name: String,
    pub naxis: u8,
    pub size: [u32; 3],
    pub datatype: u8,
    pub write: bool,
    pub semaphores: u16,
    pub keywords: u16,
    pub nelement: u64,
    pub cnt0: u64,
    pub writetime_ns: i64,
    pub atime_ns: i64,
    pub creator_pid: i32,
    /// Frames kept in the circular buffer (`CBsize`; 0: none).
    pub history: u32,
}

/// A keyword's value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Int(i64),
    Float(f64),
    /// At most 15 bytes.
    Text(String),
}

/// One keyword (name at most 15 bytes, comment at most 79).
#[derive(Debug, Clone, PartialEq)]
pub struct Keyword {
    pub name: String,
    pub value: Value,
    pub comment: String,
}

impl Keyword {
    pub fn new(name: &str, value: Value, comment: &str) -> Self {
        Self {
            name: name.into(),
            value,
            comment: comment.into(),
        }
    }

    fn raw(&self) -> RawKeyword {
        let (kind, numl, numf, valstr) = match &self.value {
            Value::Int(v) => (b'L', *v, 0.0, fixed("")),
            Value::Float(v) => (b'D', 0, *v, fixed("")),
            Value::Text(s) => (b'S', 0, 0.0, fixed(s)),
        };
        RawKeyword {
            name: fixed(&self.name),
            kind: kind as c_char,
            numl,
            numf,
            valstr,
            comment: fixed(&self.comment),
        }
    }
}

/// A frame copied out of a stream: its counter and times (stream clock, ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    pub cnt0: u64,
    pub writetime_ns: i64,
    pub atime_ns: i64,
}

/// What a wait ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    Posted,
    TimedOut,
    /// A signal (Ctrl-C) arrived.
    Interrupted,
}

/// An open stream. Dropping it unmaps the stream; [`Stream::destroy`] removes its file.
pub struct Stream {
    image: *mut Image,
    name: String,
    semaphore: Option<c_int>,
}

// SAFETY: the IMAGE belongs to this handle alone; the shared memory it maps is meant for
// concurrent processes and is accessed under the writer protocol.
unsafe impl Send for Stream {}

fn quiet_library() {
    static QUIET: Once = Once::new();
    // SAFETY: installs the shim's error keeper once
    QUIET.call_once(|| unsafe { cmws_isio_quiet() });
}

fn last_error() -> String {
    // SAFETY: a NUL-terminated thread-local buffer
    unsafe { CStr::from_ptr(cmws_isio_last_error()) }
        .to_string_lossy()
        .trim()
        .to_string()
}

impl Stream {
    fn handle(name: &str) -> Result<(*mut Image, CString), ShmError> {
        quiet_library();
        let field = |found: String| ShmError::Field {
            stream: name.into(),
            field: "name",
            found,
            expected: "1 to 79 bytes without '/' or NUL".into(),
        };
        if name.is_empty() || name.len() > 79 || name.contains('/') {
            return Err(field(format!("{name:?}")));
        }
        let c = CString::new(name).map_err(|_| field(format!("{name:?}")))?;
        // SAFETY: a zeroed IMAGE
        let image = unsafe { cmws_isio_new() };
        assert!(!image.is_null(), "out of memory for an IMAGE");
        Ok((image, c))
    }

    fn refused(name: &str, what: &'static str, code: c_int) -> ShmError {
        ShmError::Library {
            stream: name.into(),
            what,
            code,
            detail: last_error(),
        }
    }

    /// Creates stream `name` of `nx x ny` elements (`ny = 1`: one axis), with `semaphores`
    /// reader semaphores, room for `keywords` keywords and the last `history` frames kept in
    /// its circular buffer (0: none), replacing any stream of that name.
    pub fn create(
        name: &str,
        (nx, ny): (u32, u32),
        datatype: DataType,
        semaphores: u16,
        keywords: u16,
        history: u32,
    ) -> Result<Self, ShmError> {
        let (image, c) = Self::handle(name)?;
        // SAFETY: image is a fresh IMAGE, c a C string
        let code = unsafe {
            cmws_isio_create(
                image,
                c.as_ptr(),
                nx,
                ny,
                datatype as u8,
                c_int::from(semaphores),
                c_int::from(keywords),
                history,
            )
        };
        if code != 0 {
            // SAFETY: allocated above, nothing mapped
            unsafe { cmws_isio_free(image) };
            return Err(Self::refused(name, "creating it", code));
        }
        Ok(Self {
            image,
            name: name.into(),
            semaphore: None,
        })
    }

    /// The file stream `name` lives in (`$MILK_SHM_DIR/<name>.im.shm`, as the library
    /// chooses the directory).
    pub fn path_of(name: &str) -> Result<std::path::PathBuf, ShmError> {
        let (image, c) = Self::handle(name)?;
        // SAFETY: nothing mapped yet
        unsafe { cmws_isio_free(image) };
        let mut buf = vec![0 as c_char; 4096];
        // SAFETY: a C string and a buffer of the given length
        let code = unsafe { cmws_isio_filename(c.as_ptr(), buf.as_mut_ptr(), buf.len()) };
        if code != 0 {
            return Err(Self::refused(name, "naming its file", code));
        }
        Ok(text(&buf).into())
    }

    /// Opens the existing stream `name`; its version must be [`VERSION`].
    pub fn open(name: &str) -> Result<Self, ShmError> {
        let path = Self::path_of(name)?;
        if !path.exists() {
            return Err(ShmError::Library {
                stream: name.into(),
                what: "opening it",
                code: 40,
                detail: format!("no stream file {}", path.display()),
            });
        }
        let layout = Layout::of(&path);
        let (image, c) = Self::handle(name)?;
        // SAFETY: image is a fresh IMAGE, c a C string
        let code = unsafe { cmws_isio_open(image, c.as_ptr()) };
        if code == 0 {
            if let Some(e) = layout.and_then(|l| l.mismatch(name)) {
                // SAFETY: opened above
                unsafe {
                    cmws_isio_close(image);
                    cmws_isio_free(image);
                }
                return Err(e);
            }
        }
        if code != 0 {
            // SAFETY: allocated above; a failed open unmaps what it mapped
            unsafe { cmws_isio_free(image) };
            if let Some(e) = layout.and_then(|l| l.mismatch(name)) {
                return Err(e);
            }
            let mut e = Self::refused(name, "opening it", code);
            if let ShmError::Library { detail, .. } = &e {
                if detail.contains("version") {
                    e = ShmError::Field {
                        stream: name.into(),
                        field: "version",
                        found: "another structure version".into(),
                        expected: format!("\"{VERSION}\" ({detail})"),
                    };
                }
            }
            return Err(e);
        }
        Ok(Self {
            image,
            name: name.into(),
            semaphore: None,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// The metadata's plain fields, without building the name and version strings (what a
    /// post needs per frame).
    fn raw_info(&self) -> RawInfo {
        // SAFETY: plain integers and bytes, for which zero is a value
        let mut raw: RawInfo = unsafe { std::mem::zeroed() };
        // SAFETY: an open stream, a plain output struct
        unsafe { cmws_isio_info_of(self.image, &mut raw) };
        raw
    }

    /// The `writetime` of the last frame written (ns).
    pub fn writetime_ns(&self) -> i64 {
        let raw = self.raw_info();
        raw.writetime_sec * 1_000_000_000 + raw.writetime_nsec
    }

    /// The metadata as it is now.
    pub fn info(&self) -> Info {
        let raw = self.raw_info();
        Info {
            version: text(&raw.version),
            name: text(&raw.name),
            naxis: raw.naxis,
            size: raw.size,
            datatype: raw.datatype,
            write: raw.write != 0,
            semaphores: raw.sem,
            keywords: raw.nbkw,
            nelement: raw.nelement,
            cnt0: raw.cnt0,
            writetime_ns: raw.writetime_sec * 1_000_000_000 + raw.writetime_nsec,
            atime_ns: raw.atime_sec * 1_000_000_000 + raw.atime_nsec,
            creator_pid: raw.creator_pid,
            history: raw.cb_size,
        }
    }

    /// Checks the element type and the image size against what the caller needs.
    pub fn expect(&self, datatype: &[DataType], (nx, ny): (u32, u32)) -> Result<Info, ShmError> {
        let info = self.info();
        let field = |field, found: String, expected: String| ShmError::Field {
            stream: self.name.clone(),
            field,
            found,
            expected,
        };
        let names: Vec<String> = datatype.iter().map(|t| format!("{t:?}")).collect();
        match DataType::from_code(info.datatype) {
            Some(t) if datatype.contains(&t) => {}
            other => {
                return Err(field(
                    "datatype",
                    other.map_or(format!("code {}", info.datatype), |t| format!("{t:?}")),
                    names.join(" or "),
                ))
            }
        }
        let found = (info.size[0], if info.naxis >= 2 { info.size[1] } else { 1 });
        if found != (nx, ny) || info.naxis > 2 && info.size[2] > 1 {
            return Err(field(
                "size",
                format!("{:?} over {} axes", info.size, info.naxis),
                format!("{nx} x {ny}"),
            ));
        }
        Ok(info)
    }

    /// Bytes of one frame.
    pub fn frame_bytes(&self) -> usize {
        // SAFETY: an open stream
        unsafe { cmws_isio_bytes(self.image) as usize }
    }

    /// A buffer of `len` bytes must hold exactly one frame.
    fn check_length(&self, len: usize, what: &str) -> Result<(), ShmError> {
        if len == self.frame_bytes() {
            return Ok(());
        }
        Err(ShmError::Field {
            stream: self.name.clone(),
            field: "nelement",
            found: format!("{} bytes per frame", self.frame_bytes()),
            expected: format!("{len} bytes {what}"),
        })
    }

    /// Writes a frame by the writer protocol and posts every semaphore; the first
    /// `keywords.len()` keyword slots are overwritten. `atime_ns` (stream clock) stamps the
    /// frame's acquisition time, or the write time when `None`. Returns the new `cnt0`.
    pub fn write(
        &mut self,
        data: &[u8],
        keywords: &[Keyword],
        atime_ns: Option<i64>,
    ) -> Result<u64, ShmError> {
        let room = self.raw_info().nbkw;
        self.check_length(data.len(), "given")?;
        if keywords.len() > usize::from(room) {
            return Err(ShmError::Field {
                stream: self.name.clone(),
                field: "NBkw",
                found: room.to_string(),
                expected: format!("at least {}", keywords.len()),
            });
        }
        let raw: Vec<RawKeyword> = keywords.iter().map(Keyword::raw).collect();
        // SAFETY: sizes checked above; the shim copies within them
        let code = unsafe {
            cmws_isio_write(
                self.image,
                data.as_ptr().cast(),
                data.len() as u64,
                raw.as_ptr(),
                raw.len() as c_int,
                atime_ns.unwrap_or(-1),
            )
        };
        if code != 0 {
            return Err(Self::refused(&self.name, "writing a frame", code));
        }
        Ok(self.cnt0())
    }

    /// Sets `write = 1` and leaves it, as a writer that dies mid-write does (for tests).
    pub fn mark_writing(&mut self) {
        // SAFETY: an open stream
        unsafe { cmws_isio_mark_writing(self.image) }
    }

    /// This reader's semaphore: claimed on first use, frames posted before then drained.
    fn semaphore(&mut self) -> Result<c_int, ShmError> {
        if let Some(s) = self.semaphore {
            return Ok(s);
        }
        let info = self.info();
        if info.semaphores == 0 {
            return Err(ShmError::Field {
                stream: self.name.clone(),
                field: "sem",
                found: "0".into(),
                expected: "at least one semaphore to wait on".into(),
            });
        }
        // SAFETY: an open stream with semaphores
        let s = unsafe { cmws_isio_semindex(self.image) };
        if s < 0 {
            // every semaphore's reader pid is a live process other than this one
            return Err(ShmError::Field {
                stream: self.name.clone(),
                field: "sem",
                found: format!(
                    "{} semaphores, every one held by a live reader ({} readers)",
                    info.semaphores, info.semaphores
                ),
                expected: "a free one: stop a reader, or have the producer create the stream \
                           with more semaphores"
                    .into(),
            });
        }
        // SAFETY: a valid index
        unsafe { cmws_isio_flush(self.image, s) };
        self.semaphore = Some(s);
        Ok(s)
    }

    /// Waits (without spinning) for the next frame's post, at most `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> Result<Wait, ShmError> {
        let s = self.semaphore()?;
        let ns = i64::try_from(timeout.as_nanos()).unwrap_or(i64::MAX);
        // SAFETY: a claimed semaphore of an open stream
        match unsafe { cmws_isio_wait(self.image, s, ns) } {
            0 => Ok(Wait::Posted),
            1 => Ok(Wait::TimedOut),
            2 => Ok(Wait::Interrupted),
            code => Err(Self::refused(&self.name, "waiting on its semaphore", code)),
        }
    }

    /// The counter of the last frame written.
    pub fn cnt0(&self) -> u64 {
        // SAFETY: an open stream
        unsafe { cmws_isio_cnt0(self.image) }
    }

    /// Copies frame `cnt0` out of the circular buffer into `dst`, or `None` when the buffer
    /// does not hold it whole (no buffer, not yet written, overwritten or about to be). A
    /// frame from a writer that keeps no per-slot metadata (the reference library's
    /// `UpdateIm`) is taken by its place in the buffer, its times unknown (-1).
    pub fn read_kept(&self, cnt0: u64, dst: &mut [u8]) -> Result<Option<Frame>, ShmError> {
        self.check_length(dst.len(), "to read into")?;
        let (mut wt, mut at) = (0, 0);
        // SAFETY: sizes checked above
        let code = unsafe {
            cmws_isio_read_kept(
                self.image,
                cnt0,
                dst.as_mut_ptr().cast(),
                dst.len() as u64,
                &mut wt,
                &mut at,
            )
        };
        match code {
            0 => Ok(Some(Frame {
                cnt0,
                writetime_ns: wt,
                atime_ns: at,
            })),
            1 => Ok(None),
            code => Err(Self::refused(&self.name, "reading a kept frame", code)),
        }
    }

    /// Copies the current frame into `dst` once no write is under way; a `write` flag still
    /// up after `patience` is [`ShmError::WriterStuck`], and nothing is read.
    pub fn read(&self, dst: &mut [u8], patience: Duration) -> Result<Frame, ShmError> {
        self.check_length(dst.len(), "to read into")?;
        let start = Instant::now();
        loop {
            let (mut cnt0, mut wt, mut at) = (0, 0, 0);
            // SAFETY: sizes checked above
            let code = unsafe {
                cmws_isio_read(
                    self.image,
                    dst.as_mut_ptr().cast(),
                    dst.len() as u64,
                    &mut cnt0,
                    &mut wt,
                    &mut at,
                )
            };
            match code {
                0 => {
                    return Ok(Frame {
                        cnt0,
                        writetime_ns: wt,
                        atime_ns: at,
                    })
                }
                1 if start.elapsed() < patience => std::thread::yield_now(),
                1 => {
                    return Err(ShmError::WriterStuck {
                        stream: self.name.clone(),
                        waited: start.elapsed(),
                    })
                }
                code => return Err(Self::refused(&self.name, "reading a frame", code)),
            }
        }
    }

    /// The keywords in use (type other than unused).
    pub fn keywords(&self) -> Vec<Keyword> {
        let n = self.info().keywords;
        let mut out = Vec::new();
        for k in 0..c_int::from(n) {
            // SAFETY: plain numbers and bytes, for which zero is a value
            let mut raw: RawKeyword = unsafe { std::mem::zeroed() };
            // SAFETY: k within NBkw
            if unsafe { cmws_isio_keyword_at(self.image, k, &mut raw) } != 0 {
                continue;
            }
            let value = match raw.kind as u8 {
                b'L' => Value::Int(raw.numl),
                b'D' => Value::Float(raw.numf),
                b'S' => Value::Text(text(&raw.valstr)),
                _ => continue,
            };
            out.push(Keyword {
                name: text(&raw.name),
                value,
                comment: text(&raw.comment),
            });
        }
        out
    }

    /// Removes the stream's file and semaphores (other processes keep their mappings).
    pub fn destroy(self) -> Result<(), ShmError> {
        let image = self.image;
        let name = self.name.clone();
        std::mem::forget(self);
        // SAFETY: an open stream, freed after
        let code = unsafe { cmws_isio_destroy(image) };
        // SAFETY: allocated by cmws_isio_new
        unsafe { cmws_isio_free(image) };
        if code != 0 {
            return Err(Self::refused(&name, "removing it", code));
        }
        Ok(())
    }
}

impl Drop for Stream {
    fn drop(&mut self) {
        // SAFETY: an open stream, freed after
        unsafe {
            cmws_isio_close(self.image);
            cmws_isio_free(self.image);
        }
    }
}

pub mod follow;

#[cfg(test)]
mod tests;
