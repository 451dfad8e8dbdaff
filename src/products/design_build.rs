//! `cmws design build`: builds a sensor from its design file, calibrates it, and writes its
//! FITS images, tables, pictures and `summary.json` into a staged output directory.

use crate::design::app::{App, AppIteration};
use crate::design::config::ReferenceKind;
use crate::design::hologram;
use crate::design::layout;
use crate::design::{ConfigError, Design};
use crate::io::fits::{self, Key};
use crate::io::table::{write_csv, write_parquet, Table};
use crate::io::{atomic, IoError};
use crate::optics::focal::FocalGrid;
use crate::optics::metrics::strehl_at;
use crate::products::contrast;
use crate::products::pictures::{psf_picture, pupil_picture};
use crate::sensing::dark_hole;
use crate::sensing::sensor::NearbyTerm;
use crate::sensing::ResponseMatrix;
use crate::sensing::{Optics, Sensor};
use ndarray::Array2;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Why a build failed.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error(transparent)]
    Design(#[from] ConfigError),
    #[error(transparent)]
    Io(#[from] IoError),
}

impl BuildError {
    /// Bad input (exit code 2) rather than a failure while writing.
    pub fn is_bad_input(&self) -> bool {
        match self {
            Self::Design(_) => true,
            Self::Io(e) => e.is_bad_input(),
        }
    }
}

/// What `summary.json` holds (written in this field order).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub cmws_version: String,
    pub design: String,
    pub design_file: String,
    pub wavelength_nm: f64,
    pub grid_px: usize,
    pub modes: Vec<String>,
    /// Science-PSF peak relative to the hologram-free pupil's (with the APP where there is
    /// one: the paper's "transmission with respect to the APP alone").
    pub zeroth_order_transmission: f64,
    /// Peak of the hologram-free pupil relative to the bare aperture's: the APP's own
    /// Strehl (1 without an APP).
    pub hologram_free_peak: f64,
    /// `|<exp(i phi_h + i phi_c)>|^2` over the aperture: the on-axis peak from the pupil
    /// alone, relative to the bare aperture.
    pub zeroth_order_transmission_pupil: f64,
    pub min_copy_separation_lod: f64,
    pub mean_copy_peak: f64,
    pub response_condition_number: f64,
    pub response_inversion: String,
    pub response_singular_values: Vec<f64>,
    pub reconstruction_reference: ReferenceKind,
    pub calibration_amplitudes_rad: Vec<f64>,
    pub calibration_propagations: usize,
    /// The coronagraph phase projected on the sensed modes (zeros without one).
    pub a_c: Vec<f64>,
    pub psf_sampling_px_per_lod: f64,
    /// Mean dark-hole contrast of the APP alone (designs with an APP).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dark_hole_mean_contrast_app: Option<f64>,
    /// The same with the hologram multiplexed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dark_hole_mean_contrast_cmws: Option<f64>,
    /// The sensor as built, its APP re-optimised through the hologram
    /// (`app.compensate_iterations`; the two above are the APP as first designed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dark_hole_mean_contrast_cmws_compensated: Option<f64>,
    /// `G+ I_ref - a_c`: what the projection reference reads with no aberration (designs
    /// with an APP); the offset reference reads zero there by construction.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub projection_zero_point_rad: Option<Vec<f64>>,
    /// APP optimisation: iterations run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub app_iterations: Option<usize>,
    /// Higher-order / cross-term locations within `min_separation_lod` of a copy.
    pub nearby_terms: Vec<NearbyTerm>,
}

