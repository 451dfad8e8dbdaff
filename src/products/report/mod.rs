//! `cmws report DIR`: a reduction's products as one self-contained HTML page (every picture
//! embedded, the key tables with their units, the configuration as run, the inputs with their
//! SHA-256 and size, the cmws version) and a Markdown summary beside it, both rendered from
//! the templates in `assets/templates/` ([`askama`], checked at compile time against
//! [`Page`]). A focus scan gets its fit and per-position table, a broadband run its spectral
//! fit, a seeing run its Noll comparison; every reduction its frame and stack summary.

pub(crate) mod format;

use crate::io::atomic;
use crate::io::table::read_parquet;
use crate::io::IoError;
use crate::products::schema::{
    AtmosphereSummary, ConfigJson, FocusFitSummary, ReductionManifest, SpectralSummary,
};
use askama::Template;
use base64::Engine;
use format::{header, setting, sig, with_error};
use polars::prelude::{DataFrame, DataType};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Everything the page shows, formatted.
pub struct Page {
    pub name: String,
    pub version: String,
    pub dir: String,
    pub frames: usize,
    pub rejected: usize,
    pub stacks: usize,
    /// The shard folders of a merged reduction (empty for a single run).
    pub merged_from: Vec<String>,
    /// The whole-archive analyses the pipeline runs whose products this reduction lacks
    /// (a merge runs none), as `kind (file)`.
    pub absent: Vec<String>,
    /// Why frames were rejected, with how many, most frequent first.
    pub reasons: Vec<(String, usize)>,
    pub sections: Vec<Section>,
    pub figures: Vec<Figure>,
    pub tables: Vec<DataTable>,
    /// `(path, bytes, SHA-256)` of every input.
    pub inputs: Vec<(String, u64, String)>,
    /// The pipeline as run (JSON) and the design file.
    pub configuration: String,
    pub design: String,
}

/// A result section: a heading, a paragraph and a table.
pub struct Section {
    pub title: String,
    pub text: String,
    pub head: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

/// An embedded picture.
pub struct Figure {
    pub file: String,
    pub caption: String,
    pub base64: String,
}

/// A product table, its first rows.
pub struct DataTable {
    pub title: String,
    pub file: String,
    pub head: Vec<String>,
    pub rows: Vec<Vec<String>>,
    pub total_rows: usize,
}

#[derive(Template)]
#[template(path = "report.html")]
struct Html<'a> {
    page: &'a Page,
}

#[derive(Template)]
#[template(path = "report.md")]
struct Markdown<'a> {
    page: &'a Page,
}

/// What the page shows under each known picture: the writers' own, and every stage
/// measure's (`<name>.png`).
fn caption(name: &str) -> String {
    let measure = crate::reduce::stages::REGISTRY
        .iter()
        .flat_map(|k| k.measures)
        .find(|m| name.strip_suffix(".png") == Some(m.name));
    if let Some(m) = measure {
        return format!(
            "The {} of the accepted frames against time (top) and against sigma_wfs, the sensed wavefront's RMS (bottom).",
            m.title
        );
    }
    let known = match name {
        "focus_scan.png" => "The sensed mode against focus position with the theory curve (paper Fig. 9, top); error bars: the mask-jitter 1-sigma.",
        "focus_recovered.png" => "Each position's reading inverted through the theory curve, with its 1-sigma error (the stack's standard error and the curve's Monte-Carlo error, through the curve's slope), the fitted line, and the simulation's truth when the archive has one.",
        "focus_scan_modes.png" => "The other modes against focus position with their mask-jitter errors (paper Fig. 9, bottom).",
        "geometry.png" => "The co-add the detector geometry was solved on, with the photometric apertures as placed.",
        "radial_contrast.png" => "The co-added dark hole against separation (the paper's Fig. 3c convention), on a log axis: the azimuthal mean over the hole's angular span with its 1-sigma, the 5-sigma curve (five times the pixels' scatter in each annulus), the per-frame contrast's mean, and the design's noise-free floor.",
        "coefficients.png" => "Modal coefficients of the accepted frames against time, one panel per mode on a common scale: each frame's reading (light) and its running mean (dark).",
        "spectral.png" => "T(lambda) from the copies' radial spectra, above the chromatic response a_k(lambda) of every mode with its 2 pi W_k / lambda fit; the dashed line marks the calibration wavelength (paper Fig. 10).",
        "atmosphere_density.png" => "Frame density of sigma_cMWS against sigma_S with the least-squares line (paper Fig. 11).",
        "modal_power.png" => "Variance of each mode's reading across frames against Noll's spectrum fitted directly, the Kolmogorov spectrum as the sensor reads it at the fitted D/r0, and a flat spectrum (paper Fig. 12).",
        "temporal_psd.png" => "Temporal power spectrum of every mode's reading (Welch) at the frame cadence.",
        _ => "",
    };
    known.into()
}

