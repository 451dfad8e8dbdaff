//! Dark-hole contrast of a coronagraphic design with and without the hologram (paper Fig. 4):
//! azimuthal mean and 1-sigma over the dark-hole sector against radius, each PSF normalised
//! to its own on-axis peak (the APP PSF's, or the cMWS zeroth order's).

use crate::design::app::AppSpec;
use crate::design::{Optics, Sensor};
use crate::io::table::{write_csv, Table};
use crate::io::IoError;
use crate::optics::focal::FocalGrid;
use crate::optics::metrics::{radial_profile, RadialBin};
use crate::report::plots::{line_plot, LinePlot, Series};
use ndarray::Array2;
use plotters::style::RGBColor;
use std::path::Path;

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

/// `radius_lod, app_mean, app_std, cmws_mean, cmws_std`.
/// The curves as a table; with `compensated` (the same design with its APP re-optimised
/// through the hologram), its cMWS curve too.
pub fn write_table(
    c: &Contrast,
    compensated: Option<&Contrast>,
    path: &Path,
) -> Result<(), IoError> {
    let col =
        |bins: &[RadialBin], f: fn(&RadialBin) -> f64| bins.iter().map(f).collect::<Vec<f64>>();
    let mut t = Table::new()
        .f64("radius_lod", col(&c.app, |b| b.radius_lod))
        .f64("app_mean", col(&c.app, |b| b.mean))
        .f64("app_std", col(&c.app, |b| b.std))
        .f64("cmws_mean", col(&c.cmws, |b| b.mean))
        .f64("cmws_std", col(&c.cmws, |b| b.std));
    if let Some(k) = compensated {
        t = t
            .f64("cmws_compensated_mean", col(&k.cmws, |b| b.mean))
            .f64("cmws_compensated_std", col(&k.cmws, |b| b.std));
    }
    write_csv(&mut t.frame(), path)
}

/// Mean (thick) and mean + 1 sigma (thin, dashed) in log10, APP alone and with hologram,
/// and with `compensated`'s cMWS where given.
pub fn write_plot(
    c: &Contrast,
    compensated: Option<&Contrast>,
    title: &str,
    path: &Path,
) -> Result<(), IoError> {
    let lg = |v: f64| v.max(1e-12).log10();
    let mut series = Vec::new();
    let mut lo = f64::INFINITY;
    let mut curves = vec![
        (&c.app, "APP alone", RGBColor(40, 160, 60)),
        (&c.cmws, "APP + hologram (cMWS)", RGBColor(30, 90, 200)),
    ];
    if let Some(k) = compensated {
        curves.push((
            &k.cmws,
            "cMWS, APP re-optimised through the hologram",
            RGBColor(200, 60, 30),
        ));
    }
    for (bins, name, color) in curves {
        let mean: Vec<(f64, f64)> = bins.iter().map(|b| (b.radius_lod, lg(b.mean))).collect();
        lo = mean.iter().map(|p| p.1).fold(lo, f64::min);
        series.push(Series {
            name: Some(name.into()),
            points: mean,
            color,
            width: 3,
            dashed: false,
        });
        series.push(Series {
            name: None,
            points: bins
                .iter()
                .map(|b| (b.radius_lod, lg(b.mean + b.std)))
                .collect(),
            color,
            width: 1,
            dashed: true,
        });
    }
    let (r0, r1) = (
        c.app.first().map_or(0.0, |b| b.radius_lod),
        c.app.last().map_or(1.0, |b| b.radius_lod),
    );
    line_plot(
        path,
        &LinePlot {
            markers: Vec::new(),
            title: title.to_string(),
            x_label: "radius (lambda/D)".into(),
            y_label: "log10 contrast (dashed: mean + 1 sigma)".into(),
            x_range: (r0, r1),
            y_range: (lo.floor() - 0.5, -2.0),
            series,
        },
    )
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
