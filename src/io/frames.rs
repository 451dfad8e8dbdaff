//! Reading frame cubes from FITS: any BITPIX (8, 16, 32, -32, -64) with BZERO/BSCALE applied
//! by cfitsio, big-endian as FITS is, and tile-compressed `.fz` images (the first image HDU
//! with data is used), read a chunk of planes at a time so archives of any size stream.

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
                return Ok(Self {
                    file,
                    hdu,
                    planes,
                    ny,
                    nx,
                    path: path.to_path_buf(),
                });
            }
        }
        Err(err(path, "no 2-D or 3-D image with data in any HDU"))
    }

    /// Planes `start..start + count` (clipped to the cube) as physical values.
    pub fn read(&mut self, start: usize, count: usize) -> Result<Vec<Array2<f64>>, IoError> {
        let end = (start + count).min(self.planes);
        if start >= end {
            return Ok(Vec::new());
        }
        let plane = self.ny * self.nx;
        // one read per plane, straight into the plane's own buffer
        (start..end)
            .map(|p| {
                let data: Vec<f64> = self
                    .hdu
                    .read_section(&mut self.file, p * plane, (p + 1) * plane)
                    .map_err(|e| err(&self.path, e))?;
                Ok(Array2::from_shape_vec((self.ny, self.nx), data).expect("plane size"))
            })
            .collect()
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
            assert_eq!(planes[0][[2, 3]], expect(23.0), "{}", path.display());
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
        assert_eq!(c.read(0, 2).unwrap()[1][[0, 1]], 13.0 * 3.0);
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
