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
static FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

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

/// Stacked time-series panels sharing the time axis (s), like the paper's Figs. 5,
/// 6 and 8: each panel has its own y axis, caption and legend (above the panel, so
/// no data is hidden); `phases` are marked in every panel by dashed vertical lines,
/// numbered ①②③ over the top panel and listed in a key under the title.
///
/// The time axis spans the finite x values of all series. Empty series or panels
/// give an empty chart marked "no data"; no panel at all is an error.
pub fn time_series_panels(
    path: &Path,
    title: &str,
    panels: &[Panel<'_>],
    phases: &[Phase],
) -> anyhow::Result<()> {
    ensure!(!panels.is_empty(), "a time-series figure needs a panel");
    let height = SIZE.1.max(120 + 340 * panels.len() as u32);
    let all_x = panels
        .iter()
        .flat_map(|p| p.series.iter())
        .flat_map(|s| s.points.iter().filter(|(_, y)| y.is_finite()).map(|p| p.0));
    let (x0, x1) = match finite_range(all_x) {
        Some((lo, hi)) if hi > lo => (lo, round_end(lo, hi)),
        Some(range) => padded(range, 0.0),
        None => (0.0, 1.0),
    };
    render(path, (SIZE.0, height), |root| {
        let mut area = titled(root, title)?;
        if !phases.is_empty() {
            let key = phases
                .iter()
                .enumerate()
                .map(|(i, p)| format!("{} {}", phase_number(i), p.label))
                .collect::<Vec<_>>()
                .join("      ");
            let (w, _) = root.dim_in_pixel();
            let (strip, rest) = area.split_vertically(32);
            strip.draw_text(
                &key,
                &anchored(font(SUBTITLE_PX), HPos::Center, VPos::Top),
                (w as i32 / 2, 0),
            )?;
            area = rest;
        }
        let n = panels.len();
        for (i, (panel, cell)) in panels.iter().zip(area.split_evenly((n, 1))).enumerate() {
            let first = i == 0;
            let last = i + 1 == n;
            let numbers_px = if first && !phases.is_empty() { 30 } else { 0 };
            let y_range = finite_range(
                panel
                    .series
                    .iter()
                    .flat_map(|s| s.points.iter())
                    .filter(|(x, _)| x.is_finite())
                    .map(|p| p.1),
            );
            let (y0, y1) = padded(y_range.unwrap_or((-1.0, 1.0)), 0.06);
            let mut chart = ChartBuilder::on(&cell)
                .margin_left(12)
                .margin_right(30)
                .margin_top(HEADER_PX + numbers_px)
                .margin_bottom(if last { 8 } else { 14 })
                .x_label_area_size(if last { 62 } else { 34 })
                .y_label_area_size(96)
                .build_cartesian_2d(x0..x1, y0..y1)?;
            mesh(
                &mut chart,
                if last { "time (s)" } else { "" },
                panel.y_label,
            )?;
            draw_lines(&mut chart, &panel.series)?;
            for phase in phases {
                if phase.start_s > x0 && phase.start_s < x1 {
                    dashed(
                        &mut chart,
                        (phase.start_s, y0),
                        (phase.start_s, y1),
                        BLACK.stroke_width(2),
                    )?;
                }
            }
            if y_range.is_none() {
                no_data(root, &chart)?;
            }
            let (xs, ys) = chart.plotting_area().get_pixel_range();
            if numbers_px > 0 {
                for (k, phase) in phases.iter().enumerate() {
                    let start = phase.start_s.clamp(x0, x1);
                    let end = phases
                        .get(k + 1)
                        .map_or(x1, |next| next.start_s)
                        .clamp(x0, x1);
                    if end <= start {
                        continue;
                    }
                    let (px, _) = chart.backend_coord(&((start + end) / 2.0, y1));
                    root.draw_text(
                        &phase_number(k),
                        &anchored(font(AXIS_PX + 4), HPos::Center, VPos::Center),
                        (px, ys.start - numbers_px as i32 / 2),
                    )?;
                }
            }
            let entries: Vec<(Key, &str)> = panel
                .series
                .iter()
                .enumerate()
                .map(|(k, s)| (Key::Line(line_colour(k)), s.label))
                .collect();
            header(
                root,
                (xs.start, xs.end, ys.start - numbers_px as i32),
                panel.caption,
                &entries,
            )?;
        }
        Ok(())
    })
}

/// A histogram of `values` in `bins` equal bins over their range (Fig. 4: RMS
/// interaction force after learning, one value per trial), y axis "trials", with
/// `baseline` as a labelled dashed vertical line. The x axis stretches to show the
/// baseline; `n`, mean and median are noted in the corner. Non-finite values are
/// left out (and counted in the note); no finite value gives an empty chart.
pub fn histogram(
    path: &Path,
    title: &str,
    x_label: &str,
    values: &[f64],
    bins: usize,
    baseline: Option<f64>,
) -> anyhow::Result<()> {
    ensure!(bins > 0, "a histogram needs at least one bin");
    let mut finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    finite.sort_by(f64::total_cmp);
    let left_out = values.len() - finite.len();
    let data_range = finite_range(finite.iter().copied());
    let (lo, width) = match data_range {
        Some((lo, hi)) if hi > lo => (lo, (hi - lo) / bins as f64),
        Some((v, _)) => {
            // All equal: the value in the middle of the middle bin.
            let width = if v != 0.0 { 0.02 * v.abs() } else { 0.1 };
            (v - width * ((bins / 2) as f64 + 0.5), width)
        }
        None => (0.0, 1.0 / bins as f64),
    };
    let mut counts = vec![0usize; bins];
    for v in &finite {
        let k = ((v - lo) / width).floor().max(0.0) as usize;
        counts[k.min(bins - 1)] += 1;
    }
    let hi = lo + width * bins as f64;
    let x_extent = finite_range([lo, hi, baseline.unwrap_or(f64::NAN)]).unwrap_or((lo, hi));
    let (mut x0, x1) = padded(x_extent, 0.04);
    if x_extent.0 >= 0.0 && x_extent.0 <= 0.25 * (x_extent.1 - x_extent.0) {
        x0 = 0.0;
    }
    let most = counts.iter().copied().max().unwrap_or(0).max(1);
    let top = most as f64 * 1.15;
    render(path, SIZE, |root| {
        let area = titled(root, title)?;
        let mut chart = ChartBuilder::on(&area)
            .margin_left(12)
            .margin_right(36)
            .margin_top(HEADER_PX)
            .margin_bottom(8)
            .x_label_area_size(62)
            .y_label_area_size(96)
            .build_cartesian_2d(x0..x1, 0.0..top)?;
        chart
            .configure_mesh()
            .bold_line_style(GRID)
            .max_light_lines(0)
            .disable_x_mesh()
            .label_style(font(TICK_PX))
            .axis_desc_style(font(AXIS_PX))
            .x_labels(12)
            .y_labels((most + 1).clamp(2, 8))
            .x_label_formatter(&|v| tick_label(*v))
            .y_label_formatter(&|v| {
                if v.fract() == 0.0 {
                    tick_label(*v)
                } else {
                    String::new()
                }
            })
            .x_desc(x_label)
            .y_desc("trials")
            .draw()?;
        let fill = PALETTE[0].mix(0.75);
        chart.draw_series(
            counts
                .iter()
                .enumerate()
                .filter(|(_, &c)| c > 0)
                .map(|(k, &c)| {
                    let left = lo + width * k as f64;
                    Rectangle::new([(left, 0.0), (left + width, c as f64)], fill.filled())
                }),
        )?;
        chart.draw_series(
            counts
                .iter()
                .enumerate()
                .filter(|(_, &c)| c > 0)
                .map(|(k, &c)| {
                    let left = lo + width * k as f64;
                    Rectangle::new(
                        [(left, 0.0), (left + width, c as f64)],
                        PALETTE[0].stroke_width(1),
                    )
                }),
        )?;
        let (xs, ys) = chart.plotting_area().get_pixel_range();
        if let Some(b) = baseline.filter(|b| b.is_finite()) {
            dashed(&mut chart, (b, 0.0), (b, top), REFERENCE.stroke_width(3))?;
            let (px, py) = chart.backend_coord(&(b, top * 0.97));
            let (h, dx) = if px > (xs.start + xs.end) / 2 {
                (HPos::Right, -10)
            } else {
                (HPos::Left, 10)
            };
            root.draw_text(
                &format!("baseline {}", short(b)),
                &anchored(font(LEGEND_PX).color(&REFERENCE), h, VPos::Top),
                (px + dx, py),
            )?;
        }
        let note = if finite.is_empty() {
            no_data(root, &chart)?;
            String::new()
        } else {
            let mean = finite.iter().sum::<f64>() / finite.len() as f64;
            let mid = finite.len() / 2;
            let median = if finite.len() % 2 == 1 {
                finite[mid]
            } else {
                (finite[mid - 1] + finite[mid]) / 2.0
            };
            let mut note = format!(
                "n = {}     mean {}     median {}",
                finite.len(),
                short(mean),
                short(median)
            );
            if left_out > 0 {
                note.push_str(&format!("     ({left_out} non-finite left out)"));
            }
            note
        };
        header(root, (xs.start, xs.end, ys.start), &note, &[])?;
        Ok(())
    })
}

/// A line over `x` with a shaded band (the hidden-size sweep): each point is
/// `(x, low, mid, high)`, e.g. `(hidden units, p10, mean, p90)`; `mid_label` names
/// the line (e.g. `"mean"`) and the band is labelled `"p10–p90"`. `reference`
/// `(value, label)` is drawn as a dashed horizontal line (e.g. the baseline).
/// Points are sorted by `x`; points with a non-finite `x` or `mid` are left out (a
/// non-finite `low`/`high` only drops the band there). The y axis starts at 0 when
/// every value is non-negative. No point gives an empty chart.
pub fn band_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    mid_label: &str,
    points: &[(f64, f64, f64, f64)],
    reference: Option<(f64, &str)>,
) -> anyhow::Result<()> {
    let mut points: Vec<(f64, f64, f64, f64)> = points
        .iter()
        .copied()
        .filter(|p| p.0.is_finite() && p.2.is_finite())
        .collect();
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    let reference = reference.filter(|r| r.0.is_finite());
    let x_range = finite_range(points.iter().map(|p| p.0));
    let (x0, x1) = match x_range {
        Some((lo, hi)) if hi > lo => {
            let step = (hi - lo) / (points.len().max(2) - 1) as f64;
            (lo - step / 2.0, hi + step / 2.0)
        }
        Some(range) => padded(range, 0.0),
        None => (0.0, 1.0),
    };
    let ys = points
        .iter()
        .flat_map(|p| [p.1, p.2, p.3])
        .chain(reference.map(|r| r.0));
    let y_range = finite_range(ys);
    let (mut y0, y1) = padded(y_range.unwrap_or((0.0, 1.0)), 0.08);
    if y_range.is_some_and(|(lo, _)| lo >= 0.0) {
        y0 = 0.0;
    }
    render(path, SIZE, |root| {
        let area = titled(root, title)?;
        let mut chart = ChartBuilder::on(&area)
            .margin_left(12)
            .margin_right(36)
            .margin_top(HEADER_PX)
            .margin_bottom(8)
            .x_label_area_size(62)
            .y_label_area_size(96)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        mesh(&mut chart, x_label, y_label)?;
        let band_colour = PALETTE[0].mix(0.22);
        // The band, one polygon per run of points with a finite low and high.
        for run in points.split(|p| !(p.1.is_finite() && p.3.is_finite())) {
            if run.len() >= 2 {
                let outline: Vec<(f64, f64)> = run
                    .iter()
                    .map(|p| (p.0, p.3))
                    .chain(run.iter().rev().map(|p| (p.0, p.1)))
                    .collect();
                chart.draw_series(std::iter::once(Polygon::new(outline, band_colour.filled())))?;
            } else if let [p] = run {
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(p.0, p.1), (p.0, p.3)],
                    band_colour.stroke_width(8),
                )))?;
            }
        }
        for bound in [
            |p: &(f64, f64, f64, f64)| (p.0, p.1),
            |p: &(f64, f64, f64, f64)| (p.0, p.3),
        ] {
            let line: Vec<(f64, f64)> = points.iter().map(bound).collect();
            for run in finite_runs(&line) {
                chart.draw_series(LineSeries::new(
                    run.iter().copied(),
                    PALETTE[0].mix(0.5).stroke_width(1),
                ))?;
            }
        }
        let mid: Vec<(f64, f64)> = points.iter().map(|p| (p.0, p.2)).collect();
        chart.draw_series(LineSeries::new(
            mid.iter().copied(),
            PALETTE[0].stroke_width(3),
        ))?;
        chart.draw_series(mid.iter().map(|&p| Circle::new(p, 5, PALETTE[0].filled())))?;
        let entries = vec![
            (Key::Line(line_colour(0)), mid_label),
            (Key::Patch(band_colour), "p10–p90"),
        ];
        if let Some((value, label)) = reference {
            dashed(
                &mut chart,
                (x0, value),
                (x1, value),
                REFERENCE.stroke_width(3),
            )?;
            let (px, py) = chart.backend_coord(&(x1, value));
            root.draw_text(
                &format!("{label} {}", short(value)),
                &anchored(font(LEGEND_PX).color(&REFERENCE), HPos::Right, VPos::Bottom),
                (px - 10, py - 6),
            )?;
        }
        let (xs, ys) = chart.plotting_area().get_pixel_range();
        header(root, (xs.start, xs.end, ys.start), "", &entries)?;
        if points.is_empty() {
            no_data(root, &chart)?;
        }
        Ok(())
    })
}