/// A value to three figures (statistics of a run: more would be noise), `-` where there is
/// none.
fn num3(v: impl Into<Option<f64>>) -> String {
    v.into().map_or_else(|| "-".into(), |x| sig(x, 3))
}

/// The Noll comparison of a seeing run (`atmosphere.json`).
fn atmosphere_section(a: &AtmosphereSummary) -> Section {
    let c = a.correlation_sigma_cmws_sigma_s.as_ref();
    let m = a.modal_spectrum.as_ref();
    let truth = a.truth.as_ref();
    let text = format!(
        "sigma_cMWS against sigma_S over {} frames: rho = {} [{}, {}] (95 %); ratio of means {} against the Kolmogorov share of the sensed modes {}. Modal variances against Noll's spectrum: D/r0 = {} through the sensor (seeing {} arcsec at 500 nm), {} fitted to Noll directly (ignores the sensor's response; reads low){}.",
        a.frames_used,
        num3(c.map(|c| c.rho)),
        num3(c.map(|c| c.low)),
        num3(c.map(|c| c.high)),
        num3(a.ratio_of_means),
        num3(a.kolmogorov_share_of_sensed_modes),
        num3(m.and_then(|m| m.d_over_r0)),
        num3(m.and_then(|m| m.seeing_arcsec_500nm)),
        num3(m.map(|m| m.linear_noll.d_over_r0)),
        truth
            .and_then(|t| t.d_over_r0_of_true_coefficients)
            .map(|d| format!("; the archive's true coefficients give D/r0 = {}", sig(d, 3)))
            .unwrap_or_default(),
    );
    let rows = [
        ("sigma_cMWS vs sigma_S", c),
        (
            "sigma_cMWS vs true sensed RMS",
            truth.and_then(|t| t.correlation_sigma_cmws_true_sensed.as_ref()),
        ),
        (
            "sigma_cMWS vs true residual RMS",
            truth.and_then(|t| t.correlation_sigma_cmws_true_residual.as_ref()),
        ),
    ]
    .iter()
    .filter_map(|(name, v)| {
        v.map(|v| {
            vec![
                name.to_string(),
                sig(v.rho, 3),
                format!("[{}, {}]", sig(v.low, 3), sig(v.high, 3)),
                v.pairs.to_string(),
            ]
        })
    })
    .collect();
    Section {
        title: "Atmosphere: Noll comparison".into(),
        text,
        head: strings(&["correlation", "Pearson rho", "95 % interval", "frames"]),
        rows,
    }
}

