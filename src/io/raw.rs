//! Planes of an uncompressed FITS image read straight from the file, each on whichever thread
//! will reduce it, into a buffer that thread has reused ([`reuse_here`]: one frame's buffer
//! serves the next, still in that core's cache) or one the reader handed over. Unsigned 16-bit
//! planes (BITPIX 16, BZERO 32768, BSCALE 1: most cameras') are kept as stored ([`U16Be`]): one
//! positioned read, then one pass finding the plane's sum and range. Others go through one
//! positioned read into that thread's byte buffer, then one pass that swaps the big-endian
//! bytes, applies BZERO/BSCALE and writes `f32` where that holds the values exactly (8- and
//! 16-bit integers with whole-number BZERO and BSCALE 1, unscaled 32-bit floats), `f64`
//! otherwise, summing whole-number frames as it goes (detrend's survey reads the [`Summary`]).
//! cfitsio still reads the header; tile-compressed and gzipped files keep its general path.

use super::pixels::{Buffer, Pixels, Summary, U16Be};
use crate::vectorise::vectorised;
use ndarray::Array2;
use std::cell::RefCell;
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::sync::Arc;

/// Where an uncompressed image's data lie in its file, and how they are stored.
#[derive(Debug)]
pub struct RawImage {
    pub file: Arc<File>,
    /// Byte offset of the first pixel.
    pub offset: u64,
    /// Byte offset just past the HDU's data and their padding: the next HDU's, or the file's
    /// length.
    pub end: u64,
    pub format: Format,
}

/// How an uncompressed image's pixels are stored.
#[derive(Debug, Clone, Copy)]
pub struct Format {
    pub bitpix: i32,
    pub zero: f64,
    pub scale: f64,
    /// Pixels per plane.
    pub plane: usize,
    pub dims: (usize, usize),
}

/// The largest magnitude below which every integer is exact in `f32`.
const F32_EXACT: f64 = 16_777_216.0;

/// A plane as it was read: decoded, or still in its file waiting for [`Plane::decode`]. The
/// reduction reads and decodes a plane on the worker that reduces it, so that the frame is
/// still in that core's cache when the stages read it.
#[derive(Debug)]
pub enum Plane {
    Decoded(Pixels, Option<Summary>),
    Encoded(Encoded),
}

impl Plane {
    /// `(rows, columns)`.
    pub fn dim(&self) -> (usize, usize) {
        match self {
            Self::Decoded(p, _) => p.dim(),
            Self::Encoded(e) => e.format.dims,
        }
    }

    /// The pixels, with their [`Summary`] when the decoding found one.
    pub fn decode(self) -> std::io::Result<(Pixels, Option<Summary>)> {
        match self {
            Self::Decoded(p, s) => Ok((p, s)),
            Self::Encoded(e) => e.decode(),
        }
    }
}

/// A plane's place in its file, and the buffer it is to be decoded into.
#[derive(Debug)]
pub struct Encoded {
    file: Arc<File>,
    /// Byte offsets of the plane's first pixel and of the image's.
    at: u64,
    first: u64,
    format: Format,
    /// A filed frame's buffer to decode into, if the reader had one.
    out: Option<Buffer>,
}

thread_local! {
    /// Each thread's buffer for the bytes of the plane it decodes.
    static BYTES: RefCell<Vec<u8>> = const { RefCell::new(Vec::new()) };
    /// Buffers of frames reduced on this thread, for the next frames it decodes.
    static FREE: RefCell<Vec<Buffer>> = const { RefCell::new(Vec::new()) };
}

/// Buffers a thread keeps for reuse.
const FREE_PER_THREAD: usize = 2;

/// Keeps `pixels`' buffer for the next plane this thread decodes (a frame whose reduction is
/// over and whose pixels nothing else reads).
pub fn reuse_here(pixels: Pixels) {
    if let Some(b) = pixels.into_buffer() {
        FREE.with_borrow_mut(|free| {
            if free.len() < FREE_PER_THREAD {
                free.push(b);
            }
        });
    }
}

