//! The standard pictures of a sensor: its pupil phase and its PSF with the copies labelled.

use crate::io::IoError;
use crate::optics::focal::FocalGrid;
use crate::report::colormap::Colormap;
use crate::report::plots::{image_map, Annotation, ImageMap};
use crate::sensing::Sensor;
use ndarray::{Array2, Zip};
use std::path::Path;

/// Lowest decade shown in log-stretched PSF pictures.
pub const LOG_FLOOR: f64 = -6.0;

/// The pupil phase `phi_h (+ phi_c)` in radians, white outside the aperture.
pub fn pupil_picture(sensor: &Sensor, path: &Path) -> Result<(), IoError> {
    let mut shown = sensor.pupil_phase().clone();
    Zip::from(&mut shown)
        .and(&sensor.aperture)
        .for_each(|v, &a| {
            if a == 0.0 {
                *v = f64::NAN;
            }
        });
    let (lo, hi) = shown
        .iter()
        .filter(|v| !v.is_nan())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let hi = if hi > lo { hi } else { lo + 1.0 };
    image_map(
        path,
        &ImageMap {
            data: &shown,
            extent: (-0.5, 0.5, -0.5, 0.5),
            range: (lo, hi),
            colormap: Colormap::Viridis,
            title: format!("{}: pupil phase", sensor.design.name),
            x_label: "x / D".into(),
            y_label: "y / D".into(),
            bar_label: "phase (rad)".into(),
            annotations: Vec::new(),
        },
    )
}

/// `log10` of a PSF in Strehl units, floored at [`LOG_FLOOR`], with every copy labelled and
/// its photometric aperture drawn.
pub fn psf_picture(
    sensor: &Sensor,
    psf: &Array2<f64>,
    grid: &FocalGrid,
    title: &str,
    path: &Path,
) -> Result<(), IoError> {
    let shown = psf.mapv(|v| v.max(10f64.powf(LOG_FLOOR)).log10());
    let r = sensor.design.aperture_radius_lod;
    let mut annotations = Vec::new();
    for c in &sensor.copies {
        let (x, y) = c.position_lod;
        annotations.push(Annotation::Circle { x, y, radius: r });
        annotations.push(Annotation::Text {
            x: x - r,
            y: y + r + 1.6,
            text: sensor.copy_label(c),
        });
    }
    let half = 0.5 / grid.q;
    image_map(
        path,
        &ImageMap {
            data: &shown,
            extent: (
                grid.u(0) - half,
                grid.u(grid.nx - 1) + half,
                grid.v(0) - half,
                grid.v(grid.ny - 1) + half,
            ),
            range: (LOG_FLOOR, 0.0),
            colormap: Colormap::Viridis,
            title: title.to_string(),
            x_label: "u (lambda/D)".into(),
            y_label: "v (lambda/D)".into(),
            bar_label: "log10 intensity (Strehl units)".into(),
            annotations,
        },
    )
}