/// The Noll comparison mode by mode: `modal_power.parquet`'s measured variances with their
/// errors beside Noll's spectrum fitted directly and the Kolmogorov model through the sensor
/// (`atmosphere.json`).
fn modal_power_section(power: &DataFrame, a: &AtmosphereSummary) -> Option<Section> {
    let col = |c: &str| -> Option<Vec<f64>> {
        let ca = power.column(c).ok()?.f64().ok()?.clone();
        Some(
            (0..ca.len())
                .map(|i| ca.get(i).unwrap_or(f64::NAN))
                .collect(),
        )
    };
    let names = power.column("mode").ok()?.str().ok()?.clone();
    let modes: Vec<String> = (0..names.len())
        .map(|i| names.get(i).unwrap_or_default().to_string())
        .collect();
    let (var, err, noll) = (
        col("variance_rad2")?,
        col("variance_error_rad2")?,
        col("noll_fitted_rad2")?,
    );
    let sensed = a
        .modal_spectrum
        .as_ref()
        .and_then(|m| m.sensed_model.as_ref())
        .map(|s| s.variances_rad2.clone());
    let rows = (0..modes.len())
        .map(|k| {
            vec![
                modes[k].clone(),
                with_error(var[k], err[k]),
                sig(noll[k], 3),
                sensed
                    .as_ref()
                    .and_then(|s| s.get(k))
                    .map_or_else(|| "-".into(), |v| sig(*v, 3)),
            ]
        })
        .collect();
    Some(Section {
        title: "Modal power".into(),
        text: "Each mode's reading variance across the accepted frames with its 1-sigma error (for Gaussian readings, from the number of independent frames), against Noll's spectrum fitted directly and the Kolmogorov spectrum as the sensor reads it at the fitted D/r0.".into(),
        head: strings(&[
            "mode",
            "measured (rad^2, ± 1-sigma)",
            "Noll directly (rad^2)",
            "through the sensor (rad^2)",
        ]),
        rows,
    })
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// The broadband spectral fit (`spectral.json`).
fn spectral_section(s: &SpectralSummary) -> Section {
    let seeing = match s.seeing_rad {
        Some(r) => format!("under a turbulent residual of {} rad RMS", sig(r, 3)),
        None => "diffraction-limited".into(),
    };
    Section {
        title: "Broadband spectral fit".into(),
        text: format!(
            "Static wavefront error per mode from {} nm spectral bins, a_k(lambda) = 2 pi W_k / lambda, through the bins' forward model ({seeing}).",
            setting(s.bin_nm),
        ),
        head: strings(&["Noll", "W (nm, ± 1-sigma)"]),
        rows: s
            .w_nm
            .iter()
            .map(|w| vec![w.mode.clone(), with_error(w.w_nm, w.error_nm)])
            .collect(),
    }
}

/// The focus scan's fit and per-position table (`focus_fit.json`).
fn focus_section(fit: &FocusFitSummary) -> Section {
    let text = match fit.fit.as_ref().filter(|f| !f.rad_per_mm.is_nan()) {
        Some(f) => format!(
            "Focus scan of Z{}: {} rad/mm, focus zero {} mm, fit residual {} rad RMS over {} positions (theory curve: {}{}).",
            fit.mode,
            with_error(f.rad_per_mm, f.rad_per_mm_error),
            with_error(f.zero_mm, f.zero_mm_error),
            sig(f.residual_rms_rad, 2),
            f.used,
            fit.curve_used,
            fit.seeing_sigma_rad
                .map(|s| format!(", {} rad RMS residual", sig(s, 3)))
                .unwrap_or_default(),
        ),
        None => "Focus scan: no fit (fewer than three usable positions).".into(),
    };
    let simulated = fit.positions.iter().any(|p| p.true_rad.is_some());
    let beyond = |v: Option<f64>, e: Option<f64>| match v.filter(|x| !x.is_nan()) {
        Some(x) => with_error(x, e.unwrap_or(f64::NAN)),
        None => "beyond turnover".into(),
    };
    let rows = fit
        .positions
        .iter()
        .map(|p| {
            let mut row = vec![
                setting(p.focus_mm),
                p.frames.to_string(),
                with_error(p.measured_rad, p.jitter_rad),
                beyond(p.recovered_rad, p.recovered_error_rad),
            ];
            if simulated {
                row.push(p.true_rad.map_or_else(|| "-".into(), |t| sig(t, 4)));
            }
            row
        })
        .collect();
    let mut head = strings(&[
        "focus (mm)",
        "frames",
        "measured (rad RMS, ± mask-jitter 1-sigma)",
        "recovered (rad RMS, ± 1-sigma)",
    ]);
    if simulated {
        head.push("simulation truth (rad RMS)".into());
    }
    Section {
        title: "Focus scan".into(),
        text,
        head,
        rows,
    }
}

/// SHA-256 (hex) and size of a file, read in 1 MiB blocks.
pub fn sha256(path: &Path) -> Result<(String, u64), IoError> {
    let mut f = std::fs::File::open(path).map_err(|e| IoError::file(path, e))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut n = 0u64;
    loop {
        let k = f.read(&mut buf).map_err(|e| IoError::file(path, e))?;
        if k == 0 {
            break;
        }
        h.update(&buf[..k]);
        n += k as u64;
    }
    let hex = h.finalize().iter().fold(String::new(), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    });
    Ok((hex, n))
}

