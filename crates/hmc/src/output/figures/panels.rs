//! Stacked time-series panels with the learning phases marked (Figs. 5, 6, 8).

use super::*;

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
            area = phase_key(root, area, phases)?;
        }
        let n = panels.len();
        for (i, (panel, cell)) in panels.iter().zip(area.split_evenly((n, 1))).enumerate() {
            let place = Place {
                first: i == 0,
                last: i + 1 == n,
            };
            draw_panel(root, &cell, panel, phases, (x0, x1), place)?;
        }
        Ok(())
    })
}

/// Where a panel sits in the stack.
#[derive(Clone, Copy)]
struct Place {
    first: bool,
    last: bool,
}

/// The key of the phases (① label ...) in a strip under the title; the area below it.
fn phase_key<'a>(root: &Area<'_>, area: Area<'a>, phases: &[Phase]) -> anyhow::Result<Area<'a>> {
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
    Ok(rest)
}

/// One panel: its lines, the phases' dashed lines (and their numbers over the
/// first panel), its caption and legend.
fn draw_panel(
    root: &Area<'_>,
    cell: &Area<'_>,
    panel: &Panel<'_>,
    phases: &[Phase],
    (x0, x1): (f64, f64),
    place: Place,
) -> anyhow::Result<()> {
    let numbers_px = if place.first && !phases.is_empty() {
        30
    } else {
        0
    };
    let y_range = finite_range(
        panel
            .series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|(x, _)| x.is_finite())
            .map(|p| p.1),
    );
    let (y0, y1) = padded(y_range.unwrap_or((-1.0, 1.0)), 0.06);
    let mut chart = ChartBuilder::on(cell)
        .margin_left(12)
        .margin_right(30)
        .margin_top(HEADER_PX + numbers_px)
        .margin_bottom(if place.last { 8 } else { 14 })
        .x_label_area_size(if place.last { 62 } else { 34 })
        .y_label_area_size(96)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    mesh(
        &mut chart,
        if place.last { "time (s)" } else { "" },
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
    )
}
