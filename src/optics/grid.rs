//! The pupil grid: N x N square pixels across the pupil diameter D.
//!
//! Coordinates are `x/D`, `y/D` in [-0.5, 0.5]; arrays are indexed `[row, col] = [y, x]`
//! and pixel centres sit at `(i + 0.5)/N - 0.5`, so the grid is symmetric about the optical
//! axis for every N.

use ndarray::Array2;

/// A square pupil-plane grid of `n` pixels across the diameter D.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PupilGrid {
    n: usize,
}

impl PupilGrid {
    /// A grid of `n` pixels across D (`n >= 2`).
    pub fn new(n: usize) -> Self {
        assert!(n >= 2, "a pupil grid needs at least 2 pixels across");
        Self { n }
    }

    /// Pixels across D.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Pixel pitch in units of D.
    pub fn pitch(&self) -> f64 {
        1.0 / self.n as f64
    }

    /// Coordinate (in units of D) of the centre of pixel `i` along either axis.
    pub fn coord(&self, i: usize) -> f64 {
        (i as f64 + 0.5) / self.n as f64 - 0.5
    }

    /// All pixel-centre coordinates along one axis.
    pub fn coords(&self) -> Vec<f64> {
        (0..self.n).map(|i| self.coord(i)).collect()
    }

    /// Evaluates `f(x, y)` (units of D) at every pixel centre.
    pub fn map(&self, mut f: impl FnMut(f64, f64) -> f64) -> Array2<f64> {
        let c = self.coords();
        Array2::from_shape_fn((self.n, self.n), |(iy, ix)| f(c[ix], c[iy]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_centres_are_symmetric_about_the_axis() {
        let g = PupilGrid::new(8);
        let c = g.coords();
        for i in 0..8 {
            // exact in binary floating point for power-of-two N
            assert_eq!(c[i], -c[7 - i]);
        }
        assert_eq!(c[0], -0.5 + 0.5 / 8.0);
    }

    #[test]
    fn map_indexes_rows_by_y() {
        let g = PupilGrid::new(4);
        let m = g.map(|x, y| x + 10.0 * y);
        assert!(m[[3, 0]] > m[[0, 3]]);
    }
}
