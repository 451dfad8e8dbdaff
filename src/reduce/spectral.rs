//! Broadband radial spectral binning (paper Sec. 4.3, PHYSICS.md Sec. 8). In broadband light
//! every copy is a radial spectrum: the light of wavelength `lambda` lands at
//! `u_k lambda / lambda0` with a core of `1.22 lambda / D`. For each wavelength bin the
//! photometric discs follow it there, so one frame gives `I_k+-(lambda)` per bin. The bias is
//! geometric (achromatic) and the disc scales with the core, so the design's response at
//! lambda0 turns a bin's metric into `a_k(lambda)` in radians at that wavelength; a physical
//! wavefront error of `W_k` nm reads `a_k(lambda) = 2 pi W_k / lambda`.

use super::photometry::{copy_discs, disc_fluxes, metric};
use super::register::Geometry;
use super::stage::{FrameRecord, Rejection, Stage};
use super::stages::Model;
use std::sync::Arc;

/// Bin centres (nm) of width `step` across `[from, to]`.
pub fn bin_centres(from: f64, to: f64, step: f64) -> Vec<f64> {
    let n = ((to - from) / step).floor().max(0.0) as usize;
    (0..n).map(|i| from + (i as f64 + 0.5) * step).collect()
}

/// Measures `I_k+-` of every copy in every bin; stored in the frame record as
/// `[bin 0: (mode 0 +, mode 0 -), ...]`.
pub struct SpectralBins {
    pub label: String,
    pub model: Arc<Model>,
    /// The geometry at lambda0: the solved offset and rotation with the nominal scale (the
    /// solved scale belongs to the band's effective wavelength).
    pub geometry: Geometry,
    pub centres_nm: Vec<f64>,
    pub lambda0_nm: f64,
}

impl Stage for SpectralBins {
    fn label(&self) -> &str {
        &self.label
    }

    fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
        let m = &self.model;
        let shift = if f.shift_px.0.is_finite() {
            f.shift_px
        } else {
            (0.0, 0.0)
        };
        f.spectral = self
            .centres_nm
            .iter()
            .map(|&l| {
                let k = l / self.lambda0_nm;
                let at: Vec<(f64, f64)> = m.positions.iter().map(|u| (u.0 * k, u.1 * k)).collect();
                let discs = copy_discs(&at, &self.geometry, shift, m.radius_lod * k);
                disc_fluxes(&f.image, &discs, 0, 0, f.background)
            })
            .collect();
        Ok(())
    }
}

/// The binned result of many frames.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Spectrum {
    pub centres_nm: Vec<f64>,
    /// Relative transmission: the copies' summed flux per bin over its largest value.
    pub transmission: Vec<f64>,
    /// `a[bin][mode]`, radians RMS at the bin's wavelength.
    pub a: Vec<Vec<f64>>,
    /// Per mode, `W_k` (nm) of the fit `a_k(lambda) = 2 pi W_k / lambda` and its 1-sigma error.
    pub w_nm: Vec<(f64, f64)>,
}

/// Sums the bins of `frames` (accepted ones) and reconstructs every bin.
pub fn spectrum(frames: &[&FrameRecord], model: &Model, centres_nm: &[f64]) -> Option<Spectrum> {
    let nb = centres_nm.len();
    let nm = model.sensor.basis.len();
    let mut sum = vec![vec![(0.0, 0.0); nm]; nb];
    let mut used = 0usize;
    for f in frames
        .iter()
        .filter(|f| f.rejection.is_none() && f.spectral.len() == nb)
    {
        for (b, bins) in f.spectral.iter().enumerate() {
            for (k, &(p, q)) in bins.iter().enumerate() {
                sum[b][k].0 += p;
                sum[b][k].1 += q;
            }
        }
        used += 1;
    }
    if used == 0 || nb == 0 {
        return None;
    }
    let flux: Vec<f64> = sum
        .iter()
        .map(|b| b.iter().map(|(p, q)| p + q).sum())
        .collect();
    let peak = flux.iter().copied().fold(f64::MIN, f64::max);
    let a: Vec<Vec<f64>> = sum
        .iter()
        .map(|b| model.rm.reconstruct(&metric(b)))
        .collect();
    let w_nm = (0..nm)
        .map(|k| {
            // least squares of a = W x with x = 2 pi / lambda, over bins with light
            let pts: Vec<(f64, f64)> = (0..nb)
                .filter(|&b| flux[b] > 0.05 * peak && a[b][k].is_finite())
                .map(|b| (2.0 * std::f64::consts::PI / centres_nm[b], a[b][k]))
                .collect();
            let sxx: f64 = pts.iter().map(|p| p.0 * p.0).sum();
            let w = pts.iter().map(|p| p.0 * p.1).sum::<f64>() / sxx;
            let rss: f64 = pts.iter().map(|p| (p.1 - w * p.0).powi(2)).sum();
            let err = (rss / (pts.len().max(2) - 1) as f64 / sxx).sqrt();
            (w, err)
        })
        .collect();
    Some(Spectrum {
        centres_nm: centres_nm.to_vec(),
        transmission: flux.iter().map(|f| f / peak).collect(),
        a,
        w_nm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twenty_nanometre_bins_tile_the_bessel_r_band() {
        let c = bin_centres(550.0, 900.0, 20.0);
        assert_eq!(c.len(), 17);
        assert_eq!((c[0], c[16]), (560.0, 880.0));
    }
}
