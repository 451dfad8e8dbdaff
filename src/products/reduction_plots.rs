//! Pictures of any reduction: the co-add the geometry was solved on, with the solved
//! aperture mask drawn over it, the modal coefficients of the accepted frames against
//! time, and every stage measure (e.g. the dark-hole contrast) against time and against
//! `sigma_wfs`.

use super::focus_scan::PALETTE;
use crate::io::atomic::StagedDir;
use crate::io::IoError;
use crate::reduce::reduction::ReducedArchive;
use crate::reduce::stages::Measure;
use crate::report::colormap::Colormap;
use crate::report::plots::{
    image_map, line_plot, stacked_line_plots, Annotation, ImageMap, LinePlot, Markers, Series,
};

pub fn write(red: &ReducedArchive, stage: &StagedDir) -> Result<(), IoError> {
    let p = &red.setup;
    let peak = p
        .stacked
        .iter()
        .copied()
        .fold(f64::MIN, f64::max)
        .max(1e-30);
    let floor = -4.0;
    let shown = p
        .stacked
        .mapv(|v| (v / peak).max(10f64.powf(floor)).log10());
    let (ny, nx) = p.dims;
    let r = p.model.radius_lod * p.geometry.scale_px_per_lod;
    let mut annotations = Vec::new();
    for (u, label) in p.model.positions.iter().zip(&p.model.labels) {
        let (x, y) = p.geometry.to_pixel(*u);
        annotations.push(Annotation::Circle { x, y, radius: r });
        annotations.push(Annotation::Text {
            x: x - r,
            y: y + r + 6.0,
            text: label.clone(),
        });
    }
    let g = p.geometry;
    image_map(
        &stage.path("geometry.png"),
        &ImageMap {
            data: &shown,
            extent: (-0.5, nx as f64 - 0.5, -0.5, ny as f64 - 0.5),
            range: (floor, 0.0),
            colormap: Colormap::Viridis,
            title: format!(
                "{} frames: {:.3} px/(lambda/D), {:.2} deg ({})",
                p.stacked_frames,
                g.scale_px_per_lod,
                g.rotation_rad.to_degrees(),
                p.geometry_source.label()
            ),
            x_label: "column (px)".into(),
            y_label: "row (px)".into(),
            bar_label: "log10 intensity / peak".into(),
            annotations,
        },
    )?;
    let ids: Vec<String> = p.sensor.basis.ids().iter().map(|i| i.label()).collect();
    let used: Vec<_> = red.readings().collect();
    if used.is_empty() {
        return Ok(());
    }
    let series: Vec<Series> = ids
        .iter()
        .enumerate()
        .map(|(k, id)| Series {
            name: Some(format!("a_{id}")),
            points: used
                .iter()
                .map(|(r, x)| (r.origin.time_s, x.coeffs[k]))
                .collect(),
            color: PALETTE[k % PALETTE.len()],
            width: 1,
            dashed: false,
        })
        .collect();
    let (t0, t1) = used
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (r, _)| {
            (a.min(r.origin.time_s), b.max(r.origin.time_s))
        });
    let (lo, hi) = used
        .iter()
        .flat_map(|(_, x)| x.coeffs.iter().copied())
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    let pad = 0.05 * (hi - lo).max(0.1);
    line_plot(
        &stage.path("coefficients.png"),
        &LinePlot {
            title: format!("{}: modal coefficients per frame", p.sensor.design.name),
            x_label: "time (s)".into(),
            y_label: "a_j (rad RMS)".into(),
            x_range: (t0, t1.max(t0 + 1e-3)),
            y_range: (lo - pad, hi + pad),
            series,
            markers: Vec::new(),
        },
    )?;
    for m in &red.measures {
        measure_plot(red, m, stage)?;
    }
    Ok(())
}

/// `<name>.png`: the accepted frames' measure against time, and against `sigma_wfs`.
fn measure_plot(red: &ReducedArchive, m: &Measure, stage: &StagedDir) -> Result<(), IoError> {
    let points: Vec<(f64, f64, f64)> = red
        .readings()
        .filter_map(|(r, x)| Some((r.origin.time_s, x.sigma_wfs(), (m.value)(r)?)))
        .filter(|p| p.0.is_finite() && p.1.is_finite() && p.2.is_finite())
        .collect();
    if points.len() < 2 {
        return Ok(());
    }
    let range = |v: &mut dyn Iterator<Item = f64>| {
        let (lo, hi) = v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
        let pad = 0.05 * (hi - lo).max(hi.abs() * 1e-3).max(1e-30);
        (lo - pad, hi + pad)
    };
    let y = range(&mut points.iter().map(|p| p.2));
    let dots = |x: &dyn Fn(&(f64, f64, f64)) -> f64| Markers {
        name: None,
        points: points.iter().map(|p| (x(p), p.2, 0.0)).collect(),
        color: PALETTE[0],
    };
    let name = &red.setup.sensor.design.name;
    let against_time = LinePlot {
        title: format!("{name}: {} per frame", m.title),
        x_label: "time (s)".into(),
        y_label: m.title.into(),
        x_range: range(&mut points.iter().map(|p| p.0)),
        y_range: y,
        series: Vec::new(),
        markers: vec![dots(&|p| p.0)],
    };
    let against_wfs = LinePlot {
        title: format!("{} against the sensed wavefront", m.title),
        x_label: "sigma_wfs = sqrt(sum a_k^2) (rad RMS)".into(),
        y_label: m.title.into(),
        x_range: range(&mut points.iter().map(|p| p.1)),
        y_range: y,
        series: Vec::new(),
        markers: vec![dots(&|p| p.1)],
    };
    stacked_line_plots(
        &stage.path(&format!("{}.png", m.name)),
        &[(&against_time, 500), (&against_wfs, 500)],
    )
}