/// Builds `design` into `out`; returns the summary and the committed directory.
pub fn build(
    design: &Design,
    out: &Path,
    app_progress: &mut dyn FnMut(&AppIteration),
) -> Result<(Summary, PathBuf), BuildError> {
    let stage = atomic::StagedDir::new(
        out,
        atomic::ProductKind::Design,
        &[Path::new(&design.source)],
    )?;
    let sensor = Sensor::build_reporting(design, app_progress)?;
    log::info!(
        "calibrating {} modes ({} propagations)",
        sensor.basis.len(),
        calibration_propagations(design)
    );
    let rm = sensor.calibrate();
    let grid = sensor.picture_grid();
    log::info!(
        "focal plane {} x {} px at {} px per lambda/D",
        grid.nx,
        grid.ny,
        grid.q
    );
    let psf = sensor.psf(None, &grid, Optics::Full);
    let nearby = sensor.nearby_terms();
    warn_nearby(&nearby, design.min_separation_lod);
    let mut summary = summarise(&sensor, &rm, &psf, &grid, nearby);
    if let (Some(spec), Some(app)) = (&design.app, sensor.app()) {
        let built = dark_hole::measure(&sensor, spec, None);
        // a compensated APP is judged against the APP as first designed
        let (c, compensated) = match &app.uncompensated {
            Some(first) => {
                let plain = sensor.clone().with_coronagraph(first.clone());
                (dark_hole::measure(&plain, spec, None), Some(built))
            }
            None => (built, None),
        };
        summary.dark_hole_mean_contrast_app = Some(c.mean_app);
        summary.dark_hole_mean_contrast_cmws = Some(c.mean_cmws);
        summary.dark_hole_mean_contrast_cmws_compensated =
            compensated.as_ref().map(|k| k.mean_cmws);
        summary.app_iterations = Some(app.history.len());
        summary.projection_zero_point_rad = Some(rm.projection_zero_point(&sensor.a_c()));
        fits::write_image(
            &stage.path("app_phase.fits"),
            &app.phase,
            &design_keys(&sensor),
        )?;
        contrast::write_table(&c, compensated.as_ref(), &stage.path("contrast.csv"))?;
        contrast::write_plot(
            &c,
            compensated.as_ref(),
            &format!("{}: dark-hole contrast", design.name),
            &stage.path("contrast.png"),
        )?;
        write_app_history(app, &stage.path("app_iterations.csv"))?;
    }

    write_images(&sensor, &rm, &psf, &grid, &stage)?;
    write_spots(&sensor, &stage)?;
    write_response(&sensor, &rm, &stage)?;
    pupil_picture(&sensor, &stage.path("pupil.png"))?;
    psf_picture(
        &sensor,
        &psf,
        &grid,
        &format!("{}: PSF (log10, Strehl units)", design.name),
        &stage.path("psf.png"),
    )?;
    let json = serde_json::to_string_pretty(&summary).expect("summary serialises");
    atomic::write_file(&stage.path("summary.json"), json.as_bytes())?;
    atomic::write_file(&stage.path("design.toml"), design.to_toml().as_bytes())?;
    let dir = stage.commit()?;
    Ok((summary, dir))
}

fn calibration_propagations(design: &Design) -> usize {
    design.modes.len() * design.calibration_amplitudes_rad.len() + 1
}

fn warn_nearby(nearby: &[NearbyTerm], min_lod: f64) {
    if let Some(worst) = nearby.first() {
        log::warn!(
            "{} higher-order/cross-term locations lie within {min_lod} lambda/D of a first-order copy; \
             brightest: {} at ({:.1}, {:.1}) near {}, {:.2e} of a copy peak (all listed in summary.json)",
            nearby.len(),
            worst.term,
            worst.x_lod,
            worst.y_lod,
            worst.nearest_copy,
            worst.relative_to_copy_peak
        );
    }
}

fn summarise(
    sensor: &Sensor,
    rm: &ResponseMatrix,
    psf: &Array2<f64>,
    grid: &FocalGrid,
    nearby: Vec<NearbyTerm>,
) -> Summary {
    let d = &sensor.design;
    let axis = FocalGrid::centred(grid.q, 0.0);
    let hologram_free_peak = sensor.psf(None, &axis, Optics::Coronagraph)[[0, 0]];
    let mean_copy_peak = sensor
        .copies
        .iter()
        .filter_map(|c| strehl_at(psf, grid, c.position_lod))
        .sum::<f64>()
        / sensor.copies.len() as f64;
    Summary {
        cmws_version: crate::VERSION.into(),
        design: d.name.clone(),
        design_file: d.source.clone(),
        wavelength_nm: d.wavelength_nm,
        grid_px: d.grid_px,
        modes: d.modes.iter().map(|m| m.to_string()).collect(),
        zeroth_order_transmission: strehl_at(psf, grid, (0.0, 0.0)).expect("centred grid")
            / hologram_free_peak,
        hologram_free_peak,
        zeroth_order_transmission_pupil: hologram::zeroth_order_transmission(
            sensor.pupil_phase(),
            &sensor.aperture,
        ),
        min_copy_separation_lod: layout::min_separation(&sensor.copies),
        mean_copy_peak,
        response_condition_number: rm.condition_number,
        response_inversion: if rm.pseudo_inverse {
            "pseudo-inverse"
        } else {
            "inverse"
        }
        .into(),
        response_singular_values: rm.singular_values.clone(),
        reconstruction_reference: rm.reference,
        calibration_amplitudes_rad: d.calibration_amplitudes_rad.clone(),
        calibration_propagations: calibration_propagations(d),
        a_c: sensor.a_c(),
        psf_sampling_px_per_lod: grid.q,
        dark_hole_mean_contrast_app: None,
        dark_hole_mean_contrast_cmws: None,
        dark_hole_mean_contrast_cmws_compensated: None,
        app_iterations: None,
        projection_zero_point_rad: None,
        nearby_terms: nearby,
    }
}

fn design_keys(sensor: &Sensor) -> Vec<Key> {
    vec![
        Key::Str("DESIGN", sensor.design.name.clone(), "cmws design name"),
        Key::Float(
            "LAMBDA0",
            sensor.design.wavelength_nm,
            "design wavelength (nm)",
        ),
        Key::Int(
            "NPUPIL",
            sensor.design.grid_px as i64,
            "pupil pixels across D",
        ),
        Key::Str("CMWSVER", crate::VERSION.to_string(), "cmws version"),
    ]
}