/// A typed product, if the file is there; one that does not read as its type is named in a
/// warning and its section left out.
fn read_typed<T: for<'de> serde::Deserialize<'de>>(path: &Path) -> Option<T> {
    let text = std::fs::read_to_string(path).ok()?;
    crate::io::json::from_text(&text)
        .map_err(|e| log::warn!("{}: left out of the report: {e}", path.display()))
        .ok()
}

/// A float column's values (NaN where null), if `df` has it as floats.
fn floats(df: &DataFrame, name: &str) -> Option<Vec<f64>> {
    let ca = df.column(name).ok()?.f64().ok()?.clone();
    Some(
        (0..ca.len())
            .map(|i| ca.get(i).unwrap_or(f64::NAN))
            .collect(),
    )
}

/// A cell of column `c`: integers and text as they are, floats to four figures.
fn cell(c: &polars::prelude::Column, i: usize) -> String {
    match c.dtype() {
        DataType::Float64 => c
            .f64()
            .ok()
            .and_then(|x| x.get(i))
            .map_or_else(|| "-".into(), |v| sig(v, 4)),
        _ => c
            .get(i)
            .map(|v| v.to_string().trim_matches('"').to_string())
            .unwrap_or_default(),
    }
}

/// Whether the report's frame table shows `frames.parquet`'s column `name`: the photometry's
/// raw fluxes and metrics stay in the file.
fn shown_frame_column(name: &str) -> bool {
    !(name.starts_with("i_plus_") || name.starts_with("i_minus_") || name.starts_with("metric_"))
}

/// The first `max_rows` frames, the shown columns with their units.
fn frames_table(df: &DataFrame, max_rows: usize) -> DataTable {
    let columns: Vec<&polars::prelude::Column> = df
        .columns()
        .iter()
        .filter(|c| shown_frame_column(c.name().as_str()))
        .collect();
    DataTable {
        title: "Frames (first rows)".into(),
        file: "frames.parquet".into(),
        head: columns.iter().map(|c| header(c.name().as_str())).collect(),
        rows: (0..df.height().min(max_rows))
            .map(|i| columns.iter().map(|c| cell(c, i)).collect())
            .collect(),
        total_rows: df.height(),
    }
}

/// The stacks: each mode's mean with its standard error, the mask-jitter error of the
/// co-add, and every stage measure with its standard error. `key` names the stacking key.
fn stacks_table(df: &DataFrame, key: &str, labels: &[String], max_rows: usize) -> DataTable {
    let plain = ["stack", "frames", "rejected"];
    let mut head: Vec<String> = plain.iter().map(|s| s.to_string()).collect();
    head.push(key.into());
    head.push(header("time_s"));
    let mut pairs: Vec<(String, String)> = labels
        .iter()
        .map(|j| (format!("a_{j}"), format!("sem_{j}")))
        .collect();
    // stage measures: a column `<name>` beside `sem_<name>` that is not a mode's
    for c in df.get_column_names() {
        let name = c.as_str();
        if let Some(m) = name.strip_prefix("sem_") {
            if !labels.iter().any(|j| j == m) {
                pairs.push((m.to_string(), name.to_string()));
            }
        }
    }
    for (v, _) in &pairs {
        head.push(format!("{} ± sem", header(v)));
    }
    for j in labels {
        head.push(header(&format!("jitter_{j}")));
    }
    let values: Vec<(Vec<f64>, Vec<f64>)> = pairs
        .iter()
        .filter_map(|(v, e)| Some((floats(df, v)?, floats(df, e)?)))
        .collect();
    let jitter: Vec<Vec<f64>> = labels
        .iter()
        .filter_map(|j| floats(df, &format!("jitter_{j}")))
        .collect();
    let col = |name: &str| df.column(name).ok();
    let rows = (0..df.height().min(max_rows))
        .map(|i| {
            let mut row: Vec<String> = plain
                .iter()
                .chain(&["key", "time_s"])
                .map(|n| col(n).map_or_else(String::new, |c| cell(c, i)))
                .collect();
            row.extend(values.iter().map(|(v, e)| with_error(v[i], e[i])));
            row.extend(jitter.iter().map(|v| sig(v[i], 2)));
            row
        })
        .collect();
    DataTable {
        title: "Stacks".into(),
        file: "stacks.parquet".into(),
        head,
        rows,
        total_rows: df.height(),
    }
}