/// The error of reading plane `frame` (zero-based) of a file that ends before it does.
fn beyond_end(frame: usize) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::UnexpectedEof,
        format!(
            "frame {frame} ends beyond the end of the file (it is shorter than its header says)"
        ),
    )
}

impl Encoded {
    /// `e` from reading this plane, naming the plane (a short file here was cut after the
    /// reader checked its length).
    fn named(&self, e: std::io::Error) -> std::io::Error {
        let per_plane = (self.format.plane * self.format.bytes_per_pixel()).max(1) as u64;
        let frame = ((self.at - self.first) / per_plane) as usize;
        match e.kind() {
            std::io::ErrorKind::UnexpectedEof => beyond_end(frame),
            kind => std::io::Error::new(kind, format!("frame {frame}: {e}")),
        }
    }

    /// Reads and decodes the plane (see the module's docs).
    pub fn decode(mut self) -> std::io::Result<(Pixels, Option<Summary>)> {
        let f = self.format;
        if self.out.is_none() {
            self.out = FREE.with_borrow_mut(|free| free.pop());
        }
        if f.native_u16() {
            let mut out = match self.out.take() {
                Some(Buffer::U16(v)) => v,
                _ => Vec::new(),
            };
            out.resize(f.plane, U16Be::default());
            self.file
                .read_exact_at(bytemuck::cast_slice_mut(&mut out), self.at)
                .map_err(|e| self.named(e))?;
            let summary = summarise(&out);
            let px = Array2::from_shape_vec(f.dims, out).expect("plane size");
            return Ok((Pixels::U16(px), Some(summary)));
        }
        let out = match self.out.take() {
            Some(Buffer::F32(v)) => v,
            _ => Vec::new(),
        };
        BYTES.with_borrow_mut(|raw| {
            raw.resize(f.plane * f.bytes_per_pixel(), 0);
            self.file
                .read_exact_at(raw, self.at)
                .map_err(|e| self.named(e))?;
            Ok(f.decode(raw, out))
        })
    }
}

impl RawImage {
    /// Planes `start..start + count` (already clipped to the cube), each to be read and
    /// decoded into a buffer from `spare` where it has them; refused if the file is shorter
    /// than the last of them needs.
    pub fn read(
        &self,
        start: usize,
        count: usize,
        spare: &mut Vec<Buffer>,
    ) -> std::io::Result<Vec<Plane>> {
        let per_plane = (self.format.plane * self.format.bytes_per_pixel()) as u64;
        let len = self.file.metadata()?.len();
        if len < self.offset + (start + count) as u64 * per_plane {
            let first = len.saturating_sub(self.offset) / per_plane.max(1);
            return Err(beyond_end(first as usize));
        }
        Ok((start..start + count)
            .map(|p| {
                Plane::Encoded(Encoded {
                    file: self.file.clone(),
                    at: self.offset + p as u64 * per_plane,
                    first: self.offset,
                    format: self.format,
                    out: spare.pop(),
                })
            })
            .collect())
    }
}

impl Format {
    /// `raw`, the bytes of one plane, as pixels (in `out`, when `f32`).
    fn decode(&self, raw: &[u8], out: Vec<f32>) -> (Pixels, Option<Summary>) {
        let f = self;
        if f.exact_in_f32() {
            let mut out = out;
            out.resize(f.plane, 0.0);
            let summary = f.decode_f32(raw, &mut out);
            let px = Array2::from_shape_vec(f.dims, out).expect("plane size");
            (Pixels::F32(px), summary)
        } else {
            let mut out = vec![0.0; f.plane];
            f.decode_f64(raw, &mut out);
            let px = Array2::from_shape_vec(f.dims, out).expect("plane size");
            (Pixels::F64(px), None)
        }
    }

    /// Whether the planes are unsigned 16-bit integers, kept as stored.
    fn native_u16(&self) -> bool {
        self.bitpix == 16 && self.zero == 32_768.0 && self.scale == 1.0
    }

    fn bytes_per_pixel(&self) -> usize {
        (self.bitpix.unsigned_abs() / 8) as usize
    }

