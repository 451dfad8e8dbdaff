//! Reading frame cubes from FITS: any BITPIX (8, 16, 32, -32, -64) with BZERO/BSCALE applied,
//! big-endian as FITS is, and tile-compressed `.fz` or gzipped images (the first image HDU
//! with data is used), read a chunk of planes at a time so archives of any size stream.
//! Uncompressed images are read straight from the file ([`super::raw`]) into `f32` frames
//! where that type holds their values exactly; the rest go through cfitsio as `f64`.

use super::pixels::{Pixels, Summary};
use super::raw::{Format, Plane, RawImage};
use super::IoError;
use fitsio::hdu::{FitsHdu, HduInfo};
use fitsio::FitsFile;
use ndarray::Array2;
use std::path::{Path, PathBuf};

fn err(path: &Path, e: impl std::fmt::Display) -> IoError {
    IoError::Fits {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// An open cube of `planes` frames of `ny x nx` (a single 2-D image is one plane).
pub struct FitsCube {
    file: FitsFile,
    hdu: FitsHdu,
    pub planes: usize,
    pub ny: usize,
    pub nx: usize,
    path: PathBuf,
    /// The data as they lie in the file, when uncompressed.
    raw: Option<RawImage>,
    /// Frame buffers handed back for reuse ([`Self::recycle`]).
    spare: Vec<super::pixels::Buffer>,
}

impl FitsCube {
    /// Opens the first image HDU holding 2-D or 3-D data.
    pub fn open(path: &Path) -> Result<Self, IoError> {
        let mut file = FitsFile::open(IoError::utf8(path)?).map_err(|e| err(path, e))?;
        let n = file.num_hdus().map_err(|e| err(path, e))?;
        for i in 0..n {
            let hdu = file.hdu(i).map_err(|e| err(path, e))?;
            if let HduInfo::ImageInfo { shape, .. } = &hdu.info {
                let (planes, ny, nx) = match shape.as_slice() {
                    [ny, nx] => (1, *ny, *nx),
                    [p, ny, nx] => (*p, *ny, *nx),
                    _ => continue,
                };
                if planes == 0 || ny == 0 || nx == 0 {
                    continue;
                }
                // a header may claim any size: the product must not wrap
                if (ny as u128) * (nx as u128) > super::limits::MAX_FRAME_PIXELS as u128 {
                    return Err(err(
                        path,
                        format!(
                            "frames of {nx} x {ny} px exceed cmws's limit of {} px per frame",
                            super::limits::MAX_FRAME_PIXELS
                        ),
                    ));
                }
                let raw = raw_image(&mut file, &hdu, path, (ny, nx));
                if let (Some(r), true) = (&raw, i + 1 == n) {
                    check_length(path, r, planes)?;
                }
                return Ok(Self {
                    file,
                    hdu,
                    planes,
                    ny,
                    nx,
                    path: path.to_path_buf(),
                    raw,
                    spare: Vec::new(),
                });
            }
        }
        Err(err(path, "no 2-D or 3-D image with data in any HDU"))
    }

    /// Planes `start..start + count` (clipped to the cube) as physical values.
    pub fn read(&mut self, start: usize, count: usize) -> Result<Vec<Pixels>, IoError> {
        Ok(self
            .read_summarised(start, count)?
            .into_iter()
            .map(|(p, _)| p)
            .collect())
    }

    /// [`Self::read`], with the [`Summary`] of every plane read directly as whole numbers.
    pub fn read_summarised(
        &mut self,
        start: usize,
        count: usize,
    ) -> Result<Vec<(Pixels, Option<Summary>)>, IoError> {
        self.read_planes(start, count)?
            .into_iter()
            .map(|p| p.decode().map_err(|e| err(&self.path, e)))
            .collect()
    }

    /// Planes `start..start + count` (clipped to the cube), those read directly from the
    /// file left for the caller to decode ([`Plane::decode`]).
    pub fn read_planes(&mut self, start: usize, count: usize) -> Result<Vec<Plane>, IoError> {
        let end = (start + count).min(self.planes);
        if start >= end {
            return Ok(Vec::new());
        }
        if let Some(raw) = &self.raw {
            return raw
                .read(start, end - start, &mut self.spare)
                .map_err(|e| err(&self.path, e));
        }
        let plane = self.ny * self.nx;
        // one read per plane, straight into the plane's own buffer
        (start..end)
            .map(|p| {
                let data: Vec<f64> = self
                    .hdu
                    .read_section(&mut self.file, p * plane, (p + 1) * plane)
                    .map_err(|e| err(&self.path, e))?;
                let px = Array2::from_shape_vec((self.ny, self.nx), data).expect("plane size");
                Ok(Plane::Decoded(Pixels::F64(px), None))
            })
            .collect()
    }

    /// Hands a filed frame's buffer back, so the next chunk reuses it.
    pub fn recycle(&mut self, pixels: Pixels) {
        if self.spare.len() < MAX_SPARE {
            self.spare.extend(pixels.into_buffer());
        }
    }

    /// A numeric header keyword of the image HDU, if present.
    pub fn key_f64(&mut self, key: &str) -> Option<f64> {
        self.hdu
            .read_key::<f64>(&mut self.file, key)
            .ok()
            .filter(|v| v.is_finite())
    }

    /// A string header keyword of the image HDU, if present.
    pub fn key_string(&mut self, key: &str) -> Option<String> {
        self.hdu.read_key::<String>(&mut self.file, key).ok()
    }
}

/// Refuses a plain FITS file whose last image's data, as its header describes them, do not
/// end the file: longer than the data and their padding (bytes inserted, which shift every
/// pixel after them, or something appended), or shorter than the data (bytes lost, or the
/// file cut short); a file without its final padding is read.
fn check_length(path: &Path, raw: &RawImage, planes: usize) -> Result<(), IoError> {
    let len = raw
        .file
        .metadata()
        .map_err(|e| IoError::file(path, e))?
        .len();
    let bytes = (raw.format.bitpix.unsigned_abs() / 8) as u64;
    // a header may claim any size: the product must not wrap
    let data_end = (planes as u64)
        .saturating_mul(raw.format.plane as u64)
        .saturating_mul(bytes)
        .saturating_add(raw.offset);
    let n = |b: u64| format!("{b} byte{}", if b == 1 { "" } else { "s" });
    let why = if len > raw.end {
        format!(
            "{} longer than its header's data and their padding ({}): bytes were inserted \
             (which moves every pixel after them) or something appended",
            n(len - raw.end),
            n(raw.end)
        )
    } else if len < data_end {
        format!(
            "{} short of the data its header describes ({planes} planes end at byte \
             {data_end}): bytes were lost, or the file is cut short",
            n(data_end - len)
        )
    } else {
        return Ok(());
    };
    Err(err(path, why))
}

/// Frame buffers kept for reuse: more than a few chunks' worth are never in flight.
const MAX_SPARE: usize = 1024;

/// The current HDU's data as they lie in `path`, if cmws can read them directly: an
/// uncompressed image in a plain (not gzipped) file.
fn raw_image(
    file: &mut FitsFile,
    hdu: &FitsHdu,
    path: &Path,
    dims: (usize, usize),
) -> Option<RawImage> {
    use fitsio::sys;
    let (mut head, mut start, mut end, mut status) = (0i64, 0i64, 0i64, 0i32);
    let mut bitpix = 0i32;
    // SAFETY: `file` is open with this HDU current; cfitsio writes only the out-parameters
    let compressed = unsafe {
        let f = file.as_raw();
        let compressed = sys::fits_is_compressed_image(f, &mut status);
        sys::ffgidt(f, &mut bitpix, &mut status);
        sys::ffghadll(f, &mut head, &mut start, &mut end, &mut status);
        compressed
    };
    if status != 0 || compressed != 0 || start < 0 {
        return None;
    }
    let mut key = |k: &str, default: f64| {
        hdu.read_key::<f64>(file, k)
            .map_or(Some(default), |v| v.is_finite().then_some(v))
    };
    let (zero, scale) = (key("BZERO", 0.0)?, key("BSCALE", 1.0)?);
    // a gzipped file is decompressed by cfitsio in memory: on disk it does not start as FITS
    let disk = std::fs::File::open(path).ok()?;
    let mut magic = [0u8; 9];
    std::os::unix::fs::FileExt::read_exact_at(&disk, &mut magic, 0).ok()?;
    if &magic != b"SIMPLE  =" || !matches!(bitpix, 8 | 16 | 32 | -32 | -64) {
        return None;
    }
    Some(RawImage {
        file: std::sync::Arc::new(disk),
        offset: start as u64,
        end: end as u64,
        format: Format {
            bitpix,
            zero,
            scale,
            plane: dims.0 * dims.1,
            dims,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use fitsio::images::{ImageDescription, ImageType};

    fn write<T: fitsio::images::WriteImage + Copy>(
        path: &Path,
        ty: ImageType,
        data: &[T],
        extra: &[(&str, f64)],
    ) {
        let dims = [2usize, 3, 4];
        let d = ImageDescription {
            data_type: ty,
            dimensions: &dims,
        };
        let mut f = FitsFile::create(path)
            .with_custom_primary(&d)
            .open()
            .unwrap();
        let hdu = f.primary_hdu().unwrap();
        for (k, v) in extra {
            hdu.write_key(&mut f, k, *v).unwrap();
        }
        hdu.write_image(&mut f, data).unwrap();
    }

    #[test]
    fn every_bitpix_reads_back_with_scaling_applied() {
        let dir = tempfile::tempdir().unwrap();
        let base: Vec<f64> = (0..24).map(|v| v as f64).collect();
        let p8 = dir.path().join("b8.fits");
        write(
            &p8,
            ImageType::UnsignedByte,
            &base.iter().map(|&v| v as u8).collect::<Vec<_>>(),
            &[],
        );
        let p16 = dir.path().join("u16.fits");
        write(
            &p16,
            ImageType::UnsignedShort,
            &base.iter().map(|&v| v as u16 + 40000).collect::<Vec<_>>(),
            &[],
        );
        let p32 = dir.path().join("i32.fits");
        write(
            &p32,
            ImageType::Long,
            &base.iter().map(|&v| v as i32 - 7).collect::<Vec<_>>(),
            &[],
        );
        let pf = dir.path().join("f32.fits");
        write(
            &pf,
            ImageType::Float,
            &base.iter().map(|&v| v as f32 * 0.5).collect::<Vec<_>>(),
            &[],
        );
        let pd = dir.path().join("f64.fits");
        write(&pd, ImageType::Double, &base, &[]);
        type Expect = fn(f64) -> f64;
        let cases: [(&Path, Expect); 5] = [
            (&p8, |v| v),
            (&p16, |v| v + 40000.0),
            (&p32, |v| v - 7.0),
            (&pf, |v| v * 0.5),
            (&pd, |v| v),
        ];
        for (path, expect) in cases {
            let mut c = FitsCube::open(path).unwrap();
            assert_eq!((c.planes, c.ny, c.nx), (2, 3, 4));
            let planes = c.read(1, 5).unwrap();
            assert_eq!(planes.len(), 1, "clipped to the cube");
            assert_eq!(planes[0].at((2, 3)), expect(23.0), "{}", path.display());
        }
    }

    /// Every plane as cfitsio itself converts it to `f64`.
    fn through_cfitsio(path: &Path) -> Vec<f64> {
        let mut f = FitsFile::open(path).unwrap();
        let hdu = f.primary_hdu().unwrap();
        hdu.read_image(&mut f).unwrap()
    }

    #[test]
    fn the_direct_read_gives_cfitsios_values_as_stored_or_in_f32_only_where_exact() {
        let dir = tempfile::tempdir().unwrap();
        let wild: Vec<f64> = (0..24)
            .map(|v| (v as f64 * 2654.435).sin() * 30000.0)
            .collect();
        // the type each is held in: as stored (unsigned 16-bit), f32 where exact, else f64
        type Case<'a> = (&'a str, ImageType, &'a [(&'a str, f64)], &'a str);
        let cases: [Case; 9] = [
            ("u8", ImageType::UnsignedByte, &[], "f32"),
            ("u16", ImageType::UnsignedShort, &[], "u16"),
            ("i16", ImageType::Short, &[], "f32"),
            (
                "i16-scaled",
                ImageType::Short,
                &[("BSCALE", 0.25), ("BZERO", 7.5)],
                "f64",
            ),
            ("i16-half-zero", ImageType::Short, &[("BZERO", 0.5)], "f64"),
            ("i32", ImageType::Long, &[], "f64"),
            ("f32", ImageType::Float, &[], "f32"),
            ("f32-scaled", ImageType::Float, &[("BSCALE", 3.0)], "f64"),
            ("f64", ImageType::Double, &[], "f64"),
        ];
        for (name, ty, keys, held) in cases {
            let p = dir.path().join(format!("{name}.fits"));
            match ty {
                ImageType::UnsignedByte => {
                    let d: Vec<u8> = wild.iter().map(|v| (v.abs() / 200.0) as u8).collect();
                    write(&p, ty, &d, keys)
                }
                ImageType::UnsignedShort => {
                    let d: Vec<u16> = wild.iter().map(|v| (v + 32000.0) as u16).collect();
                    write(&p, ty, &d, keys)
                }
                ImageType::Short => {
                    let d: Vec<i16> = wild.iter().map(|&v| v as i16).collect();
                    write(&p, ty, &d, keys)
                }
                ImageType::Long => {
                    let d: Vec<i32> = wild.iter().map(|v| (v * 70000.0) as i32).collect();
                    write(&p, ty, &d, keys)
                }
                ImageType::Float => {
                    let d: Vec<f32> = wild.iter().map(|&v| v as f32 / 7.0).collect();
                    write(&p, ty, &d, keys)
                }
                _ => write(&p, ty, &wild, keys),
            }
            let mut c = FitsCube::open(&p).unwrap();
            assert!(c.raw.is_some(), "{name}: read directly");
            let read = c.read_summarised(0, 2).unwrap();
            let kind = match &read[0].0 {
                Pixels::U16(_) => "u16",
                Pixels::F32(_) => "f32",
                Pixels::F64(_) => "f64",
            };
            assert_eq!(
                kind, held,
                "{name}: held as stored, in f32 where exact, or f64"
            );
            for (p, summary) in &read {
                if let Some(s) = summary {
                    let v = p.to_f64();
                    let (lo, hi) = v
                        .iter()
                        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
                    assert_eq!((s.sum, s.min, s.max), (v.sum(), lo, hi), "{name}: summary");
                }
            }
            let ours: Vec<f64> = read.iter().flat_map(|(p, _)| p.to_f64()).collect();
            assert_eq!(
                ours,
                through_cfitsio(&p),
                "{name}: the very values cfitsio gives"
            );
        }
    }

    #[test]
    fn a_gzipped_cube_and_a_truncated_one_are_read_or_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("plain.fits");
        let data: Vec<u16> = (0..24).map(|v| v * 1000).collect();
        write(&p, ImageType::UnsignedShort, &data, &[]);
        let bytes = std::fs::read(&p).unwrap();
        // cfitsio gzips a file whose name ends in .gz as it closes it
        let gz = dir.path().join("zipped.fits.gz");
        write(&gz, ImageType::UnsignedShort, &data, &[]);
        assert_eq!(
            &std::fs::read(&gz).unwrap()[..2],
            b"\x1f\x8b",
            "gzipped on disk"
        );
        let mut c = FitsCube::open(&gz).unwrap();
        assert!(c.raw.is_none(), "a gzipped file goes through cfitsio");
        assert_eq!(c.read(1, 1).unwrap()[0].at((2, 3)), 23_000.0);
        // the header and the first plane, not the second: refused as it is opened, naming
        // the bytes missing (a file cut short while it is read is refused at the frame, by
        // the reduction's own test)
        let short = dir.path().join("short.fits");
        std::fs::write(&short, &bytes[..2880 + 24]).unwrap();
        let e = FitsCube::open(&short).err().unwrap().to_string();
        assert!(
            e.contains("short.fits") && e.contains("24 bytes short of the data"),
            "{e}"
        );
    }

    #[test]
    fn recycled_buffers_are_reused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("i16.fits");
        write(&p, ImageType::Short, &[7i16; 24], &[]);
        let mut c = FitsCube::open(&p).unwrap();
        let first = c.read(0, 1).unwrap().remove(0);
        let Pixels::F32(a) = &first else {
            panic!("i16 frames are held in f32")
        };
        let at = a.as_ptr();
        c.recycle(first);
        let Pixels::F32(b) = &c.read(1, 1).unwrap()[0] else {
            panic!("i16 frames are held in f32")
        };
        assert_eq!(b.as_ptr(), at, "the same buffer");
        assert!(b.iter().all(|&v| v == 7.0));
    }

    #[test]
    fn unsigned_16_bit_planes_are_read_as_stored() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("u16.fits");
        // two planes of 3 x 4
        let data: Vec<u16> = (0..24).map(|v| v * 2700 + 1).collect();
        write(&p, ImageType::UnsignedShort, &data, &[]);
        let mut c = FitsCube::open(&p).unwrap();
        let planes = c.read(0, 2).unwrap();
        for (k, plane) in planes.iter().enumerate() {
            let Pixels::U16(a) = plane else {
                panic!("a u16 plane is held as stored")
            };
            let values: Vec<u16> = a.iter().map(|v| v.value()).collect();
            assert_eq!(values, data[12 * k..12 * (k + 1)], "plane {k}");
            assert_eq!(a.dim(), (3, 4));
        }
    }

    #[test]
    fn tile_compressed_images_are_found_and_read() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.fits.fz");
        {
            // cfitsio's extended file name: compress every image written to this file
            let mut f = FitsFile::create(format!("{}[compress]", p.display()))
                .open()
                .unwrap();
            let d = ImageDescription {
                data_type: ImageType::Short,
                dimensions: &[2, 3, 4],
            };
            let hdu = f.create_image("FRAMES", &d).unwrap();
            hdu.write_image(&mut f, &(0..24).map(|v| v as i16 * 3).collect::<Vec<_>>())
                .unwrap();
        }
        let mut c = FitsCube::open(&p).unwrap();
        assert_eq!((c.planes, c.ny, c.nx), (2, 3, 4));
        assert_eq!(c.read(0, 2).unwrap()[1].at((0, 1)), 13.0 * 3.0);
    }

    #[test]
    fn a_file_without_an_image_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("empty.fits");
        FitsFile::create(&p).open().unwrap();
        let e = FitsCube::open(&p).err().unwrap().to_string();
        assert!(
            e.contains("empty.fits") && e.contains("no 2-D or 3-D image"),
            "{e}"
        );
    }
}
