//! A histogram with a dashed reference line (Fig. 4).

use super::*;
use hmc_experiments::experiments::Distribution;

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
    let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    let left_out = values.len() - finite.len();
    let Bins { lo, width, counts } = Bins::of(&finite, bins);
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
        let mut chart = single_chart(&area, x0..x1, 0.0..top)?;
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
        draw_bars(&mut chart, lo, width, &counts)?;
        let (xs, ys) = chart.plotting_area().get_pixel_range();
        if let Some(b) = baseline.filter(|b| b.is_finite()) {
            draw_baseline(root, &mut chart, b, top)?;
        }
        if finite.is_empty() {
            no_data(root, &chart)?;
        }
        let note = note(&finite, left_out);
        header(root, (xs.start, xs.end, ys.start), &note, &[])?;
        Ok(())
    })
}

/// Equal bins from `lo`, `width` wide, and how many values fell in each.
struct Bins {
    lo: f64,
    width: f64,
    counts: Vec<usize>,
}

impl Bins {
    /// `bins` bins over the range of the finite values `finite`.
    fn of(finite: &[f64], bins: usize) -> Self {
        let (lo, width) = match finite_range(finite.iter().copied()) {
            Some((lo, hi)) if hi > lo => (lo, (hi - lo) / bins as f64),
            Some((v, _)) => {
                // All equal: the value in the middle of the middle bin.
                let width = if v != 0.0 { 0.02 * v.abs() } else { 0.1 };
                (v - width * ((bins / 2) as f64 + 0.5), width)
            }
            None => (0.0, 1.0 / bins as f64),
        };
        let mut counts = vec![0usize; bins];
        for v in finite {
            let k = ((v - lo) / width).floor().max(0.0) as usize;
            counts[k.min(bins - 1)] += 1;
        }
        Self { lo, width, counts }
    }
}

/// The bars, filled and outlined.
fn draw_bars(
    chart: &mut Chart<'_, '_>,
    lo: f64,
    width: f64,
    counts: &[usize],
) -> anyhow::Result<()> {
    let bars = || {
        counts
            .iter()
            .enumerate()
            .filter(|(_, &c)| c > 0)
            .map(move |(k, &c)| {
                let left = lo + width * k as f64;
                [(left, 0.0), (left + width, c as f64)]
            })
    };
    let fill = PALETTE[0].mix(0.75);
    chart.draw_series(bars().map(|corners| Rectangle::new(corners, fill.filled())))?;
    chart.draw_series(bars().map(|corners| Rectangle::new(corners, PALETTE[0].stroke_width(1))))?;
    Ok(())
}

/// The baseline as a labelled dashed vertical line up to `top`.
fn draw_baseline(
    root: &Area<'_>,
    chart: &mut Chart<'_, '_>,
    b: f64,
    top: f64,
) -> anyhow::Result<()> {
    let (xs, _) = chart.plotting_area().get_pixel_range();
    dashed(chart, (b, 0.0), (b, top), REFERENCE.stroke_width(3))?;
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
    Ok(())
}

/// `n`, mean and median of the finite values, and how many were left out.
fn note(finite: &[f64], left_out: usize) -> String {
    let Some(d) = Distribution::of(finite) else {
        return String::new();
    };
    let mut note = format!(
        "n = {}     mean {}     median {}",
        finite.len(),
        short(d.mean),
        short(d.median)
    );
    if left_out > 0 {
        note.push_str(&format!("     ({left_out} non-finite left out)"));
    }
    note
}