    /// Whether the physical values are exact in `f32`.
    fn exact_in_f32(&self) -> bool {
        let whole = self.zero.fract() == 0.0 && self.scale == 1.0;
        match self.bitpix {
            8 => whole && self.zero.abs() + 255.0 <= F32_EXACT,
            16 => whole && self.zero.abs() + 32_768.0 <= F32_EXACT,
            -32 => self.zero == 0.0 && self.scale == 1.0,
            _ => false,
        }
    }
    fn decode_f32(&self, raw: &[u8], out: &mut [f32]) -> Option<Summary> {
        let (zero, n) = (self.zero as f32, out.len());
        let stats = match self.bitpix {
            8 => decode_whole(Job {
                raw,
                out,
                zero,
                value: |c: [u8; 1]| c[0],
            }),
            16 => decode_whole(Job {
                raw,
                out,
                zero,
                value: |c: [u8; 2]| i16::from_be_bytes(c),
            }),
            -32 => {
                out.iter_mut()
                    .zip(raw.chunks_exact(4))
                    .for_each(|(o, c)| *o = f32::from_be_bytes([c[0], c[1], c[2], c[3]]));
                return None;
            }
            b => unreachable!("BITPIX {b} is not read as f32"),
        };
        // whole numbers: the sum is exact, as any order of adding them would give it
        let z = self.zero;
        Some(Summary {
            sum: stats.0 as f64 + z * n as f64,
            min: f64::from(stats.1) + z,
            max: f64::from(stats.2) + z,
        })
    }

    /// As cfitsio scales: `raw * BSCALE + BZERO` in double precision, the raw value alone
    /// when there is no scaling.
    fn decode_f64(&self, raw: &[u8], out: &mut [f64]) {
        let (scale, zero) = (self.scale, self.zero);
        let plain = scale == 1.0 && zero == 0.0;
        let put = |o: &mut f64, v: f64| *o = if plain { v } else { v * scale + zero };
        match self.bitpix {
            8 => out
                .iter_mut()
                .zip(raw)
                .for_each(|(o, &b)| put(o, f64::from(b))),
            16 => out
                .iter_mut()
                .zip(raw.chunks_exact(2))
                .for_each(|(o, c)| put(o, f64::from(i16::from_be_bytes([c[0], c[1]])))),
            32 => out
                .iter_mut()
                .zip(raw.chunks_exact(4))
                .for_each(|(o, c)| put(o, f64::from(i32::from_be_bytes([c[0], c[1], c[2], c[3]])))),
            -32 => out
                .iter_mut()
                .zip(raw.chunks_exact(4))
                .for_each(|(o, c)| put(o, f64::from(f32::from_be_bytes([c[0], c[1], c[2], c[3]])))),
            -64 => out
                .iter_mut()
                .zip(raw.chunks_exact(8))
                .for_each(|(o, c)| put(o, f64::from_be_bytes(c.try_into().expect("8 bytes")))),
            b => unreachable!("BITPIX {b} is not a FITS pixel type"),
        }
    }
}

/// The sum and range of a plane of [`U16Be`] pixels: one pass, in blocks whose sums fit a
/// `u32`, so the compiler vectorises it.
pub(crate) fn summarise(values: &[U16Be]) -> Summary {
    vectorised(
        #[inline(always)]
        || summarise_any(values),
    )
}

#[inline(always)]
fn summarise_any(values: &[U16Be]) -> Summary {
    // 2^16 values below 2^16 each: a block's sum fits a u32
    const BLOCK: usize = 1 << 16;
    let (mut sum, mut lo, mut hi) = (0u64, u16::MAX, u16::MIN);
    for block in values.chunks(BLOCK) {
        let mut s = 0u32;
        for p in block {
            let v = p.value();
            s += u32::from(v);
            lo = lo.min(v);
            hi = hi.max(v);
        }
        sum += u64::from(s);
    }
    Summary {
        sum: sum as f64,
        min: f64::from(lo),
        max: f64::from(hi),
    }
}

/// `N`-byte big-endian integers to decode (`value` of each) into `out`, plus `zero`.
struct Job<'a, F> {
    raw: &'a [u8],
    out: &'a mut [f32],
    zero: f32,
    value: F,
}

