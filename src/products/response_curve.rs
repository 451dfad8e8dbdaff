//! Response curves ([`crate::sensing::response_curve`]) as a table and a picture (paper
//! Fig. 2).

use crate::io::table::{write_csv, Table};
use crate::io::IoError;
use crate::report::plots::{line_plot, LinePlot, Series};
use crate::sensing::response_curve::ResponseCurve;
use crate::sensing::Sensor;
use plotters::style::RGBColor;
use std::path::Path;

/// Writes the CSV: `amplitude`, then `a_<j>` per sensed mode (radians RMS).
pub fn write_table(sensor: &Sensor, curve: &ResponseCurve, path: &Path) -> Result<(), IoError> {
    let mut t = Table::new().f64("amplitude", curve.amplitudes.clone());
    for (k, id) in sensor.basis.ids().iter().enumerate() {
        t = t.f64(
            &format!("a_{}", id.label()),
            curve.estimates.iter().map(|e| e[k]).collect(),
        );
    }
    write_csv(&mut t.frame(), path)
}

/// The Fig. 2 picture: the 1:1 line, the aberrated mode in colour, the others in grey.
pub fn write_plot(sensor: &Sensor, curve: &ResponseCurve, path: &Path) -> Result<(), IoError> {
    let (a0, a1) = (
        curve.amplitudes[0],
        *curve.amplitudes.last().expect("non-empty"),
    );
    let (lo, hi) = (a0.min(a1), a0.max(a1));
    let est_range = curve
        .estimates
        .iter()
        .flatten()
        .fold((lo, hi), |(l, h), &v| (l.min(v), h.max(v)));
    let pad = 0.05 * (est_range.1 - est_range.0).max(1e-3);
    let ids = sensor.basis.ids();
    let mut series = vec![Series {
        name: Some("1:1".into()),
        points: vec![(lo, lo), (hi, hi)],
        color: RGBColor(200, 30, 30),
        width: 2,
        dashed: true,
    }];
    for k in (0..ids.len()).filter(|&k| k != curve.mode) {
        series.push(Series {
            name: (k == usize::from(curve.mode == 0)).then(|| "other modes".into()),
            points: curve
                .amplitudes
                .iter()
                .zip(&curve.estimates)
                .map(|(a, e)| (*a, e[k]))
                .collect(),
            color: RGBColor(150, 150, 150),
            width: 1,
            dashed: false,
        });
    }
    series.push(Series {
        name: Some(format!("{} (aberrated)", ids[curve.mode])),
        points: curve
            .amplitudes
            .iter()
            .zip(&curve.estimates)
            .map(|(a, e)| (*a, e[curve.mode]))
            .collect(),
        color: RGBColor(30, 90, 200),
        width: 3,
        dashed: false,
    });
    line_plot(
        path,
        &LinePlot {
            markers: Vec::new(),
            title: format!("{}: response to {}", sensor.design.name, ids[curve.mode]),
            x_label: format!("input a[{}] (rad RMS)", ids[curve.mode]),
            y_label: "calibrated estimate (rad RMS)".into(),
            x_range: (lo, hi),
            y_range: (est_range.0 - pad, est_range.1 + pad),
            series,
        },
    )
}