/// What a stack's key is, from the pipeline as run: the header key stacked by, or the time
/// window's start.
fn stack_key(pipeline: &serde_json::Value) -> String {
    let stages = pipeline["stages"].as_array().cloned().unwrap_or_default();
    let stack = stages.iter().find(|s| s["kind"] == "stack");
    match stack.and_then(|s| s["by"].as_str()) {
        Some(by) => by.to_string(),
        None => "window start (s)".into(),
    }
}

/// The sensed modes' labels, from the stacks' `a_<j>` columns.
fn mode_labels(df: &DataFrame) -> Vec<String> {
    df.get_column_names()
        .iter()
        .filter_map(|c| c.as_str().strip_prefix("a_").map(str::to_string))
        .collect()
}

/// Rejection reasons of `frames.parquet` by kind ([`reason_kind`]) with the number of frames
/// given each, most frequent first.
fn rejection_reasons(df: &DataFrame) -> Vec<(String, usize)> {
    let Ok(reasons) = df.column("reason").and_then(|c| c.str().cloned()) else {
        return Vec::new();
    };
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    for r in (0..reasons.len()).filter_map(|i| reasons.get(i)) {
        let kinds: std::collections::BTreeSet<String> = r
            .split("; ")
            .filter(|k| !k.is_empty())
            .map(reason_kind)
            .collect();
        for k in kinds {
            *counts.entry(k).or_default() += 1;
        }
    }
    let mut v: Vec<(String, usize)> = counts.into_iter().collect();
    v.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    v
}

