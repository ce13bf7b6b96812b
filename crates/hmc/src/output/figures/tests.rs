use super::heatmap::viridis;
use super::*;

/// A fresh scratch directory, removed at the end of the test unless
/// `HMC_KEEP_FIGURES` is set (to look at the figures).
fn temp_dir(name: &str) -> tempfile::TempDir {
    let mut dir = tempfile::Builder::new()
        .prefix(&format!("hmc-figures-{name}-"))
        .tempdir()
        .unwrap();
    dir.disable_cleanup(std::env::var_os("HMC_KEEP_FIGURES").is_some());
    dir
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
                hold: false,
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
    let written = trace_figures(&trace, &paper, dir.path()).unwrap();
    assert_eq!(
        written,
        vec![dir.path().join("fig5.png"), dir.path().join("fig6.png")]
    );
    for path in &written {
        check_png(path, SIZE);
    }
}

#[test]
fn trace_reads_back_from_csv() {
    let dir = temp_dir("csv");
    let path = dir.path().join("trace.csv");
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
    let path = dir.path().join("three.png");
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
    let empty = dir.path().join("empty.png");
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
    assert!(time_series_panels(&dir.path().join("none.png"), "none", &[], &[]).is_err());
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
    let path = dir.path().join("fig4.png");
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
    let empty = dir.path().join("empty.png");
    histogram(&empty, "Empty", "x", &[], 10, Some(1.0)).unwrap();
    check_png(&empty, SIZE);
    let single = dir.path().join("single.png");
    histogram(&single, "One value", "x", &[3.0, 3.0], 10, None).unwrap();
    check_png(&single, SIZE);
    assert!(histogram(&dir.path().join("x.png"), "no bins", "x", &[1.0], 0, None).is_err());
}

#[test]
fn band_chart_of_a_sweep() {
    let dir = temp_dir("band");
    let path = dir.path().join("sweep.png");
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
    let empty = dir.path().join("empty.png");
    band_chart(&empty, "Empty", "x", "y", "mean", &[], None).unwrap();
    check_png(&empty, SIZE);
    let gappy = dir.path().join("gappy.png");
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
    let path = dir.path().join("grid.png");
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
    let grid = Grid {
        x_label: "object stiffness k (× paper)",
        y_label: "object mass M",
        x_ticks: &x_ticks,
        y_ticks: &y_ticks,
        values: &values,
        unit: "N",
    };
    heatmap(&path, "RMS interaction force after learning", &grid).unwrap();
    check_png(&path, SIZE);
    let empty = dir.path().join("empty.png");
    let none = Grid {
        x_ticks: &[],
        y_ticks: &[],
        values: &[],
        ..grid
    };
    heatmap(&empty, "Empty", &none).unwrap();
    check_png(&empty, SIZE);
    let bad = Grid {
        values: &[],
        ..grid
    };
    assert!(heatmap(&dir.path().join("bad.png"), "bad", &bad).is_err());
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