/// The colour of `t` in 0..=1 on the viridis scale (dark purple to yellow).
fn viridis(t: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 9] = [
        (68.0, 1.0, 84.0),
        (71.0, 44.0, 122.0),
        (59.0, 81.0, 139.0),
        (44.0, 113.0, 142.0),
        (33.0, 144.0, 141.0),
        (39.0, 173.0, 129.0),
        (92.0, 200.0, 99.0),
        (170.0, 220.0, 50.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let s = t * (STOPS.len() - 1) as f64;
    let k = (s.floor() as usize).min(STOPS.len() - 2);
    let f = s - k as f64;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    let mix = |u: f64, v: f64| (u + (v - u) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// A heat map of a grid (e.g. robustness to parameter changes): `values[i][j]` is
/// the cell in row `y_ticks[i]` (row 0 at the bottom) and column `x_ticks[j]`,
/// coloured on the viridis scale from the smallest to the largest finite value,
/// with its value printed in it; a colour bar on the right is labelled `unit`.
/// Non-finite cells are grey and show "–". The shape of `values` must match the
/// ticks; an empty grid gives an empty chart.
#[allow(clippy::too_many_arguments)]
pub fn heatmap(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    x_ticks: &[String],
    y_ticks: &[String],
    values: &[Vec<f64>],
    unit: &str,
) -> anyhow::Result<()> {
    ensure!(
        values.len() == y_ticks.len(),
        "the heat map has {} rows of values for {} y ticks",
        values.len(),
        y_ticks.len()
    );
    for (i, row) in values.iter().enumerate() {
        if row.len() != x_ticks.len() {
            bail!(
                "row {i} of the heat map has {} values for {} x ticks",
                row.len(),
                x_ticks.len()
            );
        }
    }
    let (nx, ny) = (x_ticks.len(), y_ticks.len());
    let range = finite_range(values.iter().flatten().copied());
    let (lo, hi) = match range {
        Some((lo, hi)) if hi > lo => (lo, hi),
        Some(r) => padded(r, 0.0),
        None => (0.0, 1.0),
    };
    let scale = |v: f64| (v - lo) / (hi - lo);
    render(path, SIZE, |root| {
        let area = titled(root, title)?;
        let (w, _) = area.dim_in_pixel();
        let (grid_area, bar_area) = area.split_horizontally(w - 170);
        let mut chart = ChartBuilder::on(&grid_area)
            .margin_left(12)
            .margin_right(10)
            .margin_top(HEADER_PX / 2)
            .margin_bottom(8)
            .x_label_area_size(62)
            .y_label_area_size(130)
            .build_cartesian_2d(0.0..nx.max(1) as f64, 0.0..ny.max(1) as f64)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(0)
            .y_labels(0)
            .axis_desc_style(font(AXIS_PX))
            .x_desc(x_label)
            .y_desc(y_label)
            .draw()?;
        let (xs, ys) = chart.plotting_area().get_pixel_range();
        // Tick labels at the cell centres.
        for (j, tick) in x_ticks.iter().enumerate() {
            let (px, _) = chart.backend_coord(&(j as f64 + 0.5, 0.0));
            root.draw_text(
                tick,
                &anchored(font(TICK_PX), HPos::Center, VPos::Top),
                (px, ys.end + 10),
            )?;
        }
        for (i, tick) in y_ticks.iter().enumerate() {
            let (_, py) = chart.backend_coord(&(0.0, i as f64 + 0.5));
            root.draw_text(
                tick,
                &anchored(font(TICK_PX), HPos::Right, VPos::Center),
                (xs.start - 10, py),
            )?;
        }
        let cell_w = (xs.end - xs.start) / nx.max(1) as i32;
        let cell_h = (ys.end - ys.start) / ny.max(1) as i32;
        let value_px = (cell_h / 3).clamp(10, 26).min(cell_w / 4).max(10) as u32;
        for (i, row) in values.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                let (x, y) = (j as f64, i as f64);
                let colour = if v.is_finite() {
                    viridis(scale(v))
                } else {
                    RGBColor(190, 190, 190)
                };
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(x, y), (x + 1.0, y + 1.0)],
                    colour.filled(),
                )))?;
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(x, y), (x + 1.0, y + 1.0)],
                    WHITE.stroke_width(2),
                )))?;
                let ink = if v.is_finite() && scale(v) < 0.6 {
                    WHITE
                } else {
                    BLACK
                };
                let centre = chart.backend_coord(&(x + 0.5, y + 0.5));
                root.draw_text(
                    &short(v),
                    &anchored(font(value_px).color(&ink), HPos::Center, VPos::Center),
                    centre,
                )?;
            }
        }
        if nx == 0 || ny == 0 {
            note_box(root, ((xs.start + xs.end) / 2, (ys.start + ys.end) / 2))?;
        }
        // The colour bar, aligned with the grid.
        let (_, bar_h) = bar_area.dim_in_pixel();
        let top_px = ys.start - bar_area.get_base_pixel().1;
        let mut bar = ChartBuilder::on(&bar_area)
            .margin_left(10)
            .margin_right(80)
            .margin_top(top_px.max(0) as u32)
            .margin_bottom((bar_h as i32 - (ys.end - bar_area.get_base_pixel().1)).max(0) as u32)
            .y_label_area_size(0)
            .right_y_label_area_size(70)
            .build_cartesian_2d(0.0..1.0, lo..hi)?;
        bar.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .label_style(font(TICK_PX))
            .axis_desc_style(font(AXIS_PX))
            .y_labels(6)
            .y_label_formatter(&|v| tick_label(*v))
            .draw()?;
        let steps = 100;
        bar.draw_series((0..steps).map(|k| {
            let a = lo + (hi - lo) * k as f64 / steps as f64;
            let b = lo + (hi - lo) * (k + 1) as f64 / steps as f64;
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                viridis((k as f64 + 0.5) / steps as f64).filled(),
            )
        }))?;
        let (bxs, bys) = bar.plotting_area().get_pixel_range();
        root.draw_text(
            unit,
            &anchored(font(AXIS_PX), HPos::Center, VPos::Bottom),
            ((bxs.start + bxs.end) / 2 + 20, bys.start - 16),
        )?;
        Ok(())
    })
}

