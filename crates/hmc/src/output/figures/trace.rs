//! The figures of one recorded trace: forces, corrections and phases, read back
//! from its CSV.

use super::*;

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
