//! PNG figures laid out like the paper's: stacked time-series panels with the
//! learning phases marked (Figs. 5, 6, 8), a histogram with a dashed baseline
//! (Fig. 4), a line with a percentile band (the hidden-size sweep) and a heat map
//! (a robustness grid).
//!
//! Drawing is done with `plotters` into an in-memory RGB buffer, encoded as PNG and
//! written atomically ([`crate::output::files::write_atomically`]): a crash never leaves a
//! half-written figure. Text is drawn with the DejaVu Sans font embedded in the
//! binary (`assets/DejaVuSans.ttf`, licence beside it), so no system fonts,
//! fontconfig or freetype are needed.
//!
//! Every function accepts empty or non-finite data: non-finite values are left out
//! (a line is broken there) and an empty chart says "no data" instead of failing.

use crate::output::files;
use crate::output::rows::TraceRow;
use anyhow::{bail, ensure, Context};
use image::ImageEncoder;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

mod band;
mod heatmap;
mod histogram;
mod panels;
#[cfg(test)]
mod tests;
mod trace;

pub use band::band_chart;
pub use heatmap::{heatmap, Grid};
pub use histogram::histogram;
pub use panels::time_series_panels;
pub use trace::{forces_and_corrections, phases_from_modes, read_trace, trace_figures};

/// One line of a chart: a legend label and its `(x, y)` points, in drawing order.
#[derive(Debug, Clone, Copy)]
pub struct Series<'a> {
    /// Legend label, e.g. `"F1"`.
    pub label: &'a str,
    /// The points; non-finite ones break the line.
    pub points: &'a [(f64, f64)],
}

/// One panel of a [`time_series_panels`] figure: its own y axis and lines.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    /// Caption written above the panel's top-left corner, e.g. `"(a) interaction forces"`
    /// (may be empty).
    pub caption: &'a str,
    /// Y-axis label with its unit, e.g. `"force (N)"`.
    pub y_label: &'a str,
    /// The lines, coloured in order (blue, red, green, ...), legend above the panel.
    pub series: Vec<Series<'a>>,
}

/// A phase of a trial, marked on the time axis: a dashed vertical line at its start
/// (unless it starts at the left edge), its number ①②③... centred over its interval
/// and `number label` in the key under the figure title.
#[derive(Debug, Clone, PartialEq)]
pub struct Phase {
    /// Start time (s); phases are drawn in the order given, each ending where the
    /// next starts (the last at the end of the time axis).
    pub start_s: f64,
    /// What happens in it, e.g. `"before learning"`.
    pub label: String,
}

impl Phase {
    /// A phase starting at `start_s` with `label`.
    pub fn new(start_s: f64, label: impl Into<String>) -> Self {
        Self {
            start_s,
            label: label.into(),
        }
    }
}

/// Default figure size (px).
pub const SIZE: (u32, u32) = (1200, 800);

/// The font family every text of the figures uses (the embedded DejaVu Sans).
const FONT: &str = "sans-serif";
/// DejaVu Sans 2.37, Bitstream Vera licence (`assets/LICENSE-DejaVu.txt`).
static FONT_BYTES: &[u8] = include_bytes!("../../../assets/DejaVuSans.ttf");

const TITLE_PX: u32 = 30;
const SUBTITLE_PX: u32 = 22;
const AXIS_PX: u32 = 24;
const TICK_PX: u32 = 20;
const LEGEND_PX: u32 = 21;
/// Height of the strip above a chart that holds its caption and legend.
const HEADER_PX: u32 = 34;

/// Line colours, in series order (Tableau 10).
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];
const REFERENCE: RGBColor = RGBColor(200, 30, 30);
const GRID: RGBColor = RGBColor(220, 220, 220);
const GREY: RGBColor = RGBColor(90, 90, 90);

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Registers the embedded font with plotters, once per process.
fn ensure_font() -> anyhow::Result<()> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES)
                .map_err(|_| "the embedded DejaVu Sans font does not parse".to_string())
        })
        .clone()
        .map_err(anyhow::Error::msg)
}

fn font(px: u32) -> TextStyle<'static> {
    (FONT, px).into_font().color(&BLACK)
}

fn anchored<'a>(style: TextStyle<'a>, h: HPos, v: VPos) -> TextStyle<'a> {
    style.pos(Pos::new(h, v))
}

/// Draws a figure of `size` px with `draw` and writes it to `path` as PNG, atomically.
fn render(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area<'_>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    ensure_font()?;
    let (w, h) = size;
    let mut pixels = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root).with_context(|| format!("cannot draw {}", path.display()))?;
        root.present()?;
    }
    files::write_atomically(path, |out| {
        image::codecs::png::PngEncoder::new(out)
            .write_image(&pixels, w, h, image::ColorType::Rgb8)
            .context("cannot encode PNG")
    })
}

