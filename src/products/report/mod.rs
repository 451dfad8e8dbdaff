//! `cmws report DIR`: a reduction's products as one self-contained HTML page (every picture
//! embedded, the key tables, the configuration as run, the inputs with their SHA-256 and
//! size, the cmws version) and a Markdown summary beside it. A focus scan gets its fit and
//! per-position table; every reduction gets its frame and stack summary.

use crate::io::atomic;
use crate::io::table::read_parquet;
use crate::io::IoError;
use crate::products::schema::{
    AtmosphereSummary, ConfigJson, FocusFitSummary, ReductionManifest, SpectralSummary,
};
use base64::Engine;
use polars::prelude::DataFrame;
use sha2::{Digest, Sha256};
use std::fmt::Write as _;
use std::io::Read;
use std::path::{Path, PathBuf};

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
        "coefficients.png" => "Modal coefficients of the accepted frames against time.",
        "spectral.png" => "T(lambda) from the copies' radial spectra, above the chromatic response a_k(lambda) of every mode with its 2 pi W_k / lambda fit; the dashed line marks the calibration wavelength (paper Fig. 10).",
        "atmosphere_density.png" => "Frame density of sigma_cMWS against sigma_S with the least-squares line (paper Fig. 11).",
        "modal_power.png" => "Variance of each mode's reading across frames against Noll's spectrum fitted directly, the Kolmogorov spectrum as the sensor reads it at the fitted D/r0, and a flat spectrum (paper Fig. 12).",
        "temporal_psd.png" => "Temporal power spectrum of every mode's reading (Welch) at the frame cadence.",
        _ => "",
    };
    known.into()
}

/// A report section in both outputs: a heading, a paragraph, and a table.
fn section(
    html: &mut String,
    md: &mut String,
    title: &str,
    text: &str,
    head: &[&str],
    rows: &[Vec<String>],
) {
    let _ = write!(html, "<h2>{}</h2><p>{}</p>", esc(title), esc(text));
    let _ = write!(md, "## {title}\n\n{text}\n\n");
    if head.is_empty() {
        return;
    }
    html.push_str("<table><tr>");
    for h in head {
        let _ = write!(html, "<th>{}</th>", esc(h));
    }
    html.push_str("</tr>");
    let _ = writeln!(
        md,
        "| {} |\n|{}",
        head.join(" | "),
        "---|".repeat(head.len())
    );
    for row in rows {
        let cells: String = row.iter().map(|c| format!("<td>{}</td>", esc(c))).collect();
        let _ = write!(html, "<tr>{cells}</tr>");
        let _ = writeln!(md, "| {} |", row.join(" | "));
    }
    html.push_str("</table>");
    md.push('\n');
}

/// A number for a table, `-` where there is none.
fn num(v: impl Into<Option<f64>>) -> String {
    v.into()
        .filter(|x| !x.is_nan())
        .map(fmt)
        .unwrap_or_else(|| "-".into())
}

/// The Noll comparison of a seeing run (`atmosphere.json`).
fn atmosphere_section(html: &mut String, md: &mut String, a: &AtmosphereSummary) {
    let c = a.correlation_sigma_cmws_sigma_s.as_ref();
    let m = a.modal_spectrum.as_ref();
    let truth = a.truth.as_ref();
    let text = format!(
        "sigma_cMWS against sigma_S over {} frames: rho = {} [{}, {}] (95 %); ratio of means {} against the Kolmogorov share of the sensed modes {}. Modal variances against Noll: D/r0 = {} through the sensor (seeing {}\" at 500 nm), {} fitted to Noll directly (ignores the sensor's response; reads low){}.",
        a.frames_used,
        num(c.map(|c| c.rho)),
        num(c.map(|c| c.low)),
        num(c.map(|c| c.high)),
        num(a.ratio_of_means),
        num(a.kolmogorov_share_of_sensed_modes),
        num(m.and_then(|m| m.d_over_r0)),
        num(m.and_then(|m| m.seeing_arcsec_500nm)),
        num(m.map(|m| m.linear_noll.d_over_r0)),
        truth
            .and_then(|t| t.d_over_r0_of_true_coefficients)
            .map(|d| format!("; the archive's true coefficients give D/r0 = {}", fmt(d)))
            .unwrap_or_default(),
    );
    let rows: Vec<Vec<String>> = [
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
                num(v.rho),
                num(v.low),
                num(v.high),
                v.pairs.to_string(),
            ]
        })
    })
    .collect();
    section(
        html,
        md,
        "Atmosphere: Noll comparison",
        &text,
        &["correlation", "rho", "low", "high", "pairs"],
        &rows,
    );
}