/// The phases of a trace, from its `mode` column: a new phase wherever the mode
/// changes, labelled "RLNNs off", "learning" or "frozen" (another mode keeps its
/// name). Pass explicit [`Phase`]s for the paper's wording instead.
pub fn phases_from_modes(trace: &[TraceRow]) -> Vec<Phase> {
    let mut phases: Vec<Phase> = Vec::new();
    let mut previous: Option<&str> = None;
    for row in trace {
        if previous != Some(row.mode.as_str()) {
            let label = match row.mode.as_str() {
                "off" => "RLNNs off",
                "learning" => "learning",
                "frozen" => "frozen",
                other => other,
            };
            phases.push(Phase::new(row.t_s, label));
            previous = Some(row.mode.as_str());
        }
    }
    phases
}

/// Reads a trace written by `hmc simulate --trace FILE.csv`.
pub fn read_trace(path: &Path) -> anyhow::Result<Vec<TraceRow>> {
    let mut reader =
        csv::Reader::from_path(path).with_context(|| format!("cannot open {}", path.display()))?;
    reader
        .deserialize()
        .enumerate()
        .map(|(k, row)| {
            row.with_context(|| format!("{}: cannot read row {}", path.display(), k + 1))
        })
        .collect()
}

/// The layout of Figs. 5 and 8: (a) interaction forces F1 and F2, (b) trajectory
/// corrections Δx1 and Δx2, over the trace's time, with `phases` marked.
pub fn forces_and_corrections(
    path: &Path,
    title: &str,
    trace: &[TraceRow],
    phases: &[Phase],
) -> anyhow::Result<()> {
    let column = |f: fn(&TraceRow) -> f64| -> Vec<(f64, f64)> {
        trace.iter().map(|r| (r.t_s, f(r))).collect()
    };
    let (f1, f2) = (column(|r| r.f1_n), column(|r| r.f2_n));
    let (dx1, dx2) = (column(|r| r.dx1_mm), column(|r| r.dx2_mm));
    let pair = |a: &'static str, pa, b: &'static str, pb| {
        vec![
            Series {
                label: a,
                points: pa,
            },
            Series {
                label: b,
                points: pb,
            },
        ]
    };
    time_series_panels(
        path,
        title,
        &[
            Panel {
                caption: "(a) interaction forces",
                y_label: "force (N)",
                series: pair("F₁", &f1, "F₂", &f2),
            },
            Panel {
                caption: "(b) trajectory corrections",
                y_label: "correction (mm)",
                series: pair("Δx₁", &dx1, "Δx₂", &dx2),
            },
        ],
        phases,
    )
}

