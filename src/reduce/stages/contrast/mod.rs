//! `contrast`: the dark-hole contrast of each frame, the quantity a cMWS exists to improve.
//! The mean offset-subtracted intensity over the design's APP dark hole (its inner and outer
//! radius and opening about the registered star, the optical axis, scaled to the pipeline's
//! wavelength; the copies' photometric apertures and any ghosts named in `exclude_lod` left
//! out), over the unaberrated zeroth order's on-axis intensity at the frame's flux (the
//! design's PSF peak per unit of its light on the detector, times the frame's flux): the
//! normalisation of `design build`'s dark-hole mean, so that an aberrated frame's contrast is
//! not inflated by 1/Strehl. With the 1-sigma spread of the hole's pixels. A design without
//! an APP has no dark hole and is refused. Columns: `dark_hole_contrast`,
//! `dark_hole_contrast_sigma` (both in units of that peak); stacks carry the contrast's mean
//! and standard error. With a `zone` (a disc of the hole a Fourier-zone sensor clears), also
//! `zone_contrast` (frames only): the same mean over the hole's pixels inside that disc.

use crate::design::app::AppSpec;
use crate::optics::metrics::{radial_bins, RadialBin};
use crate::reduce::stage::{FrameRecord, Rejection, Stage};
use crate::reduce::stages::detrend::Flux;
use crate::reduce::stages::register::geometry::Geometry;
use crate::reduce::stages::register::shift_of;
use crate::reduce::stages::{column, Column, Context, Invalid, Kind, Measure, Params};
use crate::sensing::{dark_hole, Sensor};
use ndarray::Array2;
use serde::{Deserialize, Serialize};

pub const KIND: Kind = Kind {
    name: "contrast",
    parse: crate::reduce::stages::parse::<ContrastParams>,
    columns,
    columns_always: false,
    measures: &[Measure {
        name: "dark_hole_contrast",
        title: "dark-hole contrast (of the peak)",
        value: |f| f.get::<DarkHole>().map(|d| d.contrast),
        log10: true,
    }],
    units: &[
        ("dark_hole_contrast", "of peak"),
        ("dark_hole_contrast_sigma", "of peak"),
        ("sem_dark_hole_contrast", "of peak"),
        ("zone_contrast", "of peak"),
    ],
    required: false,
};

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ContrastParams {
    /// Focal offsets (lambda0/D) of ghosts in the dark hole to leave out.
    #[serde(default)]
    pub exclude_lod: Vec<[f64; 2]>,
    /// Radius (lambda0/D) of the discs left out at `exclude_lod`.
    #[serde(default = "default_radius")]
    pub exclude_radius_lod: f64,
    /// A disc of the hole whose contrast is also measured (`zone_contrast`).
    #[serde(default)]
    pub zone: Option<Zone>,
}

/// A disc of the dark hole, in lambda0/D from the star.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Zone {
    pub centre_lod: [f64; 2],
    pub radius_lod: f64,
}

impl Zone {
    fn holds(&self, u: (f64, f64)) -> bool {
        (u.0 - self.centre_lod[0]).hypot(u.1 - self.centre_lod[1]) <= self.radius_lod
    }
}

fn default_radius() -> f64 {
    1.5
}

impl Params for ContrastParams {
    fn check(&self) -> Result<(), Invalid> {
        Invalid::unless_positive("exclude_radius_lod", self.exclude_radius_lod)?;
        match self.zone {
            Some(z) => Invalid::unless_positive("zone.radius_lod", z.radius_lod),
            None => Ok(()),
        }
    }

    fn uses_detector_psf(&self) -> bool {
        true
    }

    fn build(&self, label: &str, ctx: &Context) -> Result<Option<Box<dyn Stage>>, Invalid> {
        let s = ctx.setup;
        let total = ctx.detector_psf().sum();
        Ok(Some(Box::new(Contrast::new(
            label, &s.sensor, s.geometry, self, total,
        )?)))
    }
}

