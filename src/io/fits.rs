//! FITS images through cfitsio: float64 images and cubes with header keywords, and a reader.
//!
//! Dimensions follow astropy: a cube of `planes` images of `ny x nx` has NAXIS1 = nx,
//! NAXIS2 = ny, NAXIS3 = planes. The primary HDU carries the data and no EXTNAME.

use super::IoError;
use fitsio::images::{ImageDescription, ImageType};
use fitsio::FitsFile;
use ndarray::Array2;
use std::path::Path;

/// A header keyword with its comment.
#[derive(Debug, Clone)]
pub enum Key {
    Float(&'static str, f64, &'static str),
    Int(&'static str, i64, &'static str),
    Str(&'static str, String, &'static str),
}

fn fits_err(path: &Path, e: impl std::fmt::Display) -> IoError {
    IoError::Fits {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Writes one image.
pub fn write_image(path: &Path, image: &Array2<f64>, keys: &[Key]) -> Result<(), IoError> {
    write_cube(path, std::slice::from_ref(image), keys)
}

/// Writes equally shaped images as a cube (a single plane is written as a 2-D image),
/// atomically.
pub fn write_cube(path: &Path, planes: &[Array2<f64>], keys: &[Key]) -> Result<(), IoError> {
    assert!(!planes.is_empty(), "a FITS cube needs at least one plane");
    let (ny, nx) = planes[0].dim();
    let tmp = path.with_extension("fits.tmp");
    if tmp.exists() {
        std::fs::remove_file(&tmp).map_err(|e| IoError::file(&tmp, e))?;
    }
    let dims: Vec<usize> = if planes.len() == 1 {
        vec![ny, nx]
    } else {
        vec![planes.len(), ny, nx]
    };
    let description = ImageDescription {
        data_type: ImageType::Double,
        dimensions: &dims,
    };
    let mut f = FitsFile::create(IoError::utf8(&tmp)?)
        .with_custom_primary(&description)
        .open()
        .map_err(|e| fits_err(path, e))?;
    let hdu = f.primary_hdu().map_err(|e| fits_err(path, e))?;
    remove_extname(&mut f);
    let mut data = Vec::with_capacity(planes.len() * ny * nx);
    for p in planes {
        assert_eq!(p.dim(), (ny, nx), "cube planes share one shape");
        data.extend(p.iter().copied());
    }
    hdu.write_image(&mut f, &data)
        .map_err(|e| fits_err(path, e))?;
    for k in keys {
        let r = match k {
            Key::Float(n, v, c) => hdu.write_key(&mut f, n, (*v, *c)),
            Key::Int(n, v, c) => hdu.write_key(&mut f, n, (*v, *c)),
            Key::Str(n, v, c) => hdu.write_key(&mut f, n, (v.clone(), *c)),
        };
        r.map_err(|e| fits_err(path, e))?;
    }
    drop(f);
    std::fs::rename(&tmp, path).map_err(|e| IoError::file(path, e))
}

/// A uint16 cube (BITPIX 16, BZERO 32768, as astropy and DS9 read unsigned data) written
/// plane by plane to a temporary file and renamed into place by [`CubeWriter::finish`].
pub struct CubeWriter {
    file: FitsFile,
    hdu: fitsio::hdu::FitsHdu,
    plane: usize,
    written: usize,
    planes: usize,
    tmp: std::path::PathBuf,
    path: std::path::PathBuf,
}

impl CubeWriter {
    /// Starts a cube of `planes` images of `ny x nx`.
    pub fn create(
        path: &Path,
        planes: usize,
        ny: usize,
        nx: usize,
        keys: &[Key],
    ) -> Result<Self, IoError> {
        let tmp = path.with_extension("fits.tmp");
        if tmp.exists() {
            std::fs::remove_file(&tmp).map_err(|e| IoError::file(&tmp, e))?;
        }
        let dims = [planes, ny, nx];
        let description = ImageDescription {
            data_type: ImageType::UnsignedShort,
            dimensions: &dims,
        };
        let mut file = FitsFile::create(IoError::utf8(&tmp)?)
            .with_custom_primary(&description)
            .open()
            .map_err(|e| fits_err(path, e))?;
        let hdu = file.primary_hdu().map_err(|e| fits_err(path, e))?;
        remove_extname(&mut file);
        write_keys(&mut file, &hdu, keys, path)?;
        Ok(Self {
            file,
            hdu,
            plane: ny * nx,
            written: 0,
            planes,
            tmp,
            path: path.to_path_buf(),
        })
    }

    /// Appends planes in order.
    pub fn append(&mut self, planes: &[&Array2<u16>]) -> Result<(), IoError> {
        if self.written + planes.len() > self.planes {
            return Err(fits_err(
                &self.path,
                "more planes than the cube was created for",
            ));
        }
        let data: Vec<u16> = planes.iter().flat_map(|p| p.iter().copied()).collect();
        let start = self.written * self.plane;
        self.hdu
            .write_section(&mut self.file, start, start + data.len(), &data)
            .map_err(|e| fits_err(&self.path, e))?;
        self.written += planes.len();
        Ok(())
    }

    /// Closes the file and moves it into place; an incomplete cube is an error.
    pub fn finish(self) -> Result<(), IoError> {
        if self.written != self.planes {
            return Err(fits_err(
                &self.path,
                format!("only {} of {} planes written", self.written, self.planes),
            ));
        }
        drop(self.file);
        std::fs::rename(&self.tmp, &self.path).map_err(|e| IoError::file(&self.path, e))
    }
}

fn write_keys(
    f: &mut FitsFile,
    hdu: &fitsio::hdu::FitsHdu,
    keys: &[Key],
    path: &Path,
) -> Result<(), IoError> {
    for k in keys {
        let r = match k {
            Key::Float(n, v, c) => hdu.write_key(f, n, (*v, *c)),
            Key::Int(n, v, c) => hdu.write_key(f, n, (*v, *c)),
            Key::Str(n, v, c) => hdu.write_key(f, n, (v.clone(), *c)),
        };
        r.map_err(|e| fits_err(path, e))?;
    }
    Ok(())
}

/// `fitsio` names a custom primary `_PRIMARY` through EXTNAME; the primary needs none.
fn remove_extname(f: &mut FitsFile) {
    let key = std::ffi::CString::new("EXTNAME").expect("static key");
    let mut status = 0;
    // SAFETY: the handle is open and current on the primary HDU; ffdkey only edits the header.
    unsafe {
        fitsio::sys::ffdkey(f.as_raw(), key.as_ptr(), &mut status);
    }
}

/// Reads the primary image as `(shape, data)` in C order, values of type `T` (cfitsio applies
/// BZERO/BSCALE and converts).
fn read_primary_as<T: fitsio::images::ReadImage>(path: &Path) -> Result<(Vec<usize>, T), IoError> {
    let mut f = FitsFile::open(IoError::utf8(path)?).map_err(|e| fits_err(path, e))?;
    let hdu = f.primary_hdu().map_err(|e| fits_err(path, e))?;
    let shape = match &hdu.info {
        fitsio::hdu::HduInfo::ImageInfo { shape, .. } => shape.clone(),
        _ => return Err(fits_err(path, "primary HDU is not an image")),
    };
    let data = hdu.read_image(&mut f).map_err(|e| fits_err(path, e))?;
    Ok((shape, data))
}

/// Reads the primary image as physical float64 values.
pub fn read_primary(path: &Path) -> Result<(Vec<usize>, Vec<f64>), IoError> {
    read_primary_as(path)
}

/// Reads a uint16 cube as `(shape, data)`.
pub fn read_u16(path: &Path) -> Result<(Vec<usize>, Vec<u16>), IoError> {
    read_primary_as(path)
}

/// Reads a keyword of the primary header.
fn read_key<T: fitsio::headers::ReadsKey>(path: &Path, key: &str) -> Result<T, IoError> {
    let mut f = FitsFile::open(IoError::utf8(path)?).map_err(|e| fits_err(path, e))?;
    let hdu = f.primary_hdu().map_err(|e| fits_err(path, e))?;
    hdu.read_key::<T>(&mut f, key)
        .map_err(|e| fits_err(path, format!("key {key}: {e}")))
}

/// Reads a float keyword of the primary header.
pub fn read_key_f64(path: &Path, key: &str) -> Result<f64, IoError> {
    read_key(path, key)
}

/// Reads a string keyword of the primary header.
pub fn read_key_string(path: &Path, key: &str) -> Result<String, IoError> {
    read_key(path, key)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cubes_round_trip_with_astropy_axis_order_and_keys() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.fits");
        let planes: Vec<Array2<f64>> = (0..3)
            .map(|k| Array2::from_shape_fn((4, 5), |(y, x)| (100 * k + 10 * y + x) as f64))
            .collect();
        write_cube(
            &p,
            &planes,
            &[Key::Float("SAMPLING", 4.0, "px per lambda/D")],
        )
        .unwrap();
        let (shape, data) = read_primary(&p).unwrap();
        assert_eq!(shape, vec![3, 4, 5]);
        // plane 1, row 2, column 3 in C order
        assert_eq!(data[20 + 2 * 5 + 3], 123.0);
        assert_eq!(read_key_f64(&p, "SAMPLING").unwrap(), 4.0);
        let mut f = FitsFile::open(&p).unwrap();
        assert!(f
            .primary_hdu()
            .unwrap()
            .read_key::<String>(&mut f, "EXTNAME")
            .is_err());
    }
}