fn write_images(
    sensor: &Sensor,
    rm: &ResponseMatrix,
    psf: &Array2<f64>,
    grid: &FocalGrid,
    stage: &atomic::StagedDir,
) -> Result<(), IoError> {
    let mut keys = design_keys(sensor);
    keys.push(Key::Str(
        "BUNIT",
        "rad".into(),
        "phase in radians at LAMBDA0",
    ));
    fits::write_image(&stage.path("pupil_phase.fits"), sensor.pupil_phase(), &keys)?;
    fits::write_image(
        &stage.path("aperture.fits"),
        &sensor.aperture,
        &design_keys(sensor),
    )?;
    let mut mode_keys = design_keys(sensor);
    mode_keys.push(Key::Str(
        "MODES",
        sensor
            .design
            .modes
            .iter()
            .map(|m| m.to_string())
            .collect::<Vec<_>>()
            .join(","),
        "one plane per sensed mode",
    ));
    fits::write_cube(&stage.path("modes.fits"), sensor.basis.maps(), &mode_keys)?;
    let n = rm.g.len();
    let g = Array2::from_shape_fn((n, n), |(i, j)| rm.g[i][j]);
    let mut g_keys = design_keys(sensor);
    g_keys.push(Key::Str(
        "AXES",
        "row i: sensor mode, col j: input mode".into(),
        "G_ij = dI_i/da_j per rad",
    ));
    g_keys.push(Key::Float(
        "CONDNUM",
        rm.condition_number,
        "condition number of G",
    ));
    fits::write_image(&stage.path("response_matrix.fits"), &g, &g_keys)?;
    let mut psf_keys = design_keys(sensor);
    let centre = -grid.x0 as f64 + 1.0;
    psf_keys.extend([
        Key::Str("BUNIT", "Strehl".into(), "peak of hologram-free PSF = 1"),
        Key::Float("SAMPLING", grid.q, "pixels per lambda0/D"),
        Key::Str("CTYPE1", "U_LOD".into(), "focal x in lambda0/D"),
        Key::Str("CTYPE2", "V_LOD".into(), "focal y in lambda0/D"),
        Key::Float("CRPIX1", centre, "optical axis (1-based pixel)"),
        Key::Float(
            "CRPIX2",
            -grid.y0 as f64 + 1.0,
            "optical axis (1-based pixel)",
        ),
        Key::Float("CRVAL1", 0.0, ""),
        Key::Float("CRVAL2", 0.0, ""),
        Key::Float("CDELT1", 1.0 / grid.q, "lambda0/D per pixel"),
        Key::Float("CDELT2", 1.0 / grid.q, "lambda0/D per pixel"),
    ]);
    fits::write_image(&stage.path("psf.fits"), psf, &psf_keys)
}

fn write_app_history(app: &App, path: &Path) -> Result<(), IoError> {
    let h = &app.history;
    let mut df = Table::new()
        .i64("iteration", h.iter().map(|s| s.iteration as i64).collect())
        .f64("mean_contrast", h.iter().map(|s| s.mean_contrast).collect())
        .f64("std_contrast", h.iter().map(|s| s.std_contrast).collect())
        .f64("peak", h.iter().map(|s| s.peak).collect())
        .bool(
            "through_hologram",
            h.iter().map(|s| s.through_hologram).collect(),
        )
        .frame();
    write_csv(&mut df, path)
}

fn write_spots(sensor: &Sensor, stage: &atomic::StagedDir) -> Result<(), IoError> {
    let d = &sensor.design;
    let c = &sensor.copies;
    let mut df = Table::new()
        .i64(
            "mode",
            c.iter()
                .map(|c| d.modes[c.mode].number(c.mode + 1) as i64)
                .collect(),
        )
        .str(
            "mode_name",
            c.iter().map(|c| d.modes[c.mode].to_string()).collect(),
        )
        .i64("sign", c.iter().map(|c| c.sign as i64).collect())
        .f64("x_lod", c.iter().map(|c| c.position_lod.0).collect())
        .f64("y_lod", c.iter().map(|c| c.position_lod.1).collect())
        .f64(
            "bias_rad",
            c.iter()
                .map(|c| c.sign as f64 * d.biases_rad[c.mode])
                .collect(),
        )
        .frame();
    write_csv(&mut df, &stage.path("spots.csv"))?;
    write_parquet(&mut df, &stage.path("spots.parquet"))
}

fn write_response(
    sensor: &Sensor,
    rm: &ResponseMatrix,
    stage: &atomic::StagedDir,
) -> Result<(), IoError> {
    let ids = sensor.basis.ids();
    let mut t = Table::new().str("mode", ids.iter().map(|m| m.label()).collect());
    for (j, id) in ids.iter().enumerate() {
        t = t.f64(
            &format!("a_{}", id.label()),
            rm.g.iter().map(|row| row[j]).collect(),
        );
    }
    write_csv(&mut t.frame(), &stage.path("response_matrix.csv"))
}
