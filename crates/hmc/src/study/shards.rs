//! Monte Carlo studies in slices, for clusters that are not Zenoh (a Slurm or
//! Kubernetes array job): `hmc experiment monte-carlo --shard K/N` runs the K-th of
//! N contiguous slices of the seeds and leaves in its directory its rows
//! (`trials.csv`), the baseline trial (`baseline.csv`), the study's configuration
//! (`study.toml`) and which slice it is (`shard.json`). `hmc experiment merge
//! DIR...` checks that the slices are of one study and cover it exactly once, and
//! joins them into the files of a single run, byte for byte.

use crate::output::rows::TrialRow;
use anyhow::{bail, Context};
use hmc_experiments::{StudySummary, TrialOutcome, TrialSummary};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// Which slice a shard directory holds.
const SHARD_FILE: &str = "shard.json";
/// The baseline trial the study is judged by, as one `trials.csv` row (CSV keeps
/// every float exactly).
const BASELINE_FILE: &str = "baseline.csv";
/// The rows of a study or a slice.
const TRIALS_FILE: &str = "trials.csv";
/// The study's configuration, written by the journal.
const STUDY_FILE: &str = "study.toml";

/// The K-th of N slices of a study's seeds (`1 <= K <= N`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// K, from 1.
    pub index: u64,
    /// N.
    pub count: u64,
}

impl FromStr for Shard {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let expected = || format!("{text:?}: expected K/N with 1 <= K <= N, e.g. 3/8");
        let (k, n) = text.split_once('/').ok_or_else(expected)?;
        let index: u64 = k.trim().parse().map_err(|_| expected())?;
        let count: u64 = n.trim().parse().map_err(|_| expected())?;
        if index == 0 || index > count {
            return Err(expected());
        }
        Ok(Self { index, count })
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// This slice of the seeds `0..trials`: contiguous, in order, slices' sizes
    /// differing by one at most, all of them together covering every seed once.
    pub fn seeds(self, trials: u64) -> Range<u64> {
        let at = |k: u64| (u128::from(k) * u128::from(trials) / u128::from(self.count)) as u64;
        at(self.index - 1)..at(self.index)
    }
}

/// What `shard.json` says of a slice.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SliceInfo {
    /// K of K/N.
    pub shard: u64,
    /// N of K/N.
    pub of: u64,
    /// Trials of the whole study (seeds `0..trials`).
    pub trials: u64,
    /// The slice's seeds, `[first, end)`.
    pub seeds: [u64; 2],
    /// Hidden units per net.
    pub hidden_units: usize,
}

impl SliceInfo {
    /// The slice `shard` of a study of `trials` trials with `hidden_units`.
    pub fn new(shard: Shard, trials: u64, hidden_units: usize) -> Self {
        let seeds = shard.seeds(trials);
        Self {
            shard: shard.index,
            of: shard.count,
            trials,
            seeds: [seeds.start, seeds.end],
            hidden_units,
        }
    }

    fn name(&self) -> String {
        format!("shard {}/{}", self.shard, self.of)
    }
}

/// Marks `dir` as holding the slice `info` before its trials run. With `resume`,
/// a directory that holds another slice (or another study size) is refused.
pub fn begin(dir: &Path, info: &SliceInfo, resume: bool) -> anyhow::Result<()> {
    let path = dir.join(SHARD_FILE);
    if resume && path.exists() {
        let before = read_info(&path)?;
        if &before != info {
            bail!(
                "--resume: {} holds {} of {} trials, not {} of {}; give the same \
                 --shard and --trials, or another --out",
                dir.display(),
                before.name(),
                before.trials,
                info.name(),
                info.trials
            );
        }
    }
    crate::output::files::write_json(&path, info)
}

/// Writes the finished slice: its rows and the baseline trial (`shard.json`
/// was written by [`begin`]).
pub fn finish(
    dir: &Path,
    outcomes: &[TrialOutcome],
    baseline: &TrialSummary,
) -> anyhow::Result<()> {
    let rows: Vec<TrialRow> = outcomes.iter().map(TrialRow::from).collect();
    crate::output::files::write_csv(&dir.join(TRIALS_FILE), &rows)?;
    let baseline = TrialOutcome {
        seed: baseline.seed,
        result: Ok(baseline.clone()),
    };
    crate::output::files::write_csv(&dir.join(BASELINE_FILE), &[TrialRow::from(&baseline)])
}

/// A study joined from its slices.
#[derive(Debug)]
pub struct Merged {
    /// The study's configuration, as each slice's `study.toml` holds it.
    pub study_toml: String,
    /// Every trial, by seed.
    pub outcomes: Vec<TrialOutcome>,
    /// The study's summary, as a single run computes it.
    pub summary: StudySummary,
}

/// One slice directory, read.
struct Slice {
    dir: PathBuf,
    info: SliceInfo,
    study_toml: String,
    baseline: TrialSummary,
    outcomes: Vec<TrialOutcome>,
}

fn read_info(path: &Path) -> anyhow::Result<SliceInfo> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| {
        format!(
            "{}: expected {{shard, of, trials, seeds, hidden_units}} as written by --shard",
            path.display()
        )
    })
}

