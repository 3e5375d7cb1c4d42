//! PNG plots with plotters (bitmap backend, ab_glyph text, DejaVu Sans
//! compiled in), so they render the same on a machine without fonts.
//! Colours: the Okabe–Ito colour-blind-safe palette.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

use crate::error::{Error, Result};

/// DejaVu Sans (Bitstream Vera license; see assets/fonts/LICENSE-DejaVu.txt).
static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Okabe–Ito palette.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(213, 94, 0),
    RGBColor(240, 228, 66),
    RGBColor(0, 0, 0),
];

const W: u32 = 1200;
const H: u32 = 700;

fn init_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

fn err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> Error + '_ {
    move |e| Error::Other(format!("{}: cannot draw the plot: {e}", path.display()))
}

/// x-label font size that keeps labels from overlapping.
fn label_size(labels: &[String]) -> u32 {
    let n = labels.len().max(1) as f64;
    let longest = labels
        .iter()
        .map(|l| l.chars().count())
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    let slot = (W as f64 - 140.0) / n;
    (slot / (longest * 0.55)).clamp(12.0, 18.0) as u32
}

fn label_at(labels: &[String], x: f64) -> String {
    let i = x.round();
    if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < labels.len() {
        labels[i as usize].clone()
    } else {
        String::new()
    }
}

/// A chart with the common frame: caption, margins, corpus labels on a
/// -0.5..n-0.5 x axis, the given y range and description, mesh drawn.
macro_rules! framed_chart {
    ($root:expr, $title:expr, $labels:expr, $y:expr, $y_desc:expr, $e:expr $(, $y_fmt:expr)?) => {{
        let n = $labels.len().max(1);
        let mut chart = ChartBuilder::on($root)
            .caption($title, ("sans-serif", 30))
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(80)
            .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), $y)
            .map_err($e)?;
        let label_fmt = |v: &f64| label_at($labels, *v);
        {
            let mut mesh = chart.configure_mesh();
            mesh.disable_x_mesh()
                .x_labels(n)
                .x_label_formatter(&label_fmt)
                .x_label_style(("sans-serif", label_size($labels)))
                .y_desc($y_desc)
                .y_label_style(("sans-serif", 16))
                .axis_desc_style(("sans-serif", 18));
            $( mesh.y_label_formatter($y_fmt); )?
            mesh.draw().map_err($e)?;
        }
        chart
    }};
}

/// Bars, one per corpus, with optional ± error bars and a log y axis.
pub fn bars(
    path: &Path,
    title: &str,
    y_desc: &str,
    labels: &[String],
    values: &[f64],
    errors: Option<&[f64]>,
    log: bool,
) -> Result<()> {
    init_font();
    let e = err(path);
    let root = BitMapBackend::new(path, (W, H)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let top = values
        .iter()
        .zip(errors.unwrap_or(&vec![0.0; values.len()]))
        .map(|(v, e)| v + e)
        .fold(0.0f64, f64::max)
        * 1.15
        + 1e-9;
    if log {
        let mut chart = framed_chart!(
            &root,
            title,
            labels,
            (1f64..top.max(10.0) * 2.0).log_scale(),
            y_desc,
            &e,
            &|v: &f64| format!("{v:.0}")
        );
        chart
            .draw_series(values.iter().enumerate().map(|(i, &v)| {
                Rectangle::new(
                    [(i as f64 - 0.35, 1.0), (i as f64 + 0.35, v.max(1.0))],
                    PALETTE[i % PALETTE.len()].filled(),
                )
            }))
            .map_err(&e)?;
        chart
            .draw_series(values.iter().enumerate().map(|(i, &v)| {
                Text::new(
                    format!("{v:.0}"),
                    (i as f64 - 0.2, v.max(1.0) * 1.1),
                    ("sans-serif", 16),
                )
            }))
            .map_err(&e)?;
    } else {
        // negative values (a Flesch-Kincaid grade can be) stay visible
        let bottom = values.iter().copied().fold(0.0f64, f64::min) * 1.15;
        let mut chart = framed_chart!(&root, title, labels, bottom..top, y_desc, &e);
        chart
            .draw_series(values.iter().enumerate().map(|(i, &v)| {
                Rectangle::new(
                    [(i as f64 - 0.35, 0.0), (i as f64 + 0.35, v)],
                    PALETTE[i % PALETTE.len()].filled(),
                )
            }))
            .map_err(&e)?;
        if let Some(errs) = errors {
            chart
                .draw_series(values.iter().zip(errs).enumerate().map(|(i, (&v, &s))| {
                    ErrorBar::new_vertical(i as f64, v - s, v, v + s, BLACK.stroke_width(2), 20)
                }))
                .map_err(&e)?;
        }
        chart
            .draw_series(values.iter().enumerate().map(|(i, &v)| {
                Text::new(
                    format!("{v:.2}"),
                    (i as f64 - 0.33, v + top * 0.03),
                    ("sans-serif", 16),
                )
            }))
            .map_err(&e)?;
    }
    root.present().map_err(&e)?;
    Ok(())
}

/// Grouped bars: for each corpus one bar per series, with a legend.
pub fn grouped_bars(
    path: &Path,
    title: &str,
    y_desc: &str,
    labels: &[String],
    series: &[(&str, Vec<f64>)],
) -> Result<()> {
    init_font();
    let e = err(path);
    let root = BitMapBackend::new(path, (W, H)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let top = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .fold(0.0f64, f64::max)
        * 1.2
        + 1e-9;
    let mut chart = framed_chart!(&root, title, labels, 0f64..top, y_desc, &e);
    let k = series.len().max(1) as f64;
    let w = 0.8 / k;
    for (si, (name, vals)) in series.iter().enumerate() {
        let color = PALETTE[si % PALETTE.len()];
        chart
            .draw_series(vals.iter().enumerate().map(|(i, &v)| {
                let x0 = i as f64 - 0.4 + si as f64 * w;
                Rectangle::new([(x0 + 0.02, 0.0), (x0 + w - 0.02, v)], color.filled())
            }))
            .map_err(&e)?
            .label(*name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], color.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 18))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(&e)?;
    root.present().map_err(&e)?;
    Ok(())
}

/// Box plots of depth per corpus, from exact histograms.
pub fn depth_boxes(
    path: &Path,
    title: &str,
    labels: &[String],
    hists: &[BTreeMap<u32, u64>],
) -> Result<()> {
    init_font();
    let e = err(path);
    let root = BitMapBackend::new(path, (W, H)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let quartiles: Vec<Option<Quartiles>> = hists
        .iter()
        .map(|h| {
            let values: Vec<f64> = h
                .iter()
                .flat_map(|(&d, &c)| std::iter::repeat_n(d as f64, c as usize))
                .collect();
            (!values.is_empty()).then(|| Quartiles::new(&values))
        })
        .collect();
    // whiskers at 1.5 IQR; outliers beyond them are not drawn
    let top = quartiles
        .iter()
        .flatten()
        .map(|q| q.values()[4])
        .fold(1.0f32, f32::max)
        + 1.0;
    let mut chart = framed_chart!(&root, title, labels, 0f32..top, "tree depth (nodes)", &e);
    for (i, q) in quartiles.iter().enumerate() {
        let Some(q) = q else { continue };
        let color = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(std::iter::once(
                Boxplot::new_vertical(i as f64, q)
                    .width(60)
                    .whisker_width(0.5)
                    .style(color.stroke_width(3)),
            ))
            .map_err(&e)?;
    }
    root.present().map_err(&e)?;
    Ok(())
}
