//! Figures with plotters: image maps with a colour bar and annotations, and line plots.
//! The output format follows the file extension (`.png` or `.svg`).

use super::colormap::Colormap;
use crate::io::IoError;
use ndarray::Array2;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: Once = Once::new();

/// Registers the bundled DejaVu Sans as plotters' sans-serif (ab_glyph needs one).
fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../assets/DejaVuSans.ttf");
        if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_err() {
            log::error!("the bundled font could not be registered; plot text will be missing");
        }
    });
}

fn plot_err(path: &Path, e: impl std::fmt::Display) -> IoError {
    IoError::File {
        path: path.display().to_string(),
        source: std::io::Error::other(format!("plot: {e}")),
    }
}

/// Something drawn over an image map, in data coordinates.
#[derive(Debug, Clone)]
pub enum Annotation {
    Text { x: f64, y: f64, text: String },
    Circle { x: f64, y: f64, radius: f64 },
}

/// An image map (NaN drawn white): `data[[row, col]]` spans `extent = (x0, x1, y0, y1)` (pixel edges), row 0
/// at `y0` (bottom).
pub struct ImageMap<'a> {
    pub data: &'a Array2<f64>,
    pub extent: (f64, f64, f64, f64),
    pub range: (f64, f64),
    pub colormap: Colormap,
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub bar_label: String,
    pub annotations: Vec<Annotation>,
}

/// Draws an image map with a colour bar to `path` (PNG, 800 x 700).
pub fn image_map(path: &Path, map: &ImageMap<'_>) -> Result<(), IoError> {
    register_font();
    let tmp = path.with_extension("tmp.png");
    {
        let root = BitMapBackend::new(&tmp, (820, 700)).into_drawing_area();
        draw_image_map(&root, map).map_err(|e| plot_err(path, e))?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| IoError::file(path, e))
}

fn draw_image_map<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    map: &ImageMap<'_>,
) -> Result<(), Box<dyn std::error::Error + 'static>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (main, bar) = root.split_horizontally(700);
    let (x0, x1, y0, y1) = map.extent;
    let mut chart = ChartBuilder::on(&main)
        .caption(&map.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(map.x_label.as_str())
        .y_desc(map.y_label.as_str())
        .label_style(("sans-serif", 15))
        .draw()?;
    let (ny, nx) = map.data.dim();
    let (lo, hi) = map.range;
    let (px, py) = chart.plotting_area().get_pixel_range();
    let (w, h) = ((px.end - px.start) as f64, (py.end - py.start) as f64);
    // each screen pixel takes its data cell's colour: the cells' colours found once, the
    // picture written into one buffer and blitted
    let colour_of = |v: f64| {
        if v.is_nan() {
            (255, 255, 255)
        } else {
            map.colormap.rgb((v - lo) / (hi - lo))
        }
    };
    let cells: Vec<(u8, u8, u8)> = map.data.iter().map(|&v| colour_of(v)).collect();
    let cols: Vec<usize> = px
        .clone()
        .map(|sx| {
            let fx = ((sx - px.start) as f64 + 0.5) / w;
            ((fx * nx as f64) as usize).min(nx - 1)
        })
        .collect();
    let mut buf = Vec::with_capacity(3 * cols.len() * py.len());
    for sy in py.clone() {
        // screen y grows downwards; data row 0 is at the bottom
        let fy = 1.0 - ((sy - py.start) as f64 + 0.5) / h;
        let row = ((fy * ny as f64) as usize).min(ny - 1);
        for &col in &cols {
            let (r, g, b) = cells[row * nx + col];
            buf.extend_from_slice(&[r, g, b]);
        }
    }
    let base = main.get_base_pixel();
    let size = (cols.len() as u32, py.len() as u32);
    let at = (px.start - base.0, py.start - base.1);
    main.draw(&BitMapElement::with_owned_buffer(at, size, buf).expect("the buffer fits"))?;
    for a in &map.annotations {
        match a {
            Annotation::Text { x, y, text } => {
                chart.draw_series(std::iter::once(Text::new(
                    text.clone(),
                    (*x, *y),
                    ("sans-serif", 14).into_font().color(&WHITE),
                )))?;
            }
            Annotation::Circle { x, y, radius } => {
                let pts: Vec<(f64, f64)> = (0..=64)
                    .map(|k| {
                        let t = std::f64::consts::TAU * k as f64 / 64.0;
                        (x + radius * t.cos(), y + radius * t.sin())
                    })
                    .collect();
                chart.draw_series(std::iter::once(PathElement::new(
                    pts,
                    WHITE.stroke_width(1),
                )))?;
            }
        }
    }
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(45)
        .margin_bottom(57)
        .margin_right(10)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..1.0, lo..hi)?;
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc(map.bar_label.as_str())
        .label_style(("sans-serif", 13))
        .draw()?;
    let steps = 200;
    cb.draw_series((0..steps).map(|k| {
        let a = lo + (hi - lo) * k as f64 / steps as f64;
        let b = lo + (hi - lo) * (k + 1) as f64 / steps as f64;
        let (r, g, bl) = map.colormap.rgb((k as f64 + 0.5) / steps as f64);
        Rectangle::new([(0.0, a), (1.0, b)], RGBColor(r, g, bl).filled())
    }))?;
    Ok(())
}