/// An integer pixel type [`decode_whole`] reads.
trait Whole: Copy + Ord + Into<i32> + Into<f32> + Bounded {}
impl<T: Copy + Ord + Into<i32> + Into<f32> + Bounded> Whole for T {}

/// Decodes `job`, returning the sum, least and greatest raw values: one pass, in blocks
/// whose sums fit an `i32`, so the compiler vectorises it.
fn decode_whole<const N: usize, T: Whole>(job: Job<impl Fn([u8; N]) -> T>) -> (i64, i32, i32) {
    vectorised(
        #[inline(always)]
        || decode_whole_any(job),
    )
}

#[inline(always)]
fn decode_whole_any<const N: usize, T: Whole>(job: Job<impl Fn([u8; N]) -> T>) -> (i64, i32, i32) {
    // 2^15 values below 2^16 each: a block's sum fits an i32
    const BLOCK: usize = 1 << 15;
    let (mut sum, mut lo, mut hi) = (0i64, T::MAX, T::MIN);
    for (o, r) in job.out.chunks_mut(BLOCK).zip(job.raw.chunks(BLOCK * N)) {
        let mut s = 0i32;
        for (o, c) in o.iter_mut().zip(r.chunks_exact(N)) {
            let v = (job.value)(c.try_into().expect("N bytes"));
            *o = Into::<f32>::into(v) + job.zero;
            s += Into::<i32>::into(v);
            lo = lo.min(v);
            hi = hi.max(v);
        }
        sum += i64::from(s);
    }
    (sum, lo.into(), hi.into())
}

/// The extreme values of an integer pixel type.
trait Bounded {
    const MIN: Self;
    const MAX: Self;
}

impl Bounded for u8 {
    const MIN: Self = u8::MIN;
    const MAX: Self = u8::MAX;
}

impl Bounded for i16 {
    const MIN: Self = i16::MIN;
    const MAX: Self = i16::MAX;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two 64 x 64 planes of unsigned 16-bit zeros in `dir`.
    fn cube(dir: &std::path::Path) -> (std::path::PathBuf, RawImage) {
        let path = dir.join("cube.raw");
        // zero as FITS stores it: big-endian -32768, under BZERO 32768
        std::fs::write(&path, [0x80u8, 0].repeat(2 * 64 * 64)).unwrap();
        let image = RawImage {
            file: Arc::new(File::open(&path).unwrap()),
            offset: 0,
            end: 2 * 2 * 64 * 64,
            format: Format {
                bitpix: 16,
                zero: 32_768.0,
                scale: 1.0,
                plane: 64 * 64,
                dims: (64, 64),
            },
        };
        (path, image)
    }

    #[test]
    fn an_input_cut_short_while_it_is_read_is_an_error_naming_the_frame() {
        let dir = tempfile::tempdir().unwrap();
        let (path, image) = cube(dir.path());
        let planes = image.read(0, 2, &mut Vec::new()).unwrap();
        // cut short by "another process" after the length check
        std::fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .unwrap()
            .set_len(2 * 64 * 64)
            .unwrap();
        let mut planes = planes.into_iter();
        let (first, _) = planes.next().unwrap().decode().expect("frame 0 is whole");
        assert_eq!(first.at((0, 0)), 0.0);
        let e = planes.next().unwrap().decode().unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::UnexpectedEof);
        assert!(e.to_string().contains("frame 1 ends beyond the end"), "{e}");
    }

    #[test]
    fn a_thread_decodes_into_the_buffer_it_was_given_back() {
        let dir = tempfile::tempdir().unwrap();
        let (_, image) = cube(dir.path());
        let mut planes = image.read(0, 2, &mut Vec::new()).unwrap().into_iter();
        let (first, summary) = planes.next().unwrap().decode().unwrap();
        assert_eq!(summary.map(|s| (s.sum, s.max)), Some((0.0, 0.0)));
        let Pixels::U16(a) = &first else {
            panic!("u16 planes are held as stored")
        };
        let at = a.as_ptr();
        reuse_here(first);
        let (second, _) = planes.next().unwrap().decode().unwrap();
        let Pixels::U16(b) = &second else {
            panic!("u16 planes are held as stored")
        };
        assert_eq!(b.as_ptr(), at, "the same buffer");
    }
}
