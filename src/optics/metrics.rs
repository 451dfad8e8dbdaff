//! PSF metrics: Strehl (peak ratio), azimuthal radial profile and encircled energy.

use super::focal::FocalGrid;
use ndarray::Array2;

/// Peak of `psf` (Strehl units) at the sample nearest `centre`: the Strehl ratio when the
/// reference is the unaberrated PSF at the same sampling.
pub fn strehl_at(psf: &Array2<f64>, grid: &FocalGrid, centre: (f64, f64)) -> Option<f64> {
    grid.index_of(centre.0, centre.1).map(|ix| psf[ix])
}

/// Flux inside a disc (weights from [`FocalGrid::disc_weights`]), Strehl units x (lambda0/D)^2.
pub fn disc_flux(psf: &Array2<f64>, grid: &FocalGrid, centre: (f64, f64), radius_lod: f64) -> f64 {
    let w = grid.disc_weights(centre, radius_lod, 16);
    (psf * &w).sum() * grid.pixel_area()
}

/// Fraction of `total_flux` inside radius `radius_lod` of `centre`.
pub fn encircled_energy(
    psf: &Array2<f64>,
    grid: &FocalGrid,
    centre: (f64, f64),
    radius_lod: f64,
    total_flux: f64,
) -> f64 {
    disc_flux(psf, grid, centre, radius_lod) / total_flux
}

/// One radial bin of a profile.
#[derive(Debug, Clone, PartialEq)]
pub struct RadialBin {
    pub radius_lod: f64,
    pub mean: f64,
    pub std: f64,
    pub count: usize,
}

/// Azimuthal mean and standard deviation in annuli of width `bin_lod` around `centre`,
/// optionally restricted to the position angles (radians, counter-clockwise from +u) for which
/// `sector` is true.
pub fn radial_profile(
    psf: &Array2<f64>,
    grid: &FocalGrid,
    centre: (f64, f64),
    bin_lod: f64,
    sector: Option<&dyn Fn(f64) -> bool>,
) -> Vec<RadialBin> {
    let samples = psf.indexed_iter().filter_map(|((j, i), &v)| {
        let (du, dv) = (grid.u(i) - centre.0, grid.v(j) - centre.1);
        let keep = sector.is_none_or(|keep| keep(dv.atan2(du)));
        keep.then(|| (du.hypot(dv), v))
    });
    radial_bins(samples, bin_lod)
}

/// Mean and standard deviation of `(radius, value)` samples in annuli of width `bin_lod`
/// from 0; empty annuli left out.
pub fn radial_bins(samples: impl Iterator<Item = (f64, f64)>, bin_lod: f64) -> Vec<RadialBin> {
    let mut sums: Vec<(f64, f64, usize)> = Vec::new();
    for (r, v) in samples {
        let b = (r / bin_lod).floor() as usize;
        if sums.len() <= b {
            sums.resize(b + 1, (0.0, 0.0, 0));
        }
        sums[b].0 += v;
        sums[b].1 += v * v;
        sums[b].2 += 1;
    }
    sums.into_iter()
        .enumerate()
        .filter(|(_, s)| s.2 > 0)
        .map(|(b, (s, s2, c))| {
            let mean = s / c as f64;
            RadialBin {
                radius_lod: (b as f64 + 0.5) * bin_lod,
                mean,
                std: (s2 / c as f64 - mean * mean).max(0.0).sqrt(),
                count: c,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests;