/// Draws the paper's Figs. 5 and 6 from a trace into `out_dir`: `fig5.png`
/// ((a) interaction forces F1 and F2, (b) trajectory corrections Δx1 and Δx2) and
/// `fig6.png` ((a) internal force, (b) object position error x_M^d − x_M in mm),
/// with `phases` marked; returns the paths written. Use it for the start-stop test
/// too (Fig. 8 has the layout of Fig. 5: rename or copy the file).
pub fn trace_figures(
    trace: &[TraceRow],
    phases: &[Phase],
    out_dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let column = |f: fn(&TraceRow) -> f64| -> Vec<(f64, f64)> {
        trace.iter().map(|r| (r.t_s, f(r))).collect()
    };
    let internal = column(|r| r.internal_n);
    let error = column(|r| (r.x_m_desired_m - r.x_m_m) * 1000.0);
    let fig5 = out_dir.join("fig5.png");
    forces_and_corrections(
        &fig5,
        "Typical performance on the manipulation task",
        trace,
        phases,
    )?;
    let fig6 = out_dir.join("fig6.png");
    time_series_panels(
        &fig6,
        "Typical performance on the manipulation task",
        &[
            Panel {
                caption: "(a) internal force",
                y_label: "internal force (N)",
                series: vec![Series {
                    label: "internal force",
                    points: &internal,
                }],
            },
            Panel {
                caption: "(b) object position error (desired − actual)",
                y_label: "position error (mm)",
                series: vec![Series {
                    label: "position error",
                    points: &error,
                }],
            },
        ],
        phases,
    )?;
    Ok(vec![fig5, fig6])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory under the system temporary directory, removed when
    /// dropped unless `HMC_KEEP_FIGURES` is set (to look at the figures).
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> Self {
            let dir =
                std::env::temp_dir().join(format!("hmc-figures-{name}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            Self(dir)
        }

        fn join(&self, name: &str) -> PathBuf {
            self.0.join(name)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            if std::env::var_os("HMC_KEEP_FIGURES").is_none() {
                let _ = std::fs::remove_dir_all(&self.0);
            }
        }
    }

    fn temp_dir(name: &str) -> TempDir {
        TempDir::new(name)
    }

    /// Decodes the PNG at `path` and checks its size and that it is not blank.
    fn check_png(path: &Path, size: (u32, u32)) {
        let bytes = std::fs::read(path).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
            "{} is not a PNG",
            path.display()
        );
        let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
            .unwrap()
            .to_rgb8();
        assert_eq!(img.dimensions(), size);
        let background = img.get_pixel(0, 0);
        let drawn = img.pixels().filter(|p| p != &background).count();
        assert!(drawn > 1000, "{} is nearly blank", path.display());
        let partial = path.with_file_name(format!(
            ".{}.partial",
            path.file_name().unwrap().to_string_lossy()
        ));
        assert!(!partial.exists(), "temporary file left behind");
    }

    /// A fake typical trial: forces shrink after learning starts at 10 s.
    fn fake_trace() -> Vec<TraceRow> {
        (0..12_000)
            .map(|k| {
                let t = k as f64 * 0.01;
                let (mode, gain) = match t {
                    t if t < 10.0 => ("off", 1.0),
                    t if t < 110.0 => ("learning", 0.25 + 0.75 * (-(t - 10.0) / 15.0).exp()),
                    _ => ("frozen", 0.25),
                };
                let wave = (std::f64::consts::TAU * 0.25 * t).sin();
                let noise = if mode == "learning" {
                    0.3 * gain * (t * 37.0).sin()
                } else {
                    0.0
                };
                let xd = 0.1 * wave;
                TraceRow {
                    t_s: t,
                    mode: mode.to_string(),
                    x_m_desired_m: xd,
                    x_m_m: xd - 0.02 * (std::f64::consts::TAU * 0.25 * t).cos(),
                    f1_n: 12.0 * gain * wave + 1.0,
                    f2_n: -11.0 * gain * wave + 1.5,
                    internal_n: 12.0 * gain * wave.abs(),
                    dx1_mm: (1.0 - gain) * 2.0 * wave + noise,
                    mu1_mm: 0.0,
                    sigma1_mm: gain,
                    r1: 0.0,
                    r_hat1: 0.0,
                    dx2_mm: -(1.0 - gain) * 1.8 * wave - noise,
                    mu2_mm: 0.0,
                    sigma2_mm: gain,
                    r2: 0.0,
                    r_hat2: 0.0,
                    held1: false,
                    held2: false,
                }
            })
            .collect()
    }

    #[test]
    fn trace_figures_from_a_fake_trial() {
        let dir = temp_dir("trace");
        let trace = fake_trace();
        let phases = phases_from_modes(&trace);
        assert_eq!(
            phases,
            vec![
                Phase::new(0.0, "RLNNs off"),
                Phase::new(10.0, "learning"),
                Phase::new(110.0, "frozen"),
            ]
        );
        let paper = [
            Phase::new(0.0, "before learning"),
            Phase::new(10.0, "during learning"),
            Phase::new(110.0, "after learning"),
        ];
        let written = trace_figures(&trace, &paper, &dir.0).unwrap();
        assert_eq!(written, vec![dir.join("fig5.png"), dir.join("fig6.png")]);
        for path in &written {
            check_png(path, SIZE);
        }
    }

    #[test]
    fn trace_reads_back_from_csv() {
        let dir = temp_dir("csv");
        let path = dir.join("trace.csv");
        let trace = fake_trace();
        files::write_csv(&path, &trace[..50]).unwrap();
        let back = read_trace(&path).unwrap();
        assert_eq!(back.len(), 50);
        assert_eq!(back[49].mode, "off");
        assert_eq!(back[49].t_s, trace[49].t_s);
        assert_eq!(back[49].f2_n, trace[49].f2_n);
    }

    #[test]
    fn three_panels_grow_the_figure_and_empty_panels_say_no_data() {
        let dir = temp_dir("panels");
        let line: Vec<(f64, f64)> = (0..300)
            .map(|k| {
                let t = k as f64 * 0.1;
                (t, if k == 150 { f64::NAN } else { t.sin() })
            })
            .collect();
        let path = dir.join("three.png");
        time_series_panels(
            &path,
            "Three panels",
            &[
                Panel {
                    caption: "(a) a line with a gap",
                    y_label: "value",
                    series: vec![Series {
                        label: "sin t",
                        points: &line,
                    }],
                },
                Panel {
                    caption: "(b) nothing",
                    y_label: "value",
                    series: vec![],
                },
                Panel {
                    caption: "(c) constant",
                    y_label: "value",
                    series: vec![Series {
                        label: "two",
                        points: &[(0.0, 2.0), (30.0, 2.0)],
                    }],
                },
            ],
            &[Phase::new(0.0, "off"), Phase::new(15.0, "on")],
        )
        .unwrap();
        check_png(&path, (SIZE.0, 1140));
        let empty = dir.join("empty.png");
        time_series_panels(
            &empty,
            "No data",
            &[Panel {
                caption: "",
                y_label: "value",
                series: vec![],
            }],
            &[],
        )
        .unwrap();
        check_png(&empty, SIZE);
        assert!(time_series_panels(&dir.join("none.png"), "none", &[], &[]).is_err());
    }

    /// Deterministic stand-in for RMS forces after learning: skewed around 1.2.
    fn fake_rms(n: usize) -> Vec<f64> {
        (0..n)
            .map(|k| {
                let u = ((k as f64 + 0.5) / n as f64 * 7.3).fract();
                let v = ((k as f64 * 0.618_033_988_7).fract() + u) / 2.0;
                0.6 + 1.2 * v * v + 0.4 * u
            })
            .collect()
    }

    #[test]
    fn histogram_with_baseline() {
        let dir = temp_dir("histogram");
        let path = dir.join("fig4.png");
        let mut values = fake_rms(500);
        values.push(f64::NAN);
        histogram(
            &path,
            "RMS interaction force after learning (500 trials)",
            "RMS interaction force (N)",
            &values,
            30,
            Some(8.7),
        )
        .unwrap();
        check_png(&path, SIZE);
        let empty = dir.join("empty.png");
        histogram(&empty, "Empty", "x", &[], 10, Some(1.0)).unwrap();
        check_png(&empty, SIZE);
        let single = dir.join("single.png");
        histogram(&single, "One value", "x", &[3.0, 3.0], 10, None).unwrap();
        check_png(&single, SIZE);
        assert!(histogram(&dir.join("x.png"), "no bins", "x", &[1.0], 0, None).is_err());
    }

    #[test]
    fn band_chart_of_a_sweep() {
        let dir = temp_dir("band");
        let path = dir.join("sweep.png");
        let points: Vec<(f64, f64, f64, f64)> = (1..=12)
            .map(|k| {
                let h = 2.0 * k as f64;
                let mean = 1.0 + 6.0 / h + 0.02 * h;
                (h, mean * 0.7, mean, mean * 1.5)
            })
            .collect();
        band_chart(
            &path,
            "RMS interaction force after learning vs. hidden-layer size",
            "hidden units per net",
            "RMS interaction force (N)",
            "mean",
            &points,
            Some((8.7, "baseline")),
        )
        .unwrap();
        check_png(&path, SIZE);
        let empty = dir.join("empty.png");
        band_chart(&empty, "Empty", "x", "y", "mean", &[], None).unwrap();
        check_png(&empty, SIZE);
        let gappy = dir.join("gappy.png");
        band_chart(
            &gappy,
            "Gappy",
            "x",
            "y",
            "median",
            &[
                (1.0, 0.5, 1.0, 1.5),
                (2.0, f64::NAN, 1.2, f64::NAN),
                (3.0, 0.7, 1.1, 1.6),
                (f64::NAN, 0.0, 0.0, 0.0),
            ],
            Some((f64::NAN, "ignored")),
        )
        .unwrap();
        check_png(&gappy, SIZE);
    }

    #[test]
    fn heatmap_of_a_grid() {
        let dir = temp_dir("heatmap");
        let path = dir.join("grid.png");
        let x_ticks: Vec<String> = ["0.5×", "0.75×", "1×", "1.5×", "2×"]
            .map(String::from)
            .to_vec();
        let y_ticks: Vec<String> = ["0.1 kg", "0.5 kg", "1 kg", "2 kg"]
            .map(String::from)
            .to_vec();
        let values: Vec<Vec<f64>> = (0..4)
            .map(|i| {
                (0..5)
                    .map(|j| {
                        if (i, j) == (3, 4) {
                            f64::NAN
                        } else {
                            1.0 + 0.4 * i as f64 + 0.9 * j as f64
                        }
                    })
                    .collect()
            })
            .collect();
        heatmap(
            &path,
            "RMS interaction force after learning",
            "object stiffness k (× paper)",
            "object mass M",
            &x_ticks,
            &y_ticks,
            &values,
            "N",
        )
        .unwrap();
        check_png(&path, SIZE);
        let empty = dir.join("empty.png");
        heatmap(&empty, "Empty", "x", "y", &[], &[], &[], "N").unwrap();
        check_png(&empty, SIZE);
        assert!(heatmap(
            &dir.join("bad.png"),
            "bad",
            "x",
            "y",
            &x_ticks,
            &y_ticks,
            &[],
            "N"
        )
        .is_err());
    }

    /// Draws Figs. 5 and 6 from a real trace: `hmc simulate --trace /tmp/t.csv`, then
    /// `HMC_TRACE=/tmp/t.csv HMC_FIGURES_OUT=/tmp/figs cargo test --release -p hmc
    /// --lib figures::tests::demo_from_a_trace -- --ignored` (defaults as shown).
    #[test]
    #[ignore = "needs a trace written by `hmc simulate --trace`"]
    fn demo_from_a_trace() {
        let trace_path = std::env::var_os("HMC_TRACE").map_or("/tmp/t.csv".into(), PathBuf::from);
        let out = std::env::var_os("HMC_FIGURES_OUT").map_or("/tmp/figs".into(), PathBuf::from);
        let trace = read_trace(&trace_path).unwrap();
        let first_mode = |mode: &str| trace.iter().find(|r| r.mode == mode).map(|r| r.t_s);
        let mut phases = vec![Phase::new(trace[0].t_s, "before learning")];
        phases.extend(first_mode("learning").map(|t| Phase::new(t, "during learning")));
        phases.extend(first_mode("frozen").map(|t| Phase::new(t, "after learning")));
        for path in trace_figures(&trace, &phases, &out).unwrap() {
            check_png(&path, SIZE);
            crate::outln!("{}", path.display()).unwrap();
        }
    }

    #[test]
    fn decimation_keeps_the_extremes_in_order() {
        let run: Vec<(f64, f64)> = (0..1000).map(|k| (k as f64, (k % 7) as f64)).collect();
        let kept = decimate(&run, (0.0, 1000.0), 10);
        assert!(kept.len() <= 40 && kept.len() >= 20, "{}", kept.len());
        assert_eq!(kept.first(), run.first());
        assert_eq!(kept.last(), run.last());
        assert!(kept.windows(2).all(|w| w[0].0 < w[1].0));
        assert!(kept.iter().any(|p| p.1 == 6.0) && kept.iter().any(|p| p.1 == 0.0));
        assert_eq!(decimate(&run[..30], (0.0, 1000.0), 10), run[..30].to_vec());
    }

    #[test]
    fn helpers() {
        assert_eq!(phase_number(0), "①");
        assert_eq!(phase_number(2), "③");
        assert_eq!(phase_number(10), "(11)");
        assert_eq!(short(8.7), "8.70");
        assert_eq!(short(12.34), "12.3");
        assert_eq!(short(f64::NAN), "–");
        assert_eq!(finite_range([f64::NAN, 2.0, -1.0]), Some((-1.0, 2.0)));
        assert_eq!(finite_range([f64::NAN]), None);
        assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
        assert_eq!(viridis(1.0), RGBColor(253, 231, 37));
    }
}
