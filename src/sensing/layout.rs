//! A layout's figures on the sensor it makes: its copies' spacing, the grating's terms near
//! them (`Sensor::nearby_terms`), the uncalibrated response's crosstalk and conditioning,
//! the zeroth order's transmission and, with an APP, the dark hole's contrast. The loop's
//! figures, and the search that ranks layouts by them, are `sim::layout`'s.

use crate::design::{hologram, layout};
use crate::sensing::Sensor;
use serde::Serialize;

/// What a layout gives, measured on the built sensor.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LayoutFigures {
    pub layout: String,
    pub max_radius_lod: f64,
    pub min_separation_lod: f64,
    /// The strongest term within `clearance_lod` of a copy, relative to the copy peak of its
    /// own modes (`Sensor::nearby_terms`), its name and distance.
    pub worst_term_relative: f64,
    pub worst_term: String,
    pub worst_term_distance_lod: f64,
    /// Terms above 2 % of a copy peak within `clearance_lod` of a copy.
    pub terms_above_2_percent: usize,
    pub clearance_lod: f64,
    /// The largest `|G_ij / G_jj|`, `i != j`.
    pub crosstalk: f64,
    pub condition_number: f64,
    pub zeroth_order_transmission: f64,
    /// With an APP: the mean contrast over the dark hole, hologram included (of the zeroth
    /// order's peak).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dark_hole_mean_contrast: Option<f64>,
}

impl LayoutFigures {
    /// The strongest term near a copy, as a person reads it: its strength, distance and name,
    /// or that there is none within the clearance.
    pub fn worst_term_text(&self) -> String {
        if self.worst_term.is_empty() {
            return format!("none within {} lambda/D", self.clearance_lod);
        }
        format!(
            "{:.1} % of a copy peak at {:.2} lambda/D ({})",
            100.0 * self.worst_term_relative,
            self.worst_term_distance_lod,
            self.worst_term
        )
    }

    /// How a candidate ranks, better first: fewest terms above 2 % of a copy peak near a
    /// copy, then the least crosstalk, then the best conditioned.
    pub fn rank(&self, other: &Self) -> std::cmp::Ordering {
        self.terms_above_2_percent
            .cmp(&other.terms_above_2_percent)
            .then(self.crosstalk.total_cmp(&other.crosstalk))
            .then(self.condition_number.total_cmp(&other.condition_number))
    }
}

/// The figures of `sensor`, terms counted within `clearance` lambda/D of a copy.
pub fn figures(sensor: &Sensor, label: &str, clearance: f64) -> LayoutFigures {
    let rm = sensor.calibrate();
    let near: Vec<_> = sensor
        .nearby_terms()
        .into_iter()
        .filter(|t| t.distance_lod <= clearance)
        .collect();
    let worst = near.first();
    let g = &rm.g;
    let mut crosstalk: f64 = 0.0;
    for (i, row) in g.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            if i != j {
                crosstalk = crosstalk.max((v / g[j][j]).abs());
            }
        }
    }
    LayoutFigures {
        layout: label.into(),
        max_radius_lod: sensor
            .carriers
            .iter()
            .map(|p| p.0.hypot(p.1))
            .fold(0.0, f64::max),
        min_separation_lod: layout::min_separation(&sensor.copies),
        worst_term_relative: worst.map_or(0.0, |t| t.relative_to_copy_peak),
        worst_term: worst.map_or_else(String::new, |t| {
            format!("{} near {}", t.term, t.nearest_copy)
        }),
        worst_term_distance_lod: worst.map_or(f64::NAN, |t| t.distance_lod),
        terms_above_2_percent: near
            .iter()
            .filter(|t| t.relative_to_copy_peak > 0.02)
            .count(),
        clearance_lod: clearance,
        crosstalk,
        condition_number: rm.condition_number,
        zeroth_order_transmission: hologram::zeroth_order_transmission(
            sensor.pupil_phase(),
            &sensor.aperture,
        ),
        dark_hole_mean_contrast: sensor
            .design
            .app
            .as_ref()
            .map(|spec| crate::sensing::dark_hole::measure(sensor, spec, None).mean_cmws),
    }
}
