//! The `hmc` command line, run as a user runs it: the real binary, its files and
//! its exit codes.

use crate::common;

use common::{run_with_limit, scratch, simulate, AGENT, HMC, PLANT};
use std::process::{Command, Output};
use std::time::Duration;

fn hmc(args: &[&str]) -> Output {
    run_with_limit(Command::new(HMC).args(args), Duration::from_secs(300))
}

fn stdout(output: &Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// The subcommands a `--help` page lists under `Commands:` (clap's own `help`
/// left out).
fn subcommands(help: &str) -> Vec<String> {
    help.lines()
        .skip_while(|line| *line != "Commands:")
        .skip(1)
        .take_while(|line| !line.trim().is_empty())
        .filter_map(|line| line.split_whitespace().next())
        .filter(|name| *name != "help")
        .map(str::to_string)
        .collect()
}

/// Every command of clap's tree, as `hmc --help` and its subcommands' pages
/// list them, has a help page of its own; the walk finds the whole tree.
#[test]
fn every_subcommand_has_help() {
    let mut pending = vec![Vec::<String>::new()];
    let mut seen = Vec::new();
    while let Some(path) = pending.pop() {
        let args: Vec<&str> = path.iter().map(String::as_str).chain(["--help"]).collect();
        let out = hmc(&args);
        assert!(out.status.success(), "{args:?}: {}", stderr(&out));
        let help = stdout(&out);
        assert!(help.contains("Usage: hmc"), "{args:?}: {help}");
        for name in subcommands(&help) {
            pending.push([path.clone(), vec![name]].concat());
        }
        seen.push(path.join(" "));
    }
    for command in [
        "simulate",
        "experiment monte-carlo",
        "experiment merge",
        "launch",
        "supervise",
        "view",
        "schemas",
        "bench-net",
        "replay",
    ] {
        assert!(
            seen.iter().any(|c| c == command),
            "{command} not walked: {seen:?}"
        );
    }
}

/// `hmc-plant --help` and `hmc-agent --help` each say first what the process is.
#[test]
fn the_processes_have_their_own_headlines() {
    let headline = |program: &str| {
        let out = run_with_limit(Command::new(program).arg("--help"), Duration::from_secs(30));
        assert!(out.status.success(), "{program}: {}", stderr(&out));
        stdout(&out).lines().next().unwrap_or_default().to_string()
    };
    let (hmc, plant, agent) = (headline(HMC), headline(PLANT), headline(AGENT));
    assert!(plant.contains("plant"), "{plant}");
    assert!(agent.contains("agent"), "{agent}");
    assert!(
        plant != agent && plant != hmc && agent != hmc,
        "{hmc}\n{plant}\n{agent}"
    );
}

#[test]
fn only_the_processes_that_publish_take_a_wire() {
    for tool in ["echo", "topics", "view"] {
        let out = hmc(&[tool, "--wire", "json"]);
        assert_eq!(out.status.code(), Some(2), "{tool} took --wire");
        assert!(stderr(&out).contains("--wire"), "{tool}: {}", stderr(&out));
        assert!(
            !stdout(&hmc(&[tool, "--help"])).contains("--wire"),
            "{tool}"
        );
    }
    for process in ["supervise", "launch", "bench-net", "replay"] {
        let help = stdout(&hmc(&[process, "--help"]));
        assert!(help.contains("--wire"), "{process}: {help}");
    }
}

#[test]
fn simulate_json_reports_every_figure() {
    let value = simulate(&["--learning", "off", "--duration", "20"]);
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
    let scratch_dir = scratch("cli", "trace");
    let dir = scratch_dir.path();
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

    // A flag's impossible value names the flag (the configuration key's, the key).
    let out = hmc(&["simulate", "--duration=-5"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("--duration"), "{}", stderr(&out));
    let out = hmc(&["simulate", "--set", "trial.duration_s=-5"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("trial.duration_s"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn monte_carlo_writes_trials_and_summary() {
    let scratch_dir = scratch("cli", "mc");
    let dir = scratch_dir.path();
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
}

/// A trained controller saved as checkpoints, loaded again and frozen, acts as
/// it learned; a damaged or mismatched checkpoint is refused with its path.
#[test]
fn checkpoints_save_load_and_refuse_bad_files() {
    let scratch_dir = scratch("cli", "checkpoints");
    let dir = scratch_dir.path();
    let weights = dir.join("weights");
    let w = weights.to_str().unwrap();
    simulate(&["--learning", "on", "--duration", "30", "--save-weights", w]);
    for id in [1, 2] {
        assert!(weights.join(format!("agent-{id}.hmcw")).exists());
    }
    let trained = simulate(&[
        "--learning",
        "frozen",
        "--duration",
        "20",
        "--load-weights",
        w,
    ]);
    let untrained = simulate(&["--learning", "frozen", "--duration", "20"]);
    let rms = |summary: &serde_json::Value| summary["rms_interaction_n"].as_f64().unwrap();
    assert!(
        rms(&trained) < 0.5 * rms(&untrained),
        "{} vs {}",
        rms(&trained),
        rms(&untrained)
    );

    let other_size = hmc(&[
        "simulate",
        "--load-weights",
        w,
        "--set",
        "agent.hidden_units=4",
    ]);
    assert!(!other_size.status.success());
    assert!(
        stderr(&other_size).contains("hidden units"),
        "{}",
        stderr(&other_size)
    );

    let file = weights.join("agent-2.hmcw");
    let mut bytes = std::fs::read(&file).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0xff;
    std::fs::write(&file, &bytes).unwrap();
    let corrupt = hmc(&["simulate", "--load-weights", w]);
    assert!(!corrupt.status.success());
    let message = stderr(&corrupt);
    assert!(
        message.contains("agent-2.hmcw") && message.contains("corrupt"),
        "{message}"
    );

    std::fs::write(&file, &bytes[..10]).unwrap();
    let truncated = hmc(&["simulate", "--load-weights", w]);
    assert!(
        stderr(&truncated).contains("truncated"),
        "{}",
        stderr(&truncated)
    );
}

#[test]
fn robustness_writes_grid_changes_and_report() {
    let scratch_dir = scratch("cli", "robustness");
    let dir = scratch_dir.path();
    let out = hmc(&[
        "experiment",
        "robustness",
        "--trials=2",
        "--mass=1,2",
        "--stiffness=1",
        "--damping=1",
        "--change-factors=2",
        "--change-at=10",
        "--set=trial.duration_s=20",
        &format!("--out={}", dir.display()),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("stable"), "{}", stdout(&out));
    let grid = std::fs::read_to_string(dir.join("grid.csv")).unwrap();
    assert_eq!(grid.lines().count(), 1 + 2, "{grid}");
    assert!(grid.starts_with("mass_factor,stiffness_factor,damping_factor,"));
    let changes = std::fs::read_to_string(dir.join("changes.csv")).unwrap();
    assert_eq!(changes.lines().count(), 1 + 4, "control + 3 parameters");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("robustness.json")).unwrap())
            .unwrap();
    assert_eq!(report["grid"].as_array().unwrap().len(), 2);
    assert_eq!(report["changes"][1]["parameter"], "mass");
    assert_eq!(
        report["changes"][0]["rms_by_second_n"]
            .as_array()
            .unwrap()
            .len(),
        20
    );

    // An impossible plan or configuration stops with the field or key named.
    let out = hmc(&[
        "experiment",
        "robustness",
        "--mass=0",
        "--out",
        "/nonexistent",
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("mass_factors"), "{}", stderr(&out));
    let out = hmc(&[
        "experiment",
        "robustness",
        "--change-at=115",
        "--out",
        "/nonexistent",
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("change_at_s"), "{}", stderr(&out));
}

/// `hmc report` (with small study sizes) writes the page with the paper's numbers
/// beside ours and every figure it links.
#[test]
fn report_writes_the_page_and_its_figures() {
    let scratch_dir = scratch("cli", "report");
    let dir = scratch_dir.path();
    let out = hmc(&[
        "report",
        "--trials=6",
        "--sweep-trials=2",
        "--typical-trials=2",
        "--robustness-trials=1",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let page = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for needle in [
        "| baseline RMS F1 / F2",
        "8.708 / 8.695 N",
        "Fig. 4",
        "generalization",
        "while the path stands still",
        "robustness",
        "## Where and why",
    ] {
        assert!(page.contains(needle), "no {needle:?} in the report");
    }
    for line in page.lines().filter(|l| l.starts_with("![")) {
        let file = line.rsplit('(').next().unwrap().trim_end_matches(')');
        let bytes = std::fs::read(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{file} is not a PNG");
    }
}

/// A study too large for the machine is refused up front, naming --trials,
/// before any file of it is written (no abort on a failed allocation).
#[test]
fn a_study_beyond_the_machine_is_refused_before_anything_is_written() {
    let dir = scratch("cli", "huge-study");
    for trials in ["100000000000", "18446744073709551615"] {
        let out = dir.path().join(trials);
        let output = hmc(&[
            "experiment",
            "monte-carlo",
            "--trials",
            trials,
            &format!("--out={}", out.display()),
        ]);
        let says = stderr(&output);
        assert_eq!(output.status.code(), Some(1), "{trials}: {says}");
        assert!(says.contains(&format!("--trials {trials}")), "{says}");
        assert!(!out.exists(), "{trials}: {} was created", out.display());
    }
}

/// Every numeric flag that a value cannot fit names itself in the error.
#[test]
fn every_numeric_flag_names_itself_in_its_error() {
    let cases: [(&[&str], &str); 8] = [
        (&["simulate", "--duration=-5"], "--duration"),
        (&["simulate", "--duration", "nan"], "--duration"),
        (&["simulate", "--seed=-1"], "--seed"),
        (&["experiment", "monte-carlo", "--trials", "0"], "--trials"),
        (
            &["experiment", "monte-carlo", "--hidden", "100000000000"],
            "--hidden",
        ),
        (
            &["experiment", "sweep", "--trials", "18446744073709551616"],
            "--trials",
        ),
        (&["supervise", "--wait-timeout=-1"], "--wait-timeout"),
        (
            &["supervise", "--tick-timeout-ms", "0"],
            "--tick-timeout-ms",
        ),
    ];
    for (args, flag) in cases {
        let output = hmc(args);
        let says = stderr(&output);
        assert!(!output.status.success(), "{args:?} was accepted");
        assert!(says.contains(flag), "{args:?}: {says}");
        assert!(!says.contains("panicked"), "{args:?}: {says}");
    }
}
