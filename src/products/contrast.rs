//! The dark-hole contrast curves of a coronagraphic design ([`crate::sensing::dark_hole`])
//! as a table and a picture (paper Fig. 4).

use crate::io::table::{write_csv, Table};
use crate::io::IoError;
use crate::optics::metrics::RadialBin;
use crate::report::plots::{line_plot, LinePlot, Series};
use crate::sensing::dark_hole::Contrast;
use plotters::style::RGBColor;
use std::path::Path;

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

/// A radial curve as two log10 lines: its mean (`width`, named) and mean + 1 sigma (thin,
/// dashed, unnamed).
pub fn radial_series(bins: &[RadialBin], name: &str, color: RGBColor, width: u32) -> [Series; 2] {
    let lg = |v: f64| v.max(1e-12).log10();
    [
        Series {
            name: Some(name.into()),
            points: bins.iter().map(|b| (b.radius_lod, lg(b.mean))).collect(),
            color,
            width,
            dashed: false,
        },
        Series {
            name: None,
            points: bins
                .iter()
                .map(|b| (b.radius_lod, lg(b.mean + b.std)))
                .collect(),
            color,
            width: 1,
            dashed: true,
        },
    ]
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
        lo = bins.iter().map(|b| lg(b.mean)).fold(lo, f64::min);
        series.extend(radial_series(bins, name, color, 3));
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
