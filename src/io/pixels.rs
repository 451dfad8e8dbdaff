//! A frame's pixels as the reduction holds them: unsigned 16-bit FITS pixels as the file stores
//! them ([`U16Be`], big-endian with BZERO 32768, turned into a value where a stage reads one),
//! `f32` where that type holds the file's physical values exactly (other 8- and 16-bit integers
//! with whole-number BZERO, 32-bit floats, mono8/mono16/32FC1 MCAP images), `f64` otherwise or
//! once a dark or a bad-pixel repair has changed them. The stages' kernels are generic over
//! [`Pixel`] and read an `&ArrayRef2` of any of them ([`with_pixels!`]): they convert a pixel
//! to `f64` where they read it, so an `f32` frame reduces to the very bits an `f64` copy of it
//! would, at half the memory traffic.

use ndarray::Array2;

/// A pixel type the kernels read.
pub trait Pixel: bytemuck::Pod + Send + Sync + 'static {
    /// The pixel's value (ADU).
    fn adu(self) -> f64;

    /// The range of `values` and whether every one is a whole number, in one pass in the
    /// pixels' own type.
    fn survey_whole(values: &[Self]) -> WholeRange;

    /// `self - lo` as an index, for a whole-number value at most 2^16 above the whole number
    /// `lo` (as [`Pixel::survey_whole`] found them).
    #[inline(always)]
    fn whole_above(self, lo: f64) -> usize {
        // v - lo + 2^52, a whole number below 2^53: its low bits are v - lo
        const TWO_52: f64 = 4_503_599_627_370_496.0;
        ((self.adu() - lo + TWO_52).to_bits() - TWO_52.to_bits()) as usize
    }
}

/// What [`Pixel::survey_whole`] finds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WholeRange {
    /// The smallest and largest values (NaN left out; +-infinity for no values).
    pub lo: f64,
    pub hi: f64,
    /// Every value a whole number. Never `true` of a fraction or a NaN; may be `false` of a
    /// whole number too large for the test (2^22 in `f32`, 2^51 in `f64`).
    pub whole: bool,
}

/// [`Pixel`] for a float type, `$rounder` being 1.5 times 2 to its mantissa's width: adding
/// and subtracting it rounds any value below a third of itself to a whole number, so a value
/// it gives back is whole, and a fraction is never given back whatever its size.
macro_rules! float_pixel {
    ($t:ty, $rounder:expr) => {
        impl Pixel for $t {
            #[inline(always)]
            fn adu(self) -> f64 {
                f64::from(self)
            }

            fn survey_whole(values: &[Self]) -> WholeRange {
                // eight lanes kept apart so that the loop vectorises
                const LANES: usize = 8;
                let mut lo = [<$t>::INFINITY; LANES];
                let mut hi = [<$t>::NEG_INFINITY; LANES];
                let mut fraction = [false; LANES];
                let chunks = values.chunks_exact(LANES);
                let rest = chunks.remainder();
                for c in chunks {
                    for k in 0..LANES {
                        let x = c[k];
                        lo[k] = if x < lo[k] { x } else { lo[k] };
                        hi[k] = if x > hi[k] { x } else { hi[k] };
                        fraction[k] |= (x + $rounder) - $rounder != x;
                    }
                }
                for (k, &x) in rest.iter().enumerate() {
                    lo[k] = if x < lo[k] { x } else { lo[k] };
                    hi[k] = if x > hi[k] { x } else { hi[k] };
                    fraction[k] |= (x + $rounder) - $rounder != x;
                }
                WholeRange {
                    lo: lo.iter().fold(f64::INFINITY, |a, &b| a.min(f64::from(b))),
                    hi: hi
                        .iter()
                        .fold(f64::NEG_INFINITY, |a, &b| a.max(f64::from(b))),
                    whole: !fraction.contains(&true),
                }
            }
        }
    };
}

float_pixel!(f32, 12_582_912.0f32);
float_pixel!(f64, 6_755_399_441_055_744.0f64);

/// An unsigned 16-bit FITS pixel as stored: a big-endian signed integer with BZERO 32768
/// (the standard's unsigned convention), so the value is the bytes read as `u16` with the top
/// bit flipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(transparent)]
pub struct U16Be(pub [u8; 2]);

impl U16Be {
    /// The pixel stored for `value` (big-endian, offset by BZERO = 32768).
    #[inline(always)]
    pub fn stored(value: u16) -> Self {
        Self((value ^ 0x8000).to_be_bytes())
    }

    /// The pixel's value.
    #[inline(always)]
    pub fn value(self) -> u16 {
        u16::from_be_bytes(self.0) ^ 0x8000
    }
}

impl Pixel for U16Be {
    #[inline(always)]
    fn adu(self) -> f64 {
        f64::from(self.value())
    }

    #[inline(always)]
    fn whole_above(self, lo: f64) -> usize {
        usize::from(self.value()) - lo as usize
    }