/// One line of a line plot.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: Option<String>,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub width: u32,
    pub dashed: bool,
}

/// Measured points drawn as dots with vertical error bars.
#[derive(Debug, Clone)]
pub struct Markers {
    pub name: Option<String>,
    /// `(x, y, 1-sigma error in y)`.
    pub points: Vec<(f64, f64, f64)>,
    pub color: RGBColor,
}

/// A line plot with optional legend.
pub struct LinePlot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub x_range: (f64, f64),
    pub y_range: (f64, f64),
    pub series: Vec<Series>,
    pub markers: Vec<Markers>,
}

/// Draws a line plot to `path` (`.svg` for SVG, anything else PNG), 900 x 650.
pub fn line_plot(path: &Path, plot: &LinePlot) -> Result<(), IoError> {
    stacked_line_plots(path, &[(plot, 650)])
}

/// Line plots stacked top to bottom in one picture, each `(plot, height in pixels)`.
pub fn stacked_line_plots(path: &Path, panels: &[(&LinePlot, u32)]) -> Result<(), IoError> {
    register_font();
    let svg = path.extension().is_some_and(|e| e == "svg");
    let tmp = path.with_extension(if svg { "tmp.svg" } else { "tmp.png" });
    let size = (900, panels.iter().map(|p| p.1).sum::<u32>());
    {
        let r = if svg {
            let root = SVGBackend::new(&tmp, size).into_drawing_area();
            draw_stacked(&root, panels).and_then(|_| root.present().map_err(Into::into))
        } else {
            let root = BitMapBackend::new(&tmp, size).into_drawing_area();
            draw_stacked(&root, panels).and_then(|_| root.present().map_err(Into::into))
        };
        r.map_err(|e| plot_err(path, e))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| IoError::file(path, e))
}

fn draw_stacked<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    panels: &[(&LinePlot, u32)],
) -> Result<(), Box<dyn std::error::Error + 'static>>
where
    DB::ErrorType: 'static,
{
    let mut rest = root.clone();
    for (plot, height) in panels {
        let (panel, below) = rest.split_vertically(*height);
        draw_lines(&panel, plot)?;
        rest = below;
    }
    Ok(())
}

fn draw_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    plot: &LinePlot,
) -> Result<(), Box<dyn std::error::Error + 'static>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(root)
        .caption(&plot.title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(
            plot.x_range.0..plot.x_range.1,
            plot.y_range.0..plot.y_range.1,
        )?;
    chart
        .configure_mesh()
        .x_desc(plot.x_label.as_str())
        .y_desc(plot.y_label.as_str())
        .label_style(("sans-serif", 15))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    let mut any_legend = false;
    for s in &plot.series {
        let style = s.color.stroke_width(s.width);
        let drawn = if s.dashed {
            chart.draw_series(DashedLineSeries::new(s.points.iter().copied(), 8, 5, style))?
        } else {
            chart.draw_series(LineSeries::new(s.points.iter().copied(), style))?
        };
        if let Some(name) = &s.name {
            any_legend = true;
            let c = s.color;
            drawn.label(name.as_str()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
            });
        }
    }
    for m in &plot.markers {
        let c = m.color;
        let finite = || {
            m.points
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
        };
        chart.draw_series(finite().filter(|p| p.2.is_finite()).map(|&(x, y, e)| {
            plotters::element::ErrorBar::new_vertical(x, y - e, y, y + e, c.stroke_width(2), 8)
        }))?;
        let drawn =
            chart.draw_series(finite().map(|&(x, y, _)| Circle::new((x, y), 4, c.filled())))?;
        if let Some(name) = &m.name {
            any_legend = true;
            drawn
                .label(name.as_str())
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
        }
    }
    if any_legend {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()?;
    }
    Ok(())
}
