//! The dark-hole contrast of a coronagraphic sensor with and without the hologram (paper
//! Fig. 4): azimuthal mean and 1-sigma over the dark-hole sector against radius, and the mean
//! over the whole designed hole, each PSF normalised to its own on-axis peak (the APP PSF's,
//! or the cMWS zeroth order's). `products::contrast` writes them.

use crate::design::app::AppSpec;
use crate::optics::focal::FocalGrid;
use crate::optics::metrics::{radial_profile, RadialBin};
use crate::sensing::{Optics, Sensor};
use ndarray::Array2;

/// Degrees trimmed from each side of the sector for the radial curves (the paper averaged
/// 170 of 180 degrees), away from the dark hole's straight edges.
pub const EDGE_MARGIN_DEG: f64 = 5.0;

/// Radial bin width (lambda0/D).
pub const BIN_LOD: f64 = 0.25;

/// Contrast curves and whole-dark-hole means.
pub struct Contrast {
    pub app: Vec<RadialBin>,
    pub cmws: Vec<RadialBin>,
    /// Mean contrast over the whole designed dark hole, APP alone.
    pub mean_app: f64,
    /// The same with the hologram multiplexed.
    pub mean_cmws: f64,
}

/// Computes the contrast of `sensor` (which must carry an APP) for an aberration `opd`.
pub fn measure(sensor: &Sensor, spec: &AppSpec, opd: Option<&Array2<f64>>) -> Contrast {
    let q = sensor.design.picture_sampling_px_per_lod;
    let grid = FocalGrid::centred(q, spec.outer_lod + 1.0);
    let app = normalised(sensor.psf(opd, &grid, Optics::Coronagraph), &grid);
    let cmws = normalised(sensor.psf(opd, &grid, Optics::Full), &grid);
    Contrast {
        app: curve(&app, &grid, spec),
        cmws: curve(&cmws, &grid, spec),
        mean_app: dark_hole_mean(&app, &grid, spec),
        mean_cmws: dark_hole_mean(&cmws, &grid, spec),
    }
}

fn normalised(psf: Array2<f64>, grid: &FocalGrid) -> Array2<f64> {
    let peak = psf[grid.index_of(0.0, 0.0).expect("centred grid")];
    psf / peak
}

/// The radial curve over the dark-hole sector (edges trimmed), within its radii.
pub fn curve(psf: &Array2<f64>, grid: &FocalGrid, spec: &AppSpec) -> Vec<RadialBin> {
    let sector = |t: f64| spec.in_inner_sector(t, EDGE_MARGIN_DEG);
    radial_profile(psf, grid, (0.0, 0.0), BIN_LOD, Some(&sector))
        .into_iter()
        .filter(|b| b.radius_lod >= spec.inner_lod && b.radius_lod <= spec.outer_lod)
        .collect()
}

/// Mean over every sample inside the designed dark hole.
pub fn dark_hole_mean(psf: &Array2<f64>, grid: &FocalGrid, spec: &AppSpec) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for ((j, i), v) in psf.indexed_iter() {
        if spec.in_dark_hole(grid.u(i), grid.v(j)) {
            s += v;
            n += 1;
        }
    }
    s / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_a_app_digs_its_dark_hole_and_the_hologram_fills_it() {
        let s = &crate::test_support::sensor_a().0;
        let c = measure(s, s.design.app.as_ref().unwrap(), None);
        // the bound for the APP alone (goal 1e-6), evaluated at 4 px per lambda/D,
        // finer than the 3 px per lambda/D the optimiser used
        assert!(c.mean_app <= 1e-5, "APP alone: {:.2e}", c.mean_app);
        // the binary hologram's intermodulation halo raises the floor well above the APP's
        assert!(
            c.mean_cmws > 10.0 * c.mean_app,
            "{:.2e} vs {:.2e}",
            c.mean_cmws,
            c.mean_app
        );
        assert!(
            c.app
                .iter()
                .all(|b| b.radius_lod >= 2.7 && b.radius_lod <= 6.0)
                && c.app.len() >= 10
        );
    }

    #[test]
    fn an_app_reoptimised_through_the_hologram_clears_its_scattered_light() {
        let (s, d) = crate::test_support::sensor_a_compensated();
        let spec = d.app.clone().unwrap();
        let app = s.app().unwrap();
        let first = app.uncompensated.clone().expect("compensated");
        assert!(app.history.iter().any(|i| i.through_hologram));
        let plain = s.clone().with_coronagraph(first);
        let (before, after) = (measure(&plain, &spec, None), measure(s, &spec, None));
        // the intermodulation halo (3e-4 here) is coherent with the pupil, so a phase-only
        // APP can cancel it in the dark hole: measured 2.7e-6 after 100 iterations; the
        // bound is the 1e-5, and at least a decade below the uncompensated floor
        assert!(
            after.mean_cmws < 1e-5 && after.mean_cmws < 0.1 * before.mean_cmws,
            "{:.2e} from {:.2e}",
            after.mean_cmws,
            before.mean_cmws
        );
        // and the science PSF keeps its light: the dark hole held ~1e-4 of it
        let axis = FocalGrid::centred(4.0, 0.0);
        let peak = |s: &Sensor| s.psf(None, &axis, Optics::Full)[[0, 0]];
        assert!(
            (peak(s) / peak(&plain) - 1.0).abs() < 0.05,
            "{} vs {}",
            peak(s),
            peak(&plain)
        );
    }
}
