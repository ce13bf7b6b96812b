//! A line with a percentile band (the hidden-size sweep).

use super::*;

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
        let mut chart = single_chart(&area, x0..x1, y0..y1)?;
        mesh(&mut chart, x_label, y_label)?;
        let band_colour = PALETTE[0].mix(0.22);
        draw_band(&mut chart, &points, band_colour)?;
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

/// The band between low and high (one polygon per run of points where both are
/// finite, a thick bar for a lone point), its edges, and the mid line with dots.
fn draw_band(
    chart: &mut Chart<'_, '_>,
    points: &[(f64, f64, f64, f64)],
    band_colour: RGBAColor,
) -> anyhow::Result<()> {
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
    Ok(())
}
