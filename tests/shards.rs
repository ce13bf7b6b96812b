//! `hmc experiment monte-carlo --shard K/N` and `hmc experiment merge`: the slices
//! of a study, run as separate commands (as an array job runs them), join into the
//! files of a single run, byte for byte; slices that do not make one study are refused.

use crate::common;

use common::{assert_same_files, run_with_limit, scratch, HMC};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

/// A short study: 7 trials of 20 s (three slices of 2, 2 and 3 seeds).
const STUDY: [&str; 4] = ["--trials=7", "--hidden=6", "--set", "trial.duration_s=20"];

fn hmc(args: &[&str], out: &Path) -> Output {
    run_with_limit(
        Command::new(HMC)
            .args(args)
            .arg(format!("--out={}", out.display())),
        Duration::from_secs(120),
    )
}

fn succeeds(output: Output) -> String {
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn fails(output: Output) -> String {
    assert!(!output.status.success(), "expected a failure");
    String::from_utf8_lossy(&output.stderr).into_owned()
}

fn monte_carlo(extra: &[&str], out: &Path) -> Output {
    let mut args = vec!["experiment", "monte-carlo"];
    args.extend(STUDY);
    args.extend(extra);
    hmc(&args, out)
}

fn merge(slices: &[&Path], out: &Path) -> Output {
    let mut args = vec!["experiment".to_string(), "merge".to_string()];
    args.extend(slices.iter().map(|d| d.display().to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    hmc(&args, out)
}

#[test]
fn merged_slices_equal_a_single_run_byte_for_byte() {
    let root_dir = scratch("shards", "equal");
    let root = root_dir.path();
    let single = root.join("single");
    succeeds(monte_carlo(&[], &single));
    let slices: Vec<PathBuf> = (1..=3).map(|k| root.join(format!("slice-{k}"))).collect();
    // In reverse order, as an array job may finish them.
    for (k, dir) in slices.iter().enumerate().rev() {
        let stdout = succeeds(monte_carlo(&[&format!("--shard={}/3", k + 1)], dir));
        assert!(stdout.contains(&format!("shard {}/3", k + 1)), "{stdout}");
        assert!(!dir.join("summary.json").exists());
    }
    let rows = |dir: &Path| {
        std::fs::read_to_string(dir.join("trials.csv"))
            .unwrap()
            .lines()
            .count()
            - 1
    };
    assert_eq!(
        slices.iter().map(|d| rows(d)).collect::<Vec<_>>(),
        [2, 2, 3]
    );
    let merged = root.join("merged");
    let refs: Vec<&Path> = vec![&slices[2], &slices[0], &slices[1]];
    succeeds(merge(&refs, &merged));
    assert_same_files(
        &merged,
        &single,
        &["study.toml", "trials.csv", "summary.json", "fig4.png"],
        "in the merged slices from a single run",
    );
}

#[test]
fn slices_that_are_not_one_study_are_refused() {
    let root_dir = scratch("shards", "refused");
    let root = root_dir.path();
    let dir = |name: &str| root.join(name);
    succeeds(monte_carlo(&["--shard=1/2"], &dir("a1")));
    succeeds(monte_carlo(&["--shard=2/2"], &dir("a2")));
    // Another configuration: longer trials.
    succeeds(monte_carlo(
        &["--shard=2/2", "--set", "trial.duration_s=21"],
        &dir("b2"),
    ));
    let out = dir("merged");

    let error = fails(merge(&[&dir("a1")], &out));
    assert!(error.contains("shard 2/2 is missing"), "{error}");
    let error = fails(merge(&[&dir("a1"), &dir("a1"), &dir("a2")], &out));
    assert!(error.contains("shard 1/2 is given twice"), "{error}");
    let error = fails(merge(&[&dir("a1"), &dir("b2")], &out));
    assert!(error.contains("not slices of one study"), "{error}");
    let error = fails(merge(&[&dir("a1"), root], &out));
    assert!(error.contains("not the directory of a finished"), "{error}");
    assert!(!out.exists(), "a refused merge wrote files");

    // A slice cut short (a row lost) is refused, not merged.
    let trials = dir("a2").join("trials.csv");
    let text = std::fs::read_to_string(&trials).unwrap();
    let cut: Vec<&str> = text.lines().take(text.lines().count() - 1).collect();
    std::fs::write(&trials, cut.join("\n") + "\n").unwrap();
    let error = fails(merge(&[&dir("a1"), &dir("a2")], &out));
    assert!(error.contains("expected the seeds 3..7"), "{error}");

    // Resuming a slice's directory as another slice is refused; K/N is checked.
    let error = fails(monte_carlo(&["--shard=1/2", "--resume"], &dir("a2")));
    assert!(error.contains("holds shard 2/2"), "{error}");
    let error = fails(monte_carlo(&["--shard=3/2"], &dir("c")));
    assert!(error.contains("expected K/N"), "{error}");
}

/// A stand-in for Slurm's `sbatch`: runs the job script at once, each index of
/// `--array=1-N` in turn with `SLURM_ARRAY_TASK_ID` set and its output where
/// `--output` says (`%a` the index); a job with `--dependency=afterok:ID`
/// runs only if job ID succeeded. Prints the job's id, as `--parsable` does.
const SBATCH: &str = r#"#!/usr/bin/env bash
set -u
state="$(dirname "$0")/state"; mkdir -p "$state"
id=$(( $(ls "$state" | wc -l) + 1 ))
array="" output="" after=""
for arg in "$@"; do
    case "$arg" in
        --array=*) array="${arg#--array=}" ;;
        --output=*) output="${arg#--output=}" ;;
        --dependency=afterok:*) after="${arg#--dependency=afterok:}" ;;
    esac
    script="$arg"
