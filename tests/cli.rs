//! The `hmc` command line, run as a user runs it: the real binary, its files and
//! its exit codes.

use std::path::PathBuf;
use std::process::{Command, Output};

fn hmc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hmc"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("hmc runs")
}

fn stdout(output: &Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmc-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn every_subcommand_has_help() {
    for args in [
        vec!["--help"],
        vec!["simulate", "--help"],
        vec!["experiment", "--help"],
        vec!["experiment", "monte-carlo", "--help"],
        vec!["experiment", "sweep", "--help"],
        vec!["bench", "--help"],
    ] {
        let out = hmc(&args);
        assert!(out.status.success(), "{args:?}: {}", stderr(&out));
        assert!(stdout(&out).contains("Usage"), "{args:?}");
    }
}

#[test]
fn simulate_json_reports_every_figure() {
    let out = hmc(&[
        "simulate",
        "--learning",
        "off",
        "--duration",
        "20",
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let value: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    for key in [
        "rms_f1_n",
        "rms_f2_n",
        "rms_interaction_n",
        "peak_f1_n",
        "peak_f2_n",
        "rms_internal_n",
        "peak_internal_n",
        "max_position_error_mm",
        "window_s",
        "envelope_hits",
        "end_stop_steps",
    ] {
        assert!(value.get(key).is_some(), "missing {key} in {value}");
    }
    assert_eq!(value["window_s"], serde_json::json!([10.0, 20.0]));
    let rms = value["rms_interaction_n"].as_f64().unwrap();
    assert!((rms - 8.70).abs() < 0.1, "baseline RMS {rms}");
}

#[test]
fn simulate_human_summary_and_trace() {
    let dir = scratch("trace");
    let trace = dir.join("trace.csv");
    let out = hmc(&[
        "simulate",
        "--duration",
        "12",
        "--seed",
        "3",
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("RMS interaction force"),
        "{}",
        stdout(&out)
    );
    let text = std::fs::read_to_string(&trace).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    for column in [
        "t_s",
        "x_m_desired_m",
        "x_m_m",
        "f1_n",
        "f2_n",
        "internal_n",
        "dx1_mm",
        "mu2_mm",
        "sigma1_mm",
        "r2",
        "r_hat1",
    ] {
        assert!(
            header.split(',').any(|c| c == column),
            "no {column} in {header}"
        );
    }
    assert_eq!(lines.count(), 1200, "12 s at 100 Hz");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn bad_configuration_names_the_key_or_file() {
    let out = hmc(&["simulate", "--set", "plant.object.mass_kg=-1"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("plant.object.mass_kg"),
        "{}",
        stderr(&out)
    );

    let out = hmc(&["simulate", "--set", "plant.object.colour=3"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("colour"), "{}", stderr(&out));

    let out = hmc(&["simulate", "--config", "/nonexistent/paper.toml"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("/nonexistent/paper.toml"),
        "{}",
        stderr(&out)
    );

    let out = hmc(&["simulate", "--duration=-5"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("trial.duration_s"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn monte_carlo_writes_trials_and_summary() {
    let dir = scratch("mc");
    let out = hmc(&[
        "experiment",
        "monte-carlo",
        "--trials",
        "4",
        "--hidden",
        "6",
        "--set",
        "trial.duration_s=20",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let trials = std::fs::read_to_string(dir.join("trials.csv")).unwrap();
    let seeds: Vec<&str> = trials
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(seeds, ["0", "1", "2", "3"]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["trials"], 4);
    assert_eq!(summary["hidden_units"], 6);
    for key in ["mean", "median", "p10", "p90", "min", "max"] {
        assert!(
            summary["rms_interaction_n"][key].is_f64(),
            "{key}: {summary}"
        );
    }
    for key in [
        "baseline_rms_interaction_n",
        "worse_than_baseline",
        "hit_envelope",
        "hit_end_stops",
        "failed",
    ] {
        assert!(summary.get(key).is_some(), "{key}: {summary}");
    }
    std::fs::remove_dir_all(dir).ok();
}