/// The chart of a figure of one chart over `x` and `y`, with room above it for
/// its caption and legend.
fn single_chart<'a, 'b>(
    area: &'a Area<'b>,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> anyhow::Result<Chart<'a, 'b>> {
    Ok(ChartBuilder::on(area)
        .margin_left(12)
        .margin_right(36)
        .margin_top(HEADER_PX)
        .margin_bottom(8)
        .x_label_area_size(62)
        .y_label_area_size(96)
        .build_cartesian_2d(x, y)?)
}

/// Draws the title centred at the top of `root`; returns the area below it.
fn titled<'a>(root: &Area<'a>, title: &str) -> anyhow::Result<Area<'a>> {
    let (w, _) = root.dim_in_pixel();
    root.draw_text(
        title,
        &anchored(font(TITLE_PX), HPos::Center, VPos::Top),
        (w as i32 / 2, 14),
    )?;
    Ok(root.split_vertically(TITLE_PX + 26).1)
}

/// The range of the finite values of `values`, or `None` when there is none.
fn finite_range(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// `(lo, hi)` widened by `fraction` of its span on both sides (by 1 when empty).
fn padded((lo, hi): (f64, f64), fraction: f64) -> (f64, f64) {
    let span = hi - lo;
    if span > 0.0 {
        (lo - fraction * span, hi + fraction * span)
    } else {
        let pad = if lo != 0.0 { 0.1 * lo.abs() } else { 1.0 };
        (lo - pad, hi + pad)
    }
}

/// The finite runs of `points`: a line is broken at every non-finite point.
fn finite_runs(points: &[(f64, f64)]) -> impl Iterator<Item = &[(f64, f64)]> {
    points
        .split(|(x, y)| !(x.is_finite() && y.is_finite()))
        .filter(|run| !run.is_empty())
}

/// A value for a label, with about three significant digits.
fn short(v: f64) -> String {
    if !v.is_finite() {
        return "–".into();
    }
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 0.01 {
        format!("{v:.2}")
    } else {
        format!("{v:.1e}")
    }
}

/// A tick label: as few digits as the value needs, a true minus sign.
fn tick_label(v: f64) -> String {
    let a = v.abs();
    let text = if a < 1e-9 {
        "0".to_string()
    } else if !(1e-4..1e6).contains(&a) {
        format!("{v:e}")
    } else {
        let fixed = format!("{v:.6}");
        fixed
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    };
    text.replace('-', "−")
}

/// `hi` rounded up to a multiple of a round step when that adds at most 2 % of
/// the span (so that a 0-119.99 s axis ends at 120 s with a tick).
fn round_end(lo: f64, hi: f64) -> f64 {
    let span = hi - lo;
    if span.is_nan() || span <= 0.0 {
        return hi;
    }
    let step = 10f64.powf(span.log10().floor() - 1.0);
    let rounded = (hi / step).ceil() * step;
    if rounded - hi <= 0.02 * span {
        rounded
    } else {
        hi
    }
}

/// The circled number of phase `i` (0-based): ① … ⑩, then `(11)`, ...
fn phase_number(i: usize) -> String {
    if i < 10 {
        char::from_u32(0x2460 + i as u32)
            .map(String::from)
            .unwrap_or_default()
    } else {
        format!("({})", i + 1)
    }
}

/// What a legend entry shows beside its label.
enum Key {
    Line(RGBAColor),
    Patch(RGBAColor),
}

/// Draws `entries` right-aligned in the strip that ends just above pixel row
/// `bottom`, ending at column `right`, and `caption` left-aligned from `left`.
fn header(
    root: &Area<'_>,
    (left, right, bottom): (i32, i32, i32),
    caption: &str,
    entries: &[(Key, &str)],
) -> anyhow::Result<()> {
    let y = bottom - HEADER_PX as i32 / 2;
    if !caption.is_empty() {
        root.draw_text(
            caption,
            &anchored(font(SUBTITLE_PX), HPos::Left, VPos::Center),
            (left, y),
        )?;
    }
    let style = font(LEGEND_PX);
    let swatch = 34;
    let widths = entries
        .iter()
        .map(|(_, label)| Ok(root.estimate_text_size(label, &style)?.0 as i32))
        .collect::<anyhow::Result<Vec<i32>>>()?;
    let total: i32 = widths.iter().map(|w| swatch + 8 + w + 26).sum();
    let mut x = right - total + 26;
    for ((key, label), width) in entries.iter().zip(widths) {
        match key {
            Key::Line(c) => root.draw(&PathElement::new(
                vec![(x, y), (x + swatch, y)],
                c.stroke_width(3),
            ))?,
            Key::Patch(c) => root.draw(&Rectangle::new(
                [(x, y - 8), (x + swatch, y + 8)],
                c.filled(),
            ))?,
        }
        root.draw_text(
            label,
            &anchored(style.clone(), HPos::Left, VPos::Center),
            (x + swatch + 8, y),
        )?;
        x += swatch + 8 + width + 26;
    }
    Ok(())
}

/// Writes "no data" in the middle of a chart's plotting area.
fn no_data(root: &Area<'_>, chart: &Chart<'_, '_>) -> anyhow::Result<()> {
    let (xs, ys) = chart.plotting_area().get_pixel_range();
    note_box(root, ((xs.start + xs.end) / 2, (ys.start + ys.end) / 2))
}

/// Writes "no data" centred on `centre` over a white box.
fn note_box(root: &Area<'_>, (x, y): (i32, i32)) -> anyhow::Result<()> {
    let style = font(AXIS_PX).color(&GREY);
    let (w, h) = root.estimate_text_size("no data", &style)?;
    let (w, h) = (w as i32 / 2 + 12, h as i32 / 2 + 8);
    root.draw(&Rectangle::new(
        [(x - w, y - h), (x + w, y + h)],
        WHITE.filled(),
    ))?;
    root.draw_text(
        "no data",
        &anchored(style, HPos::Center, VPos::Center),
        (x, y),
    )?;
    Ok(())
}

/// The colour of line `i` of a chart: the palette, later lines a little transparent.
fn line_colour(i: usize) -> RGBAColor {
    PALETTE[i % PALETTE.len()].mix(if i == 0 { 1.0 } else { 0.7 })
}

/// Draws `lines` with the palette colours, breaking them at non-finite points
/// (a lone finite point is a dot). Later lines are drawn slightly transparent, so that a line that lies on an
/// earlier one (F1 and F2 are often nearly equal) leaves it visible.
fn draw_lines(chart: &mut Chart<'_, '_>, lines: &[Series<'_>]) -> anyhow::Result<()> {
    let (x0, x1) = {
        let range = chart.x_range();
        (range.start, range.end)
    };
    let columns = chart.plotting_area().get_pixel_range().0.len().max(1);
    for (i, series) in lines.iter().enumerate() {
        let colour = line_colour(i);
        for run in finite_runs(series.points) {
            let run = decimate(run, (x0, x1), columns);
            let style = colour.stroke_width(2);
            if run.len() == 1 {
                chart.draw_series(std::iter::once(Circle::new(run[0], 1, style.filled())))?;
            }
            // Segment by segment: plotters joins a thick polyline with mitres, which
            // break up on the sharp reversals of a dense, noisy signal.
            chart.draw_series(
                run.windows(2)
                    .map(|w| PathElement::new(vec![w[0], w[1]], style)),
            )?;
        }
    }
    Ok(())
}

/// The points of `run` that matter at `columns` pixel columns over `x0..x1`: in
/// each column the first, lowest, highest and last point, in their order (the M4
/// reduction: the drawn line looks the same, without the broken strokes of
/// thousands of sub-pixel segments). Short runs are returned whole.
fn decimate(run: &[(f64, f64)], (x0, x1): (f64, f64), columns: usize) -> Vec<(f64, f64)> {
    if run.len() <= 4 * columns || x1 <= x0 {
        return run.to_vec();
    }
    let column = |x: f64| ((x - x0) / (x1 - x0) * columns as f64).floor() as i64;
    let mut kept = Vec::with_capacity(4 * columns + 4);
    let mut start = 0;
    while start < run.len() {
        let c = column(run[start].0);
        let mut end = start + 1;
        while end < run.len() && column(run[end].0) == c {
            end += 1;
        }
        let bucket = &run[start..end];
        let (mut low, mut high) = (0, 0);
        for (k, p) in bucket.iter().enumerate() {
            if p.1 < bucket[low].1 {
                low = k;
            }
            if p.1 > bucket[high].1 {
                high = k;
            }
        }
        let mut picks = [0, low, high, bucket.len() - 1];
        picks.sort_unstable();
        let mut last = None;
        for k in picks {
            if last != Some(k) {
                kept.push(bucket[k]);
                last = Some(k);
            }
        }
        start = end;
    }
    kept
}

/// A dashed line between two points of a chart.
fn dashed(
    chart: &mut Chart<'_, '_>,
    from: (f64, f64),
    to: (f64, f64),
    style: ShapeStyle,
) -> anyhow::Result<()> {
    chart.draw_series(DashedLineSeries::new([from, to], 10, 7, style))?;
    Ok(())
}

/// The usual mesh: light grid, readable tick labels and axis descriptions.
fn mesh(chart: &mut Chart<'_, '_>, x_desc: &str, y_desc: &str) -> anyhow::Result<()> {
    let mut mesh = chart.configure_mesh();
    mesh.bold_line_style(GRID)
        .max_light_lines(0)
        .label_style(font(TICK_PX))
        .axis_desc_style(font(AXIS_PX))
        .x_labels(12)
        .y_labels(8)
        .x_label_formatter(&|v| tick_label(*v))
        .y_label_formatter(&|v| tick_label(*v))
        .y_desc(y_desc);
    if !x_desc.is_empty() {
        mesh.x_desc(x_desc);
    }
    mesh.draw()?;
    Ok(())
}
