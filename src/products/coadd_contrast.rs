//! The co-added dark hole's contrast curves ([`crate::reduce::analysis::coadd_contrast`]):
//! `radial_contrast.parquet` (`radius_lod`, `mean`, `std`, `five_sigma`, `pixels`, in units
//! of the unaberrated peak) and `radial_contrast.png`, on a log10 axis: the azimuthal mean
//! with its 1-sigma, the 5-sigma curve, the per-frame contrast's mean, and the design's own
//! noise-free floor.

use crate::io::atomic::StagedDir;
use crate::io::table::{write_parquet_with_units, Table};
use crate::io::IoError;
use crate::products::contrast::radial_series;
use crate::reduce::analysis::coadd_contrast::CoaddContrast;
use crate::report::plots::{line_plot, LinePlot, Series};
use plotters::style::RGBColor;

/// Writes the table and the picture into `stage`.
pub fn write(c: &CoaddContrast, stage: &StagedDir) -> Result<(), IoError> {
    let col = |f: &dyn Fn(&crate::optics::metrics::RadialBin) -> f64| {
        c.bins.iter().map(f).collect::<Vec<f64>>()
    };
    let mut t = Table::new()
        .f64("radius_lod", col(&|b| b.radius_lod))
        .f64("mean", col(&|b| b.mean))
        .f64("std", col(&|b| b.std))
        .f64("five_sigma", col(&CoaddContrast::five_sigma))
        .i64("pixels", c.bins.iter().map(|b| b.count as i64).collect())
        .frame();
    write_parquet_with_units(
        &mut t,
        &stage.path("radial_contrast.parquet"),
        |name| match name {
            "radius_lod" => "lambda/D",
            "mean" | "std" | "five_sigma" => "of peak",
            _ => "",
        },
    )?;
    if c.bins.len() < 2 {
        return Ok(());
    }
    let lg = |v: f64| v.max(1e-12).log10();
    let mut series = Vec::new();
    series.extend(radial_series(
        &c.bins,
        &format!("co-add of {} frames: azimuthal mean", c.frames),
        RGBColor(30, 90, 200),
        3,
    ));
    series.push(Series {
        name: Some("co-add: 5 sigma".into()),
        points: c
            .bins
            .iter()
            .map(|b| (b.radius_lod, lg(CoaddContrast::five_sigma(b))))
            .collect(),
        color: RGBColor(200, 60, 30),
        width: 3,
        dashed: false,
    });
    let (r0, r1) = (c.bins[0].radius_lod, c.bins[c.bins.len() - 1].radius_lod);
    series.push(Series {
        name: Some(format!("per-frame mean ({:.2e})", c.per_frame_mean)),
        points: vec![(r0, lg(c.per_frame_mean)), (r1, lg(c.per_frame_mean))],
        color: RGBColor(90, 90, 90),
        width: 2,
        dashed: true,
    });
    series.push(Series {
        name: Some("the design's floor (noise-free)".into()),
        points: c
            .floor
            .iter()
            .filter(|b| b.radius_lod >= r0 && b.radius_lod <= r1)
            .map(|b| (b.radius_lod, lg(b.mean)))
            .collect(),
        color: RGBColor(40, 160, 60),
        width: 2,
        dashed: false,
    });
    let values = series.iter().flat_map(|s| s.points.iter().map(|p| p.1));
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    line_plot(
        &stage.path("radial_contrast.png"),
        &LinePlot {
            title: format!("{}: the co-added dark hole", c.design),
            x_label: "separation (lambda/D)".into(),
            y_label: "log10 contrast (dashed blue: mean + 1 sigma)".into(),
            x_range: (r0, r1),
            y_range: (lo.floor() - 0.2, hi.ceil() + 0.2),
            series,
            markers: Vec::new(),
        },
    )
}