/// A frame's dark-hole contrast.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DarkHole {
    /// Mean intensity over the hole, in units of the zeroth order's peak.
    pub contrast: f64,
    /// The 1-sigma spread of the hole's pixels, in the same units.
    pub sigma: f64,
    /// Pixels averaged.
    pub pixels: usize,
    /// The mean over the hole's pixels in the stage's zone, in the same units (none without
    /// a zone).
    pub zone: Option<f64>,
}

/// The stage.
pub struct Contrast {
    pub label: String,
    pub geometry: Geometry,
    pub app: AppSpec,
    /// The observed over the design wavelength: the hole's radii scale with it.
    pub wavelength_ratio: f64,
    /// Discs `(centre, radius)` in lambda0/D left out of the hole: the copies' apertures and
    /// the ghosts.
    pub left_out: Vec<((f64, f64), f64)>,
    /// The unaberrated PSF's on-axis intensity per unit of its light on the detector: times
    /// a frame's flux, the peak its contrast is in units of.
    pub peak_per_flux: f64,
    pub zone: Option<Zone>,
}

impl Contrast {
    /// The stage for `sensor` placed on the detector by `geometry`, whose unaberrated PSF puts
    /// `detector_total` of its light on the detector (the sum of
    /// [`Context::detector_psf`]); refused for a design without an APP.
    pub fn new(
        label: &str,
        sensor: &Sensor,
        geometry: Geometry,
        p: &ContrastParams,
        detector_total: f64,
    ) -> Result<Self, Invalid> {
        let Some(app) = sensor.design.app.clone() else {
            return Err(Invalid::new(
                "",
                &sensor.design.name,
                "the design has no APP, so no dark hole to measure",
            ));
        };
        if let Some(z) = p.zone {
            let k = sensor.observed_ratio();
            let [u, v] = z.centre_lod;
            if !app.in_dark_hole(u / k, v / k) {
                return Err(Invalid::new(
                    "zone.centre_lod",
                    format!("{:?}", z.centre_lod),
                    "is outside the design's dark hole",
                ));
            }
        }
        let r = sensor.aperture_radius_lod();
        let mut left_out: Vec<((f64, f64), f64)> = sensor
            .aperture_centres_lod()
            .into_iter()
            .map(|u| (u, r))
            .collect();
        left_out.extend(
            p.exclude_lod
                .iter()
                .map(|h| ((h[0], h[1]), p.exclude_radius_lod)),
        );
        Ok(Self {
            label: label.into(),
            geometry,
            app,
            wavelength_ratio: sensor.observed_ratio(),
            left_out,
            peak_per_flux: on_axis(sensor, geometry.scale_px_per_lod) / detector_total,
            zone: p.zone,
        })
    }

    /// Whether the pixel at focal position `u` (lambda0/D from the star) is averaged.
    fn counts(&self, u: (f64, f64)) -> bool {
        let k = self.wavelength_ratio;
        self.app.in_dark_hole(u.0 / k, u.1 / k)
            && self
                .left_out
                .iter()
                .all(|(c, r)| (u.0 - c.0).hypot(u.1 - c.1) > *r)
    }

    /// The radial contrast of `img` (already in units of the peak) about the star at pixel
    /// `star`: the azimuthal mean and 1-sigma in annuli of [`dark_hole::BIN_LOD`] over the
    /// dark hole's span less [`dark_hole::EDGE_MARGIN_DEG`] on each side (as `design build`'s
    /// curves), the pixels the stage leaves out left out, against separation in the hole's
    /// own lambda/D.
    pub fn radial(&self, img: &Array2<f64>, star: (f64, f64)) -> Vec<RadialBin> {
        let k = self.wavelength_ratio;
        let samples = img.indexed_iter().filter_map(|((y, x), &v)| {
            let u = self.focal(x as f64, y as f64, star);
            let (du, dv) = (u.0 / k, u.1 / k);
            let r = du.hypot(dv);
            let kept = r >= self.app.inner_lod
                && r <= self.app.outer_lod
                && self
                    .app
                    .in_inner_sector(dv.atan2(du), dark_hole::EDGE_MARGIN_DEG)
                && self.counts(u);
            kept.then_some((r, v))
        });
        radial_bins(samples, dark_hole::BIN_LOD)
    }

