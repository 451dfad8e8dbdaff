//! Pictures of any reduction: the co-add the geometry was solved on, with the solved
//! aperture mask drawn over it, the modal coefficients of the accepted frames against
//! time (one panel per mode, with a running mean), and every stage measure (e.g. the dark-hole contrast) against time and against
//! `sigma_wfs`.

use crate::io::atomic::StagedDir;
use crate::io::IoError;
use crate::products::focus_scan::PALETTE;
use crate::reduce::reduction::ReducedArchive;
use crate::reduce::stages::Measure;
use crate::report::colormap::Colormap;
use crate::report::plots::{
    image_map, stacked_line_plots, Annotation, ImageMap, LinePlot, Markers, Series,
};
use plotters::style::RGBColor;

/// Every picture of the reduction: the geometry's beside the curves.
pub fn write(red: &ReducedArchive, stage: &StagedDir) -> Result<(), IoError> {
    let (geometry, curves) = rayon::join(
        || geometry_picture(red, stage),
        || {
            coefficient_panels(red, stage)?;
            red.measures
                .iter()
                .try_for_each(|m| measure_plot(red, m, stage))
        },
    );
    geometry.and(curves)
}

/// The co-add the geometry was solved on, with the solved aperture mask drawn over it.
fn geometry_picture(red: &ReducedArchive, stage: &StagedDir) -> Result<(), IoError> {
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
    )
}

/// Frames in the running mean of a coefficients panel: about a fiftieth of the run, at least 5.
fn running_window(frames: usize) -> usize {
    (frames / 50).max(5)
}

/// The centred running mean of `v` over `w` points (fewer at the ends).
fn running_mean(v: &[f64], w: usize) -> Vec<f64> {
    let h = w / 2;
    (0..v.len())
        .map(|i| {
            let part = &v[i.saturating_sub(h)..(i + h + 1).min(v.len())];
            part.iter().sum::<f64>() / part.len() as f64
        })
        .collect()
}

/// `coefficients.png`: small multiples, one panel per sensed mode, the accepted frames'
/// coefficient against time with its running mean, every panel on the same scale.
fn coefficient_panels(red: &ReducedArchive, stage: &StagedDir) -> Result<(), IoError> {
    let used: Vec<_> = red.readings().collect();
    if used.is_empty() {
        return Ok(());
    }
    let t: Vec<f64> = used.iter().map(|(r, _)| r.origin.time_s).collect();
    let (t0, t1) = t
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
    let (lo, hi) = used
        .iter()
        .flat_map(|(_, x)| x.coeffs.iter().copied())
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    let pad = 0.05 * (hi - lo).max(0.1);
    let w = running_window(used.len());
    let name = &red.setup.sensor.design.name;
    let panels: Vec<LinePlot> = red
        .labels()
        .iter()
        .enumerate()
        .map(|(k, id)| {
            let a: Vec<f64> = used.iter().map(|(_, x)| x.coeffs[k]).collect();
            let colour = PALETTE[k % PALETTE.len()];
            let light = RGBColor(
                ((colour.0 as u16 + 2 * 255) / 3) as u8,
                ((colour.1 as u16 + 2 * 255) / 3) as u8,
                ((colour.2 as u16 + 2 * 255) / 3) as u8,
            );
            LinePlot {
                title: if k == 0 {
                    format!("{name}: a_{id} per frame, running mean of {w} frames")
                } else {
                    format!("a_{id}")
                },
                x_label: "time (s)".into(),
                y_label: format!("a_{id} (rad RMS)"),
                x_range: (t0, t1.max(t0 + 1e-3)),
                y_range: (lo - pad, hi + pad),
                series: vec![
                    Series {
                        name: None,
                        points: t.iter().copied().zip(a.iter().copied()).collect(),
                        color: light,
                        width: 1,
                        dashed: false,
                    },
                    Series {
                        name: None,
                        points: t.iter().copied().zip(running_mean(&a, w)).collect(),
                        color: colour,
                        width: 2,
                        dashed: false,
                    },
                ],
                markers: Vec::new(),
            }
        })
        .collect();
    let sized: Vec<(&LinePlot, u32)> = panels.iter().map(|p| (p, 230)).collect();
    stacked_line_plots(&stage.path("coefficients.png"), &sized)
}

/// `<name>.png`: the accepted frames' measure against time, and against `sigma_wfs`.
fn measure_plot(red: &ReducedArchive, m: &Measure, stage: &StagedDir) -> Result<(), IoError> {
    // a measure over decades in log10 (its values at or below zero left out)
    let shown = |v: f64| if m.log10 { v.log10() } else { v };
    let points: Vec<(f64, f64, f64)> = red
        .readings()
        .filter_map(|(r, x)| Some((r.origin.time_s, x.sigma_wfs(), shown((m.value)(r)?))))
        .filter(|p| p.0.is_finite() && p.1.is_finite() && p.2.is_finite())
        .collect();
    let y_label = if m.log10 {
        format!("log10 {}", m.title)
    } else {
        m.title.to_string()
    };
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
        y_label: y_label.clone(),
        x_range: range(&mut points.iter().map(|p| p.0)),
        y_range: y,
        series: Vec::new(),
        markers: vec![dots(&|p| p.0)],
    };
    let against_wfs = LinePlot {
        title: format!("{} against the sensed wavefront", m.title),
        x_label: "sigma_wfs = sqrt(sum a_k^2) (rad RMS)".into(),
        y_label,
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
