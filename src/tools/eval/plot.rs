//! Line plots of AP (or accuracy) against a threshold, drawn with `plotters` as PNG and SVG: a
//! title naming the protocol, the dataset and the metric, labelled axes with a grid and tick
//! values, one line per class in a fixed palette (the mean in black, thicker) and a legend naming
//! every line — a plot reads without the report. Text uses the embedded font
//! ([`crate::tools::font`]), so no system font is needed.

use std::path::Path;
use std::sync::OnceLock;

use image::RgbImage;
use plotters::prelude::*;
use plotters::style::FontStyle;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// One curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Series {
    pub name: String,
    pub xs: Vec<f64>,
    pub ys: Vec<f64>,
}

/// One plot: file name (inside the output folder), labels, ranges and curves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlotSpec {
    pub file: String,
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub x_range: (f64, f64),
    pub y_range: (f64, f64),
    pub series: Vec<Series>,
}

/// Palette (RGB); the last series named `mean` is drawn black and thicker.
pub const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

/// Colour name of palette entry `i` (for the legend in `report.md`).
pub fn colour_name(i: usize) -> &'static str {
    const NAMES: [&str; 10] = [
        "blue", "orange", "green", "red", "purple", "brown", "pink", "grey", "olive", "cyan",
    ];
    NAMES[i % NAMES.len()]
}

const W: u32 = 800;
const H: u32 = 560;

/// Registers the embedded font with plotters under the family name `sans-serif` (once).
fn register_font() -> Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            crate::tools::font::DEJAVU_SANS,
        )
        .is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(
            "plot font",
            "the embedded font does not parse",
        ))
    }
}

/// Where the legend goes: the upper corner the curves leave free, judged by the mean (or first)
/// curve — upper left when it rises (AP against a growing tolerance), else upper right.
fn legend_position(spec: &PlotSpec) -> SeriesLabelPosition {
    let s = spec
        .series
        .iter()
        .find(|s| s.name == "mean")
        .or(spec.series.first());
    let rising = s.is_some_and(|s| {
        let ys: Vec<f64> = s.ys.iter().copied().filter(|y| y.is_finite()).collect();
        ys.last().zip(ys.first()).is_some_and(|(l, f)| l >= f)
    });
    if rising {
        SeriesLabelPosition::UpperLeft
    } else {
        SeriesLabelPosition::UpperRight
    }
}

/// Draws the plot on any plotters backend: title, axis labels, grid with tick labels, one line
/// per series (the `mean` series black and thicker) and a legend naming every series.
fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    spec: &PlotSpec,
) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (x0, x1) = spec.x_range;
    let (y0, y1) = spec.y_range;
    let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
    let y1 = if y1 > y0 { y1 } else { y0 + 1.0 };
    let mut chart = ChartBuilder::on(&root)
        .caption(&spec.title, ("sans-serif", 22))
        .margin(14)
        .x_label_area_size(48)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(&spec.x_label)
        .y_desc(&spec.y_label)
        .axis_desc_style(("sans-serif", 17))
        .label_style(("sans-serif", 14))
        .max_light_lines(1)
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(205, 205, 205))
        .draw()?;
    let mut colour = 0usize;
    for s in &spec.series {
        let style = if s.name == "mean" {
            BLACK.stroke_width(3)
        } else {
            let [r, g, b] = PALETTE[colour % PALETTE.len()];
            colour += 1;
            RGBColor(r, g, b).stroke_width(2)
        };
        let pts: Vec<(f64, f64)> =
            s.xs.iter()
                .zip(&s.ys)
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .map(|(&x, &y)| (x.clamp(x0, x1), y.clamp(y0, y1)))
                .collect();
        chart
            .draw_series(LineSeries::new(pts, style))?
            .label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
    }
    if !spec.series.is_empty() {
        chart
            .configure_series_labels()
            .position(legend_position(spec))
            .label_font(("sans-serif", 15))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// Renders the plot to an RGB image.
pub fn render(spec: &PlotSpec) -> Result<RgbImage> {
    register_font()?;
    let mut buf = vec![255u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (W, H)).into_drawing_area();
        draw(root, spec)
            .map_err(|e| Error::invalid(format!("plot {}", spec.file), e.to_string()))?;
    }
    RgbImage::from_raw(W, H, buf)
        .ok_or_else(|| Error::invalid(format!("plot {}", spec.file), "image buffer size"))
}

/// The plot as an SVG document.
pub fn render_svg(spec: &PlotSpec) -> Result<String> {
    register_font()?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (W, H)).into_drawing_area();
        draw(root, spec)
            .map_err(|e| Error::invalid(format!("plot {}", spec.file), e.to_string()))?;
    }
    Ok(svg)
}

/// Renders and writes the plot as PNG.
pub fn write_png(spec: &PlotSpec, path: &Path) -> Result<()> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    render(spec)?
        .write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|e| Error::bad_file(path, format!("cannot encode PNG: {e}")))?;
    crate::io::write_atomic(path, bytes.get_ref())
}

/// Renders and writes the plot as SVG.
pub fn write_svg(spec: &PlotSpec, path: &Path) -> Result<()> {
    std::fs::write(path, render_svg(spec)?).map_err(|e| Error::io(path, e))
}

/// Legend lines (`name: colour`) matching [`render`]'s colour assignment.
pub fn legend(spec: &PlotSpec) -> Vec<String> {
    let mut colour = 0usize;
    spec.series
        .iter()
        .map(|s| {
            if s.name == "mean" {
                "mean: black (thick)".to_string()
            } else {
                let c = colour_name(colour);
                colour += 1;
                format!("{}: {c}", s.name)
            }
        })
        .collect()
}