    fn survey_whole(values: &[Self]) -> WholeRange {
        let (lo, hi) = values.iter().fold((u16::MAX, u16::MIN), |(lo, hi), p| {
            (lo.min(p.value()), hi.max(p.value()))
        });
        match values.is_empty() {
            true => WholeRange {
                lo: f64::INFINITY,
                hi: f64::NEG_INFINITY,
                whole: true,
            },
            false => WholeRange {
                lo: f64::from(lo),
                hi: f64::from(hi),
                whole: true,
            },
        }
    }
}

/// What the reader found while decoding a frame of whole-number pixels (ADU): enough for
/// detrend's survey without another pass over the frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// The pixels' sum (exact: whole numbers far below 2^53).
    pub sum: f64,
    pub min: f64,
    pub max: f64,
}

/// A frame's pixels, `(rows, columns)`.
#[derive(Debug, Clone, PartialEq)]
pub enum Pixels {
    U16(Array2<U16Be>),
    F32(Array2<f32>),
    F64(Array2<f64>),
}

/// A filed frame's buffer, for the reader to read the next frames into.
#[derive(Debug)]
pub enum Buffer {
    U16(Vec<U16Be>),
    F32(Vec<f32>),
}

/// Runs `$body` with `$img` bound to the frame's pixels (an `&ArrayRef2` of their type),
/// whichever their type.
#[macro_export]
macro_rules! with_pixels {
    ($pixels:expr, $img:ident => $body:expr) => {
        match $pixels {
            $crate::io::pixels::Pixels::U16(a) => {
                let $img: &ndarray::ArrayRef2<_> = a;
                $body
            }
            $crate::io::pixels::Pixels::F32(a) => {
                let $img: &ndarray::ArrayRef2<_> = a;
                $body
            }
            $crate::io::pixels::Pixels::F64(a) => {
                let $img: &ndarray::ArrayRef2<_> = a;
                $body
            }
        }
    };
}

impl Pixels {
    pub fn dim(&self) -> (usize, usize) {
        with_pixels!(self, a => a.dim())
    }

    pub fn len(&self) -> usize {
        with_pixels!(self, a => a.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn nrows(&self) -> usize {
        self.dim().0
    }

    pub fn ncols(&self) -> usize {
        self.dim().1
    }

    /// The pixel at `(row, column)` (ADU).
    pub fn at(&self, i: (usize, usize)) -> f64 {
        with_pixels!(self, a => a[i].adu())
    }

    /// The pixels as `f64`, converted in place on first use (a dark subtracted or a bad
    /// pixel repaired is no longer exact in `f32`).
    pub fn make_f64(&mut self) -> &mut Array2<f64> {
        if !matches!(self, Self::F64(_)) {
            *self = Self::F64(self.to_f64());
        }
        match self {
            Self::F64(a) => a,
            _ => unreachable!("converted above"),
        }
    }

    /// A copy as `f64`.
    pub fn to_f64(&self) -> Array2<f64> {
        with_pixels!(self, a => a.mapv(Pixel::adu))
    }

    /// The buffer, for reuse by the reader once the frame is filed.
    pub fn into_buffer(self) -> Option<Buffer> {
        match self {
            Self::U16(a) if a.is_standard_layout() => {
                Some(Buffer::U16(a.into_raw_vec_and_offset().0))
            }
            Self::F32(a) if a.is_standard_layout() => {
                Some(Buffer::F32(a.into_raw_vec_and_offset().0))
            }
            Self::U16(_) | Self::F32(_) | Self::F64(_) => None,
        }
    }
}

impl From<Array2<f64>> for Pixels {
    fn from(a: Array2<f64>) -> Self {
        Self::F64(a)
    }
}

impl From<&Array2<u16>> for Pixels {
    /// A camera's frame, stored as a FITS file holds it.
    fn from(a: &Array2<u16>) -> Self {
        Self::U16(a.mapv(U16Be::stored))
    }
}

impl From<Array2<f32>> for Pixels {
    fn from(a: Array2<f32>) -> Self {
        Self::F32(a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stored_pixel_finds_its_bin_as_its_value_does() {
        for (v, lo) in [
            (0u16, 0.0),
            (1, 0.0),
            (40_000, 39_000.0),
            (65_535, 0.0),
            (65_535, 65_535.0),
        ] {
            let expected = (f64::from(v) - lo) as usize;
            assert_eq!(U16Be::stored(v).whole_above(lo), expected);
            assert_eq!(f32::from(v).whole_above(lo), expected);
            assert_eq!(f64::from(v).whole_above(lo), expected);
        }
    }

    #[test]
    fn a_value_stored_as_fits_16_bit_reads_back() {
        for v in [0u16, 1, 100, 32767, 32768, 40000, 65535] {
            let s = U16Be::stored(v);
            assert_eq!(s.value(), v);
            // as a FITS file holds it: big-endian signed, BZERO 32768
            assert_eq!(i16::from_be_bytes(s.0) as i32 + 32768, v as i32);
        }
    }
}
