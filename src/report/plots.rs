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

/// The five numbers a box plot draws, of one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxStats {
    /// First quartile (linear interpolation between order statistics, as
    /// plotters' `Quartiles` and numpy's default).
    pub q1: f64,
    /// Median.
    pub median: f64,
    /// Third quartile.
    pub q3: f64,
    /// Lower whisker: the smallest observation ≥ Q1 − 1.5 IQR (Tukey,
    /// matplotlib).
    pub lo_whisker: f64,
    /// Upper whisker: the largest observation ≤ Q3 + 1.5 IQR.
    pub hi_whisker: f64,
}

impl BoxStats {
    /// The fences Q1 − 1.5 IQR and Q3 + 1.5 IQR (not drawn: the whiskers
    /// end at the data inside them).
    pub fn fences(&self) -> (f64, f64) {
        let iqr = self.q3 - self.q1;
        (self.q1 - 1.5 * iqr, self.q3 + 1.5 * iqr)
    }
}

/// Box statistics of a sample given as value → count; `None` when empty.
/// Quartiles: rank p·(n − 1) of the sorted sample, interpolated linearly;
/// whiskers: the most extreme observations within the fences.
pub fn box_stats(hist: &BTreeMap<u32, u64>) -> Option<BoxStats> {
    let hist: Vec<(f64, u64)> = hist
        .iter()
        .filter(|(_, &c)| c > 0)
        .map(|(&v, &c)| (v as f64, c))
        .collect();
    let n: u64 = hist.iter().map(|(_, c)| c).sum();
    if n == 0 {
        return None;
    }
    // the k-th smallest observation (0-based)
    let nth = |k: u64| {
        let mut seen = 0;
        for &(v, c) in &hist {
            seen += c;
            if k < seen {
                return v;
            }
        }
        hist[hist.len() - 1].0
    };
    let quantile = |p: f64| {
        let rank = p * (n - 1) as f64;
        let k = rank.floor() as u64;
        let (lo, hi) = (nth(k), nth((k + 1).min(n - 1)));
        lo + (hi - lo) * (rank - k as f64)
    };
    let (q1, median, q3) = (quantile(0.25), quantile(0.5), quantile(0.75));
    let iqr = q3 - q1;
    let (lo_fence, hi_fence) = (q1 - 1.5 * iqr, q3 + 1.5 * iqr);
    // q1 and q3 lie between observations inside the fences, so both exist
    let lo_whisker = hist
        .iter()
        .map(|&(v, _)| v)
        .find(|&v| v >= lo_fence)
        .unwrap_or(q1);
    let hi_whisker = hist
        .iter()
        .rev()
        .map(|&(v, _)| v)
        .find(|&v| v <= hi_fence)
        .unwrap_or(q3);
    Some(BoxStats {
        q1,
        median,
        q3,
        lo_whisker,
        hi_whisker,
    })
}

/// Box plots of depth per corpus, from exact histograms: box Q1–Q3 with
/// the median, Tukey whiskers ([`box_stats`]); outliers are not drawn.
/// Returns the statistics drawn, one per corpus (`None`: no sentences).
pub fn depth_boxes(
    path: &Path,
    title: &str,
    labels: &[String],
    hists: &[BTreeMap<u32, u64>],
) -> Result<Vec<Option<BoxStats>>> {
    init_font();
    let e = err(path);
    let root = BitMapBackend::new(path, (W, H)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let stats: Vec<Option<BoxStats>> = hists.iter().map(box_stats).collect();
    let top = stats
        .iter()
        .flatten()
        .map(|b| b.hi_whisker)
        .fold(1.0f64, f64::max)
        + 1.0;
    let mut chart = framed_chart!(&root, title, labels, 0f64..top, "tree depth (nodes)", &e);
    // a 60 px box and 30 px whisker caps, as plotters' Boxplot drew them
    // (the plot area is about W − 120 px wide for labels.len() units)
    let unit = labels.len().max(1) as f64 / (W as f64 - 120.0);
    let (half_box, half_cap) = (30.0 * unit, 15.0 * unit);
    for (i, b) in stats.iter().enumerate() {
        let Some(b) = b else { continue };
        let x = i as f64;
        let style = PALETTE[i % PALETTE.len()].stroke_width(3);
        let line = |pts: Vec<(f64, f64)>| PathElement::new(pts, style);
        chart
            .draw_series([
                line(vec![
                    (x - half_cap, b.lo_whisker),
                    (x + half_cap, b.lo_whisker),
                ]),
                line(vec![(x, b.lo_whisker), (x, b.q1)]),
                line(vec![(x, b.q3), (x, b.hi_whisker)]),
                line(vec![
                    (x - half_cap, b.hi_whisker),
                    (x + half_cap, b.hi_whisker),
                ]),
                line(vec![(x - half_box, b.median), (x + half_box, b.median)]),
            ])
            .map_err(&e)?;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x - half_box, b.q3), (x + half_box, b.q1)],
                style,
            )))
            .map_err(&e)?;
    }
    root.present().map_err(&e)?;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_stats_match_plotters_quartiles_and_put_whiskers_at_data() {
        let hists: [BTreeMap<u32, u64>; 4] = [
            [(1, 3), (2, 10), (3, 12), (4, 6), (5, 2), (12, 1)].into(),
            [(7, 1), (15, 1), (36, 1), (39, 1), (40, 1), (41, 1)].into(),
            [(4, 5)].into(),
            [(1, 1), (9, 40), (10, 40), (30, 2)].into(),
        ];
        for h in &hists {
            let b = box_stats(h).unwrap();
            let values: Vec<f64> = h
                .iter()
                .flat_map(|(&d, &c)| std::iter::repeat_n(d as f64, c as usize))
                .collect();
            let q = Quartiles::new(&values).values();
            assert_eq!(
                [b.q1 as f32, b.median as f32, b.q3 as f32],
                [q[1], q[2], q[3]]
            );
            let (lo, hi) = b.fences();
            assert_eq!((lo as f32, hi as f32), (q[0], q[4]));
            for w in [b.lo_whisker, b.hi_whisker] {
                assert!(
                    h.contains_key(&(w as u32)) && w.fract() == 0.0,
                    "{h:?}: {w}"
                );
                assert!(lo <= w && w <= hi, "{h:?}: {w} outside [{lo}, {hi}]");
            }
            // the most extreme inside the fences
            assert!(values.iter().all(|&v| v < lo || v >= b.lo_whisker));
            assert!(values.iter().all(|&v| v > hi || v <= b.hi_whisker));
        }
        // plotters' own example: fences −9 and 69, whiskers at 7 and 41
        let b = box_stats(&hists[1]).unwrap();
        assert_eq!((b.lo_whisker, b.hi_whisker), (7.0, 41.0));
        // an outlier above: the whisker stops at 5, not at 12 or the fence
        let b = box_stats(&hists[0]).unwrap();
        assert_eq!((b.lo_whisker, b.hi_whisker), (1.0, 5.0));
        // outliers on both sides
        let b = box_stats(&hists[3]).unwrap();
        assert_eq!((b.lo_whisker, b.hi_whisker), (9.0, 10.0));
        assert_eq!(box_stats(&BTreeMap::new()), None);
    }
}