done
status=0
if [[ -n "$after" && "$(cat "$state/$after")" != 0 ]]; then
    status=never
elif [[ -n "$array" ]]; then
    for k in $(seq "${array%-*}" "${array#*-}"); do
        SLURM_ARRAY_TASK_ID=$k bash "$script" > "${output//%a/$k}" 2>&1 || status=1
    done
else
    bash "$script" > "$output" 2>&1 || status=1
fi
echo "$status" > "$state/$id"
echo "$id;cluster"
"#;

/// launch/slurm/submit.sh, its jobs run by a stand-in `sbatch` in the order
/// Slurm keeps: the merge equals the single run byte for byte, and the last
/// line is the merge job's id; a failing task holds the merge back.
#[test]
fn the_slurm_recipe_merges_to_the_single_run() {
    let root_dir = scratch("shards", "slurm");
    let root = root_dir.path();
    let bin = root.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let sbatch = bin.join("sbatch");
    std::fs::write(&sbatch, SBATCH).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&sbatch, std::fs::Permissions::from_mode(0o755)).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch/slurm/submit.sh");
    let submit = |out: &Path, extra: &[&str]| {
        run_with_limit(
            Command::new("bash")
                .arg(&script)
                .args(["--trials", "7", "--tasks", "3", "--out"])
                .arg(out)
                .arg("--")
                .args(["--hidden=6", "--set", "trial.duration_s=20"])
                .args(extra)
                .env("HMC", HMC)
                .env(
                    "PATH",
                    format!("{}:{}", bin.display(), std::env::var("PATH").unwrap()),
                ),
            Duration::from_secs(300),
        )
    };
    let out = root.join("study");
    let said = succeeds(submit(&out, &[]));
    assert_eq!(
        said.lines().last(),
        Some("2"),
        "the merge job's id last:\n{said}"
    );
    let single = root.join("single");
    succeeds(monte_carlo(&[], &single));
    assert_same_files(
        &out.join("merged"),
        &single,
        &["study.toml", "trials.csv", "summary.json", "fig4.png"],
        "after the Slurm recipe",
    );
    for k in 1..=3 {
        assert!(
            out.join(format!("slices/{k}/shard.json")).exists(),
            "slice {k}"
        );
    }

    // A task that fails (an impossible setting) holds the merge back.
    let failed = root.join("failed");
    succeeds(submit(&failed, &["--set", "agent.hidden_units=0"]));
    assert!(
        !failed.join("merged").exists(),
        "merged after a failed task"
    );
    let log = std::fs::read_to_string(failed.join("slices/1.log")).unwrap();
    assert!(log.contains("agent.hidden_units"), "{log}");

    // Impossible arguments are refused before anything is submitted.
    let refused = run_with_limit(
        Command::new("bash")
            .arg(&script)
            .args(["--trials", "2", "--tasks", "3", "--out"])
            .arg(root.join("none"))
            .env("HMC", HMC),
        Duration::from_secs(30),
    );
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("more than --trials"));
}