/// The broadband spectral fit (`spectral.json`).
fn spectral_section(html: &mut String, md: &mut String, s: &SpectralSummary) {
    let text = format!(
        "Static wavefront error per mode from the {} nm spectral bins, a_k(lambda) = 2 pi W_k / lambda, through the bins' forward model (turbulent residual in the model: {} rad).",
        num(s.bin_nm),
        num(s.seeing_rad),
    );
    let rows: Vec<Vec<String>> = s
        .w_nm
        .iter()
        .map(|w| vec![w.mode.clone(), num(w.w_nm), num(w.error_nm)])
        .collect();
    section(
        html,
        md,
        "Broadband spectral fit",
        &text,
        &["Noll", "W (nm)", "1-sigma (nm)"],
        &rows,
    );
}

/// The focus scan's fit and per-position table (`focus_fit.json`).
fn focus_section(html: &mut String, md: &mut String, fit: &FocusFitSummary) {
    let line = match fit.fit.as_ref().filter(|f| !f.rad_per_mm.is_nan()) {
        Some(f) => format!(
            "Focus scan of Z{}: {:.4} +- {:.4} rad/mm, focus zero {:.4} +- {:.4} mm, fit residual {:.4} rad RMS over {} positions (theory curve: {}{}).",
            fit.mode,
            f.rad_per_mm,
            f.rad_per_mm_error,
            f.zero_mm,
            f.zero_mm_error,
            f.residual_rms_rad,
            f.used,
            fit.curve_used,
            fit.seeing_sigma_rad
                .map(|s| format!(", {s:.3} rad residual"))
                .unwrap_or_default(),
        ),
        None => "Focus scan: no fit (fewer than three usable positions).".into(),
    };
    let simulated = fit.positions.iter().any(|p| p.true_rad.is_some());
    let rows: Vec<Vec<String>> = fit
        .positions
        .iter()
        .map(|p| {
            let g = |v: Option<f64>| {
                v.filter(|x| !x.is_nan())
                    .map(fmt)
                    .unwrap_or_else(|| "beyond turnover".into())
            };
            let recovered = match p.recovered_error_rad {
                Some(e) => format!("{} +- {}", g(p.recovered_rad), fmt(e)),
                None => g(p.recovered_rad),
            };
            let mut row = vec![
                g(Some(p.focus_mm)),
                p.frames.to_string(),
                g(Some(p.measured_rad)),
                g(Some(p.jitter_rad)),
                recovered,
            ];
            if simulated {
                row.push(g(p.true_rad));
            }
            row
        })
        .collect();
    let mut header = vec![
        "focus (mm)",
        "frames",
        "measured (rad)",
        "jitter 1-sigma (rad)",
        "recovered (rad, 1-sigma)",
    ];
    if simulated {
        header.push("simulation truth (rad)");
    }
    section(html, md, "Focus scan", &line, &header, &rows);
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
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

fn fmt(v: f64) -> String {
    if v.is_nan() {
        "".into()
    } else if v.abs() >= 1000.0 || (v != 0.0 && v.abs() < 1e-3) {
        format!("{v:.3e}")
    } else {
        format!("{v:.4}")
    }
}

/// An HTML table and a Markdown table of `df` (at most `max_rows` rows).
fn tables(df: &DataFrame, max_rows: usize) -> (String, String) {
    let names: Vec<String> = df
        .get_column_names()
        .iter()
        .map(|n| n.to_string())
        .collect();
    let mut html = String::from("<table><tr>");
    let mut md = format!(
        "| {} |\n|{}\n",
        names.join(" | "),
        "---|".repeat(names.len())
    );
    for n in &names {
        let _ = write!(html, "<th>{}</th>", esc(n));
    }
    html.push_str("</tr>");
    for i in 0..df.height().min(max_rows) {
        html.push_str("<tr>");
        let mut cells = Vec::new();
        for c in df.columns() {
            let v = c.get(i).map(|v| v.to_string()).unwrap_or_default();
            let v = v
                .parse::<f64>()
                .map(fmt)
                .unwrap_or_else(|_| v.trim_matches('"').to_string());
            let _ = write!(html, "<td>{}</td>", esc(&v));
            cells.push(v);
        }
        html.push_str("</tr>");
        let _ = writeln!(md, "| {} |", cells.join(" | "));
    }
    html.push_str("</table>");
    if df.height() > max_rows {
        let _ = write!(html, "<p>({} of {} rows)</p>", max_rows, df.height());
        let _ = writeln!(md, "\n({} of {} rows)", max_rows, df.height());
    }
    (html, md)
}

/// Writes `report.html` and `report.md` into `dir` (a reduction's output); returns the
/// HTML's path.
pub fn write(dir: &Path) -> Result<PathBuf, IoError> {
    let missing = |what: &str| IoError::File {
        path: dir.join(what).display().to_string(),
        source: std::io::Error::new(std::io::ErrorKind::NotFound, "not a reduction directory"),
    };
    let config =
        read_typed::<ConfigJson>(&dir.join("config.json")).ok_or_else(|| missing("config.json"))?;
    let manifest = read_typed::<ReductionManifest>(&dir.join("manifest.json"))
        .ok_or_else(|| missing("manifest.json"))?;
    let name = config.pipeline["name"]
        .as_str()
        .unwrap_or("reduction")
        .to_string();
    let version = config.cmws_version.clone();
    let mut html = format!(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>cmws report: {n}</title>\
         <style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto}}\
         table{{border-collapse:collapse;font-size:12px}}td,th{{border:1px solid #ccc;padding:2px 5px}}\
         img{{max-width:100%}}pre{{background:#f5f5f5;padding:1em;overflow:auto}}</style></head><body>\n\
         <h1>cmws report: {n}</h1>\n<p>cmws {v}; products in <code>{d}</code></p>\n",
        n = esc(&name),
        v = esc(&version),
        d = esc(&dir.display().to_string())
    );
    let mut md = format!(
        "# cmws report: {name}\n\ncmws {version}; products in `{}`\n\n",
        dir.display()
    );
    let frames = manifest.frames;
    let rejected = manifest.rejected.unwrap_or(0);
    let stacks = manifest.stacks.unwrap_or(0);
    let _ = write!(
        html,
        "<h2>Summary</h2><p>{frames} frames, {rejected} rejected, {stacks} stacks.</p>"
    );
    let _ = write!(
        md,
        "## Summary\n\n{frames} frames, {rejected} rejected, {stacks} stacks.\n\n"
    );

    if let Some(fit) = read_typed::<FocusFitSummary>(&dir.join("focus_fit.json")) {
        focus_section(&mut html, &mut md, &fit);
    }
    if let Some(s) = read_typed::<SpectralSummary>(&dir.join("spectral.json")) {
        spectral_section(&mut html, &mut md, &s);
    }
    if let Some(a) = read_typed::<AtmosphereSummary>(&dir.join("atmosphere.json")) {
        atmosphere_section(&mut html, &mut md, &a);
    }

    let mut pngs: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| IoError::file(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    pngs.sort();
    html.push_str("<h2>Figures</h2>");
    md.push_str("## Figures\n\n");
    for p in &pngs {
        let bytes = std::fs::read(p).map_err(|e| IoError::file(p, e))?;
        let file = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let _ = writeln!(
            html,
            "<figure><img alt=\"{f}\" src=\"data:image/png;base64,{b}\"><figcaption><code>{f}</code> {c}</figcaption></figure>",
            f = esc(&file),
            b = base64::engine::general_purpose::STANDARD.encode(&bytes),
            c = esc(&caption(&file))
        );
        let _ = writeln!(md, "- ![{file}]({file}) {}", caption(&file));
    }
    md.push('\n');

    for (title, file, rows) in [
        ("Stacks", "stacks.parquet", 50),
        ("Frames (first rows)", "frames.parquet", 20),
    ] {
        let path = dir.join(file);
        if let Ok(df) = read_parquet(&path) {
            let (h, m) = tables(&df, rows);
            let _ = write!(html, "<h2>{title}</h2><p><code>{file}</code></p>{h}");
            let _ = write!(md, "## {title}\n\n`{file}`\n\n{m}\n");
        }
    }

    html.push_str("<h2>Inputs</h2><table><tr><th>file</th><th>bytes</th><th>SHA-256</th></tr>");
    md.push_str("## Inputs\n\n| file | bytes | SHA-256 |\n|---|---|---|\n");
    for i in &config.inputs {
        let path = PathBuf::from(&i.path);
        let (sum, size) = sha256(&path).unwrap_or_else(|_| ("(unreadable now)".into(), 0));
        let shown = path.display().to_string();
        let _ = write!(
            html,
            "<tr><td>{}</td><td>{size}</td><td><code>{sum}</code></td></tr>",
            esc(&shown)
        );
        let _ = writeln!(md, "| {shown} | {size} | `{sum}` |");
    }
    html.push_str("</table>");
    let pretty = serde_json::to_string_pretty(&config.pipeline).unwrap_or_default();
    let _ = writeln!(
        html,
        "<h2>Configuration</h2><pre>{}</pre><h3>Design</h3><pre>{}</pre></body></html>",
        esc(&pretty),
        esc(&config.design)
    );
    let _ = write!(md, "\n## Configuration\n\n```json\n{pretty}\n```\n");
    let out = dir.join("report.html");
    atomic::write_file(&out, html.as_bytes())?;
    atomic::write_file(&dir.join("report.md"), md.as_bytes())?;
    Ok(out)
}
