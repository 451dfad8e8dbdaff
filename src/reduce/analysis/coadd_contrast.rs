//! The co-added dark hole as astronomers plot it (the paper's Fig. 3c convention): the
//! registered co-add ([`crate::reduce::analysis::stacks::Coadd`]) in units of the
//! unaberrated peak at the frames' mean flux (the `contrast` stage's normalisation), its
//! azimuthal mean and 1-sigma scatter in annuli over the hole's angular span (the pixels the
//! stage leaves out left out), and the 5-sigma curve, beside the per-frame contrast's mean.
//! Runs wherever a reduction has a co-add and a `contrast` stage.

use crate::optics::metrics::RadialBin;
use crate::reduce::reduction::ReducedArchive;
use crate::reduce::stages::contrast::{Contrast, DarkHole};
use crate::reduce::stages::detrend::Flux;

/// The co-add's radial contrast.
#[derive(Debug, Clone, PartialEq)]
pub struct CoaddContrast {
    /// Annuli of the co-add, in units of the peak; `std` the pixels' scatter in each.
    pub bins: Vec<RadialBin>,
    /// Frames co-added.
    pub frames: usize,
    /// The mean of the accepted frames' `dark_hole_contrast`, in the same units.
    pub per_frame_mean: f64,
    /// The design's own noise-free curve (APP and hologram, as `design build` draws it).
    pub floor: Vec<RadialBin>,
    pub design: String,
}

impl CoaddContrast {
    /// The 5-sigma contrast of annulus `b`: five times its pixels' scatter (no small-sample
    /// correction).
    pub fn five_sigma(b: &RadialBin) -> f64 {
        5.0 * b.std
    }
}

/// The analysis; none without a co-add, a contrast stage or accepted frames with a flux.
pub fn analyse(archive: &ReducedArchive) -> Option<CoaddContrast> {
    let coadd = archive.coadd.as_ref()?;
    let stage = archive.stage::<Contrast>()?;
    let accepted = || archive.rows.iter().filter(|r| r.rejection.is_none());
    let fluxes: Vec<f64> = accepted()
        .filter_map(|r| r.get::<Flux>().map(|f| f.0))
        .collect();
    if fluxes.is_empty() {
        return None;
    }
    let flux = fluxes.iter().sum::<f64>() / fluxes.len() as f64;
    let top = flux * stage.peak_per_flux;
    let contrasts: Vec<f64> = accepted()
        .filter_map(|r| r.get::<DarkHole>().map(|d| d.contrast))
        .filter(|c| c.is_finite())
        .collect();
    let per_frame_mean = contrasts.iter().sum::<f64>() / contrasts.len() as f64;
    let img = coadd.image.mapv(|v| v / top);
    let sensor = &archive.setup.sensor;
    Some(CoaddContrast {
        bins: stage.radial(&img, coadd.star_px),
        frames: coadd.frames,
        per_frame_mean,
        floor: crate::sensing::dark_hole::measure(sensor, &stage.app, None).cmws,
        design: sensor.design.name.clone(),
    })
}
