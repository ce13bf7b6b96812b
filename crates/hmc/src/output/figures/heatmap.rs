//! A heat map of a grid (the robustness study).

use super::*;

/// The colour of `t` in 0..=1 on the viridis scale (dark purple to yellow).
pub(super) fn viridis(t: f64) -> RGBColor {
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

/// The cells of a heat map: `values[i][j]` is the cell in row `y_ticks[i]` (row 0
/// at the bottom) and column `x_ticks[j]`; the colour bar is labelled `unit`.
#[derive(Debug, Clone, Copy)]
pub struct Grid<'a> {
    /// The x axis's description.
    pub x_label: &'a str,
    /// The y axis's description.
    pub y_label: &'a str,
    /// The columns' labels.
    pub x_ticks: &'a [String],
    /// The rows' labels, bottom first.
    pub y_ticks: &'a [String],
    /// One row of values per y tick, one value per x tick.
    pub values: &'a [Vec<f64>],
    /// The colour bar's label.
    pub unit: &'a str,
}

impl Grid<'_> {
    /// Refuses values whose shape does not match the ticks.
    fn check(&self) -> anyhow::Result<()> {
        ensure!(
            self.values.len() == self.y_ticks.len(),
            "the heat map has {} rows of values for {} y ticks",
            self.values.len(),
            self.y_ticks.len()
        );
        for (i, row) in self.values.iter().enumerate() {
            if row.len() != self.x_ticks.len() {
                bail!(
                    "row {i} of the heat map has {} values for {} x ticks",
                    row.len(),
                    self.x_ticks.len()
                );
            }
        }
        Ok(())
    }

    /// The colour scale's range: the finite values' (0 to 1 without any).
    fn range(&self) -> (f64, f64) {
        match finite_range(self.values.iter().flatten().copied()) {
            Some((lo, hi)) if hi > lo => (lo, hi),
            Some(r) => padded(r, 0.0),
            None => (0.0, 1.0),
        }
    }
}

/// A heat map of `grid` (e.g. robustness to parameter changes), coloured on the
/// viridis scale from the smallest to the largest finite value, with each value
/// printed in its cell and a colour bar on the right. Non-finite cells are grey
/// and show "–"; an empty grid gives an empty chart.
pub fn heatmap(path: &Path, title: &str, grid: &Grid) -> anyhow::Result<()> {
    grid.check()?;
    let (nx, ny) = (grid.x_ticks.len(), grid.y_ticks.len());
    let range = grid.range();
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
            .x_desc(grid.x_label)
            .y_desc(grid.y_label)
            .draw()?;
        draw_cells(root, &mut chart, grid, range)?;
        let (_, ys) = chart.plotting_area().get_pixel_range();
        colour_bar(root, &bar_area, ys, range, grid.unit)
    })
}

/// The tick labels at the cell centres and the cells with their values.
fn draw_cells(
    root: &Area<'_>,
    chart: &mut Chart<'_, '_>,
    grid: &Grid,
    (lo, hi): (f64, f64),
) -> anyhow::Result<()> {
    let scale = |v: f64| (v - lo) / (hi - lo);
    let (nx, ny) = (grid.x_ticks.len(), grid.y_ticks.len());
    let (xs, ys) = chart.plotting_area().get_pixel_range();
    for (j, tick) in grid.x_ticks.iter().enumerate() {
        let (px, _) = chart.backend_coord(&(j as f64 + 0.5, 0.0));
        root.draw_text(
            tick,
            &anchored(font(TICK_PX), HPos::Center, VPos::Top),
            (px, ys.end + 10),
        )?;
    }
    for (i, tick) in grid.y_ticks.iter().enumerate() {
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
    for (i, row) in grid.values.iter().enumerate() {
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
    Ok(())
}

/// The colour bar in `bar_area`, aligned with the grid's pixel rows `ys`.
fn colour_bar(
    root: &Area<'_>,
    bar_area: &Area<'_>,
    ys: std::ops::Range<i32>,
    (lo, hi): (f64, f64),
    unit: &str,
) -> anyhow::Result<()> {
    let (_, bar_h) = bar_area.dim_in_pixel();
    let top_px = ys.start - bar_area.get_base_pixel().1;
    let mut bar = ChartBuilder::on(bar_area)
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
}