/// A reason without its frame's particulars: the parenthesised details dropped and every
/// number written `N` ("flux 1.39 x its block's median (24 frames...)" is "flux N x its
/// block's median"), so the frames flagged for one cause count together.
fn reason_kind(reason: &str) -> String {
    let mut plain = String::new();
    let mut depth = 0usize;
    for c in reason.chars() {
        match c {
            '(' => depth += 1,
            ')' => depth = depth.saturating_sub(1),
            _ if depth == 0 => plain.push(c),
            _ => {}
        }
    }
    plain
        .split_whitespace()
        .map(|w| {
            let core = w.trim_end_matches([',', ':', ';']);
            if core.parse::<f64>().is_ok() {
                w.replacen(core, "N", 1)
            } else {
                w.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The whole-archive analyses and the file each writes.
const ANALYSIS_PRODUCTS: [(&str, &str); 4] = [
    ("stack", "coadd.fits"),
    ("focus-fit", "focus_fit.json"),
    ("spectral", "spectral.json"),
    ("atmosphere", "atmosphere.json"),
];

/// The analyses `pipeline` runs and saves whose product `dir` lacks, as `kind (file)`.
fn absent_analyses(pipeline: &serde_json::Value, dir: &Path) -> Vec<String> {
    let stages = pipeline["stages"].as_array().cloned().unwrap_or_default();
    ANALYSIS_PRODUCTS
        .iter()
        .filter(|(kind, file)| {
            stages
                .iter()
                .any(|s| s["kind"] == *kind && s["skip"] != true && s["save"] != false)
                && !dir.join(file).exists()
        })
        .map(|(kind, file)| format!("{kind} ({file})"))
        .collect()
}

/// The page of the reduction in `dir`.
pub fn page(dir: &Path) -> Result<Page, IoError> {
    let missing = |what: &str| IoError::File {
        path: dir.join(what).display().to_string(),
        source: std::io::Error::new(std::io::ErrorKind::NotFound, "not a reduction directory"),
    };
    let config =
        read_typed::<ConfigJson>(&dir.join("config.json")).ok_or_else(|| missing("config.json"))?;
    let manifest = read_typed::<ReductionManifest>(&dir.join("manifest.json"))
        .ok_or_else(|| missing("manifest.json"))?;
    let mut sections = Vec::new();
    if let Some(fit) = read_typed::<FocusFitSummary>(&dir.join("focus_fit.json")) {
        sections.push(focus_section(&fit));
    }
    if let Some(s) = read_typed::<SpectralSummary>(&dir.join("spectral.json")) {
        sections.push(spectral_section(&s));
    }
    if let Some(a) = read_typed::<AtmosphereSummary>(&dir.join("atmosphere.json")) {
        sections.push(atmosphere_section(&a));
        let power = read_parquet(&dir.join("modal_power.parquet")).ok();
        sections.extend(power.and_then(|p| modal_power_section(&p, &a)));
    }
    let mut pngs: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| IoError::file(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    pngs.sort();
    let mut figures = Vec::new();
    for p in &pngs {
        let bytes = std::fs::read(p).map_err(|e| IoError::file(p, e))?;
        let file = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        figures.push(Figure {
            caption: caption(&file),
            file,
            base64: base64::engine::general_purpose::STANDARD.encode(&bytes),
        });
    }
    let mut tables = Vec::new();
    if let Ok(df) = read_parquet(&dir.join("stacks.parquet")) {
        let key = stack_key(&config.pipeline);
        tables.push(stacks_table(&df, &key, &mode_labels(&df), 50));
    }
    let mut reasons = Vec::new();
    let (mut rejected, mut stacks) = (manifest.rejected, manifest.stacks);
    if let Ok(df) = read_parquet(&dir.join("frames.parquet")) {
        reasons = rejection_reasons(&df);
        tables.push(frames_table(&df, 20));
        // merges written before their manifests carried the counts
        rejected = rejected.or_else(|| crate::io::table::true_count(&df, "rejected").ok());
    }
    if stacks.is_none() {
        stacks = read_parquet(&dir.join("stacks.parquet"))
            .ok()
            .map(|d| d.height());
    }
    let inputs = config
        .inputs
        .iter()
        .map(|i| {
            let (sum, size) =
                sha256(Path::new(&i.path)).unwrap_or_else(|_| ("(unreadable now)".into(), 0));
            (i.path.clone(), size, sum)
        })
        .collect();
    Ok(Page {
        name: config.pipeline["name"]
            .as_str()
            .unwrap_or("reduction")
            .to_string(),
        version: config.cmws_version.clone(),
        dir: dir.display().to_string(),
        frames: manifest.frames,
        rejected: rejected.unwrap_or(0),
        stacks: stacks.unwrap_or(0),
        merged_from: manifest.merged_from.clone().unwrap_or_default(),
        absent: absent_analyses(&config.pipeline, dir),
        reasons,
        sections,
        figures,
        tables,
        inputs,
        configuration: serde_json::to_string_pretty(&config.pipeline).unwrap_or_default(),
        design: config.design.clone(),
    })
}

/// Writes `report.html` and `report.md` into `dir` (a reduction's output); returns the
/// HTML's path.
pub fn write(dir: &Path) -> Result<PathBuf, IoError> {
    let page = page(dir)?;
    let render = |r: Result<String, askama::Error>| {
        r.map_err(|e| IoError::File {
            path: dir.join("report.html").display().to_string(),
            source: std::io::Error::other(e.to_string()),
        })
    };
    let html = render(Html { page: &page }.render())?;
    let md = render(Markdown { page: &page }.render())?;
    let out = dir.join("report.html");
    atomic::write_file(&out, html.as_bytes())?;
    atomic::write_file(&dir.join("report.md"), md.as_bytes())?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use polars::prelude::Column;

    #[test]
    fn reasons_count_by_kind_not_by_their_frames_numbers() {
        assert_eq!(
            reason_kind(
                "1 pixels at or above saturation_adu 4095 (up to 4095 ADU, first at x 7, y 9)"
            ),
            "N pixels at or above saturation_adu N"
        );
        assert_eq!(
            reason_kind("register: moved 25.3 px"),
            "register: moved N px"
        );
        assert_eq!(
            reason_kind("saturated aperture Z4+"),
            "saturated aperture Z4+"
        );
        let df = DataFrame::new(4, vec![Column::new(
            "reason".into(),
            [
                "flux 1.39 x its block's median (24 frames, limit x1.155 either way)",
                "flux 0.61 x its block's median (24 frames, limit x1.155 either way)",
                "",
                "1 pixels at or above saturation_adu 4095 (up to 60000 ADU, first at x 1, y 2); flux 1.2 x its block's median (24 frames, limit x1.155 either way)",
            ],
        )])
        .unwrap();
        assert_eq!(
            rejection_reasons(&df),
            vec![
                ("flux N x its block's median".to_string(), 3),
                ("N pixels at or above saturation_adu N".to_string(), 1),
            ]
        );
    }
}
