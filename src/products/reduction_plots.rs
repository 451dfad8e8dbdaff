//! Pictures of any reduction: the co-add the geometry was solved on, with the solved
//! aperture mask drawn over it, and the modal coefficients of the accepted frames against
//! time.

use super::focus_scan::PALETTE;
use crate::io::atomic::StagedDir;
use crate::io::IoError;
use crate::reduce::reduction::ReducedArchive;
use crate::report::colormap::Colormap;
use crate::report::plots::{image_map, line_plot, Annotation, ImageMap, LinePlot, Series};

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
    let used: Vec<_> = red
        .rows
        .iter()
        .filter(|r| r.rejection.is_none() && !r.coeffs.is_empty())
        .collect();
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
                .map(|r| (r.origin.time_s, r.coeffs[k]))
                .collect(),
            color: PALETTE[k % PALETTE.len()],
            width: 1,
            dashed: false,
        })
        .collect();
    let (t0, t1) = used
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| {
            (a.min(r.origin.time_s), b.max(r.origin.time_s))
        });
    let (lo, hi) = used
        .iter()
        .flat_map(|r| r.coeffs.iter().copied())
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
    Ok(())
}
