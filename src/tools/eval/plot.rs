//! PNG line plots of AP (or accuracy) against a threshold, drawn directly with the `image` crate:
//! white canvas, axes, a light grid with numeric tick labels (a built-in 3×5 digit font), and one
//! polyline per series in a fixed palette. Series names and colours are listed in `report.md`
//! (the canvas carries no text beyond the tick numbers).

use std::path::Path;

use image::{Rgb, RgbImage};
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

const W: u32 = 640;
const H: u32 = 440;
const LEFT: i64 = 56;
const RIGHT: i64 = 16;
const TOP: i64 = 16;
const BOTTOM: i64 = 40;

// 3×5 glyphs for "0123456789.-", one row per u8 (low 3 bits, MSB left).
const GLYPHS: [[u8; 5]; 12] = [
    [7, 5, 5, 5, 7],
    [2, 6, 2, 2, 7],
    [7, 1, 7, 4, 7],
    [7, 1, 7, 1, 7],
    [5, 5, 7, 1, 1],
    [7, 4, 7, 1, 7],
    [7, 4, 7, 5, 7],
    [7, 1, 1, 1, 1],
    [7, 5, 7, 5, 7],
    [7, 5, 7, 1, 7],
    [0, 0, 0, 0, 2],
    [0, 0, 7, 0, 0],
];

fn put(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, Rgb(c));
    }
}

fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3], width: i64) {
    let steps = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as i64).max(1);
    for k in 0..=steps {
        let t = k as f64 / steps as f64;
        let x = (x0 + (x1 - x0) * t).round() as i64;
        let y = (y0 + (y1 - y0) * t).round() as i64;
        for dx in 0..width {
            for dy in 0..width {
                put(img, x + dx - width / 2, y + dy - width / 2, c);
            }
        }
    }
}

fn text(img: &mut RgbImage, s: &str, x: i64, y: i64, scale: i64, c: [u8; 3]) {
    let mut cx = x;
    for ch in s.chars() {
        let g = match ch {
            '0'..='9' => Some(ch as usize - '0' as usize),
            '.' => Some(10),
            '-' => Some(11),
            _ => None,
        };
        if let Some(g) = g {
            for (row, bits) in GLYPHS[g].iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        for dx in 0..scale {
                            for dy in 0..scale {
                                put(img, cx + col * scale + dx, y + row as i64 * scale + dy, c);
                            }
                        }
                    }
                }
            }
        }
        cx += 4 * scale;
    }
}

fn tick_label(v: f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        format!("{}", v.round() as i64)
    } else {
        let s = format!("{v:.2}");
        s.trim_end_matches('0').to_string()
    }
}

/// Renders the plot to an RGB image.
pub fn render(spec: &PlotSpec) -> RgbImage {
    let mut img = RgbImage::from_pixel(W, H, Rgb([255, 255, 255]));
    let (x0, x1) = spec.x_range;
    let (y0, y1) = spec.y_range;
    let pw = (W as i64 - LEFT - RIGHT) as f64;
    let ph = (H as i64 - TOP - BOTTOM) as f64;
    let sx = |x: f64| LEFT as f64 + (x - x0) / (x1 - x0).max(1e-12) * pw;
    let sy = |y: f64| TOP as f64 + (1.0 - (y - y0) / (y1 - y0).max(1e-12)) * ph;
    // Grid and ticks: 5 intervals on each axis.
    for k in 0..=5 {
        let fx = x0 + (x1 - x0) * k as f64 / 5.0;
        let fy = y0 + (y1 - y0) * k as f64 / 5.0;
        line(
            &mut img,
            (sx(fx), sy(y0)),
            (sx(fx), sy(y1)),
            [225, 225, 225],
            1,
        );
        line(
            &mut img,
            (sx(x0), sy(fy)),
            (sx(x1), sy(fy)),
            [225, 225, 225],
            1,
        );
        let lx = tick_label(fx);
        text(
            &mut img,
            &lx,
            sx(fx) as i64 - (lx.len() as i64 * 8) / 2,
            sy(y0) as i64 + 8,
            2,
            [0, 0, 0],
        );
        let ly = tick_label(fy);
        text(
            &mut img,
            &ly,
            LEFT - 8 - ly.len() as i64 * 8,
            sy(fy) as i64 - 5,
            2,
            [0, 0, 0],
        );
    }
    line(&mut img, (sx(x0), sy(y0)), (sx(x1), sy(y0)), [0, 0, 0], 2);
    line(&mut img, (sx(x0), sy(y0)), (sx(x0), sy(y1)), [0, 0, 0], 2);
    let mut colour = 0usize;
    for s in &spec.series {
        let (c, w) = if s.name == "mean" {
            ([0, 0, 0], 3)
        } else {
            let c = PALETTE[colour % PALETTE.len()];
            colour += 1;
            (c, 2)
        };
        let pts: Vec<(f64, f64)> =
            s.xs.iter()
                .zip(&s.ys)
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .map(|(&x, &y)| (sx(x.clamp(x0, x1)), sy(y.clamp(y0, y1))))
                .collect();
        for p in pts.windows(2) {
            line(&mut img, p[0], p[1], c, w);
        }
    }
    img
}

/// Renders and writes the plot as PNG.
pub fn write_png(spec: &PlotSpec, path: &Path) -> Result<()> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    render(spec)
        .write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|e| Error::bad_file(path, format!("cannot encode PNG: {e}")))?;
    crate::io::write_atomic(path, bytes.get_ref())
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