/// The outcomes of a `trials.csv`-style file, in file order.
fn read_rows(path: &Path) -> anyhow::Result<Vec<TrialOutcome>> {
    let mut reader =
        csv::Reader::from_path(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut outcomes = Vec::new();
    for (line, row) in reader.deserialize::<TrialRow>().enumerate() {
        let row = row.with_context(|| format!("{} row {}", path.display(), line + 1))?;
        let outcome = row.outcome().with_context(|| {
            format!(
                "{} row {} (seed {}): a figure is missing",
                path.display(),
                line + 1,
                row.seed
            )
        })?;
        outcomes.push(outcome);
    }
    Ok(outcomes)
}

fn read_slice(dir: &Path) -> anyhow::Result<Slice> {
    let info = read_info(&dir.join(SHARD_FILE)).with_context(|| {
        format!(
            "{} is not the directory of a finished `monte-carlo --shard K/N`",
            dir.display()
        )
    })?;
    let study = dir.join(STUDY_FILE);
    let study_toml = std::fs::read_to_string(&study)
        .with_context(|| format!("cannot read {}", study.display()))?;
    let baseline_path = dir.join(BASELINE_FILE);
    let baseline = match read_rows(&baseline_path)?.pop() {
        Some(TrialOutcome { result: Ok(s), .. }) => s,
        _ => bail!(
            "{}: expected the baseline trial (the slice did not finish)",
            baseline_path.display()
        ),
    };
    let outcomes = read_rows(&dir.join(TRIALS_FILE))?;
    let seeds: Vec<u64> = outcomes.iter().map(|o| o.seed).collect();
    let [first, end] = info.seeds;
    if !seeds.iter().copied().eq(first..end) {
        bail!(
            "{}: expected the seeds {first}..{end} of {} in order, found {} rows{}",
            dir.join(TRIALS_FILE).display(),
            info.name(),
            seeds.len(),
            match (seeds.first(), seeds.last()) {
                (Some(a), Some(b)) => format!(" (seeds {a} to {b})"),
                _ => String::new(),
            }
        );
    }
    Ok(Slice {
        dir: dir.to_path_buf(),
        info,
        study_toml,
        baseline,
        outcomes,
    })
}

/// Checks that `other` is a slice of the same study as `first`.
fn same_study(first: &Slice, other: &Slice) -> anyhow::Result<()> {
    let (a, b) = (&first.info, &other.info);
    let what = if (a.of, a.trials, a.hidden_units) != (b.of, b.trials, b.hidden_units) {
        Some(format!(
            "{} of {} trials ({} hidden units) beside {} of {} trials ({} hidden units)",
            b.name(),
            b.trials,
            b.hidden_units,
            a.name(),
            a.trials,
            a.hidden_units
        ))
    } else if first.study_toml != other.study_toml {
        Some(format!("another configuration ({STUDY_FILE})"))
    } else if first.baseline != other.baseline {
        Some(format!("another baseline trial ({BASELINE_FILE})"))
    } else {
        None
    };
    match what {
        Some(what) => bail!(
            "{} and {} are not slices of one study: {what}",
            first.dir.display(),
            other.dir.display()
        ),
        None => Ok(()),
    }
}

/// Reads the slice directories `dirs` (any order) and joins them into one study.
pub fn merge(dirs: &[PathBuf]) -> anyhow::Result<Merged> {
    let mut slices = dirs
        .iter()
        .map(|d| read_slice(d))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let Some(first) = slices.first() else {
        bail!("merge: no slice directory given");
    };
    for other in &slices[1..] {
        same_study(first, other)?;
    }
    slices.sort_by_key(|s| s.info.shard);
    for pair in slices.windows(2) {
        if pair[0].info.shard == pair[1].info.shard {
            bail!(
                "{} is given twice: {} and {}",
                pair[0].info.name(),
                pair[0].dir.display(),
                pair[1].dir.display()
            );
        }
    }
    let of = slices[0].info.of;
    if let Some(missing) = (1..=of).find(|k| !slices.iter().any(|s| s.info.shard == *k)) {
        bail!("shard {missing}/{of} is missing: give the directories of all {of} slices");
    }
    let first = &slices[0];
    let study_toml = first.study_toml.clone();
    let baseline = first.baseline.clone();
    let hidden_units = first.info.hidden_units;
    let outcomes: Vec<TrialOutcome> = slices.into_iter().flat_map(|s| s.outcomes).collect();
    let summary = StudySummary::new(hidden_units, &outcomes, &baseline);
    Ok(Merged {
        study_toml,
        outcomes,
        summary,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slices_cover_every_seed_once_in_order() {
        for trials in [0, 1, 7, 500] {
            for count in 1..=9 {
                let seeds: Vec<u64> = (1..=count)
                    .flat_map(|index| Shard { index, count }.seeds(trials))
                    .collect();
                assert_eq!(seeds, (0..trials).collect::<Vec<_>>(), "{trials} / {count}");
                let sizes: Vec<u64> = (1..=count)
                    .map(|index| Shard { index, count }.seeds(trials).count() as u64)
                    .collect();
                let (min, max) = (sizes.iter().min(), sizes.iter().max());
                assert!(max.unwrap() - min.unwrap() <= 1, "{sizes:?}");
            }
        }
    }

    #[test]
    fn shard_parses_k_of_n_and_refuses_the_rest() {
        assert_eq!("3/8".parse(), Ok(Shard { index: 3, count: 8 }));
        assert_eq!("1/1".parse::<Shard>().unwrap().to_string(), "1/1");
        for bad in ["0/4", "5/4", "2", "a/4", "2/", "-1/4", "1/0"] {
            let error = bad.parse::<Shard>().unwrap_err();
            assert!(error.contains("expected K/N"), "{bad}: {error}");
        }
    }
}