    /// The star's pixel in frame `f`: the geometry's offset moved by the registered shift.
    pub fn star(&self, f: &FrameRecord) -> (f64, f64) {
        let shift = shift_of(f);
        (
            self.geometry.offset_px.0 + shift.0,
            self.geometry.offset_px.1 + shift.1,
        )
    }

    /// The focal position (lambda0/D) of pixel `(x, y)` for a star at pixel `star`.
    fn focal(&self, x: f64, y: f64, star: (f64, f64)) -> (f64, f64) {
        let (s, c) = self.geometry.rotation_rad.sin_cos();
        let k = self.geometry.scale_px_per_lod;
        let (dx, dy) = ((x - star.0) / k, (y - star.1) / k);
        (c * dx + s * dy, -s * dx + c * dy)
    }
}

impl Stage for Contrast {
    fn label(&self) -> &str {
        &self.label
    }

    fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
        let star = self.star(f);
        let bg = f.background;
        let flux = f
            .get::<Flux>()
            .ok_or_else(|| Rejection("no flux: the contrast needs a detrend stage".into()))?;
        let top = flux.0 * self.peak_per_flux;
        let (ny, nx) = f.image.dim();
        let reach = self.app.outer_lod * self.wavelength_ratio * self.geometry.scale_px_per_lod;
        let span = |c: f64, n: usize| {
            let lo = (c - reach).floor().max(0.0) as usize;
            let hi = ((c + reach).ceil() as usize).min(n.saturating_sub(1));
            lo..=hi
        };
        let (mut sum, mut sq, mut n) = (0.0, 0.0, 0usize);
        let (mut zone_sum, mut zone_n) = (0.0, 0usize);
        for y in span(star.1, ny) {
            for x in span(star.0, nx) {
                let u = self.focal(x as f64, y as f64, star);
                if self.counts(u) {
                    let v = (f.image.at((y, x)) - bg) / top;
                    sum += v;
                    sq += v * v;
                    n += 1;
                    if self.zone.is_some_and(|z| z.holds(u)) {
                        zone_sum += v;
                        zone_n += 1;
                    }
                }
            }
        }
        let mean = sum / n as f64;
        let sigma = if n > 1 {
            ((sq - n as f64 * mean * mean) / (n - 1) as f64)
                .max(0.0)
                .sqrt()
        } else {
            f64::NAN
        };
        f.put(DarkHole {
            contrast: mean,
            sigma,
            pixels: n,
            zone: self.zone.map(|_| zone_sum / zone_n as f64),
        });
        Ok(())
    }
}

/// The unaberrated PSF's intensity on the optical axis, sampled as the detector's pixels are
/// at `q` pixels per lambda0/D.
fn on_axis(sensor: &Sensor, q: f64) -> f64 {
    let axis = crate::optics::focal::FocalGrid {
        q,
        x0: 0,
        y0: 0,
        nx: 1,
        ny: 1,
    };
    sensor.psf(None, &axis, crate::sensing::Optics::Full)[[0, 0]]
}

fn columns(rows: &[FrameRecord], _: &[String]) -> Vec<Column> {
    let zoned = rows
        .iter()
        .any(|r| r.get::<DarkHole>().is_some_and(|d| d.zone.is_some()));
    let mut cols = vec![
        (
            "dark_hole_contrast".into(),
            column(rows, |d: &DarkHole| d.contrast),
        ),
        (
            "dark_hole_contrast_sigma".into(),
            column(rows, |d: &DarkHole| d.sigma),
        ),
    ];
    if zoned {
        cols.push((
            "zone_contrast".into(),
            column(rows, |d: &DarkHole| d.zone.unwrap_or(f64::NAN)),
        ));
    }
    cols
}

#[cfg(test)]
mod tests;
