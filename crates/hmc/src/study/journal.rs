//! The journal of a running study: every finished trial is appended to
//! `DIR/trials.partial.csv` and flushed at once, so a study killed at any moment
//! loses no finished trial and `--resume` runs only the others. The study
//! (number of trials, seeds, hidden units and the whole configuration) is kept
//! beside it (`DIR/study.toml`); a resume of another study is refused, naming
//! the argument or the configuration key that differs.

use crate::output::rows::TrialRow;
use anyhow::{bail, Context};
use hmc_experiments::TrialOutcome;
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// What makes a study: a resume must ask for the same one.
#[derive(Debug, Clone, PartialEq)]
pub struct Study {
    /// Number of trials (`--trials`); the seeds are `0..trials`.
    pub trials: u64,
    /// Hidden units per net (`--hidden`, else the configuration's).
    pub hidden_units: usize,
    /// The whole configuration, as TOML.
    pub config_toml: String,
}

impl Study {
    /// The study as the TOML of `study.toml`.
    fn to_toml(&self) -> anyhow::Result<String> {
        let config: toml::Table = self
            .config_toml
            .parse()
            .context("the configuration does not parse as TOML")?;
        let mut study = toml::Table::new();
        study.insert(
            "trials".into(),
            toml::Value::Integer(i64::try_from(self.trials)?),
        );
        study.insert("seeds".into(), format!("0..{}", self.trials).into());
        study.insert(
            "hidden_units".into(),
            toml::Value::Integer(i64::try_from(self.hidden_units)?),
        );
        let mut table = toml::Table::new();
        table.insert("study".into(), study.into());
        table.insert("config".into(), config.into());
        Ok(toml::to_string(&table)?)
    }
}

/// Refuses to resume `old` (the text of `study.toml`) as `new`, naming what differs.
fn check_same_study(study_file: &Path, old: &str, new: &str) -> anyhow::Result<()> {
    let parse = |text: &str| -> anyhow::Result<toml::Value> {
        Ok(toml::Value::Table(text.parse::<toml::Table>()?))
    };
    let old =
        parse(old).with_context(|| format!("--resume: {} does not parse", study_file.display()))?;
    if old.get("study").is_none() {
        bail!(
            "--resume: {} holds no [study] table (written by an older hmc): run the study anew",
            study_file.display()
        );
    }
    let Some((key, was, asked)) = hmc_config::first_difference(&old, &parse(new)?) else {
        return Ok(());
    };
    let argument = match key.as_str() {
        "study.trials" | "study.seeds" => "--trials".to_string(),
        "study.hidden_units" | "config.agent.hidden_units" => "--hidden".to_string(),
        other => format!(
            "the configuration key `{}` (--config / --set)",
            other.strip_prefix("config.").unwrap_or(other)
        ),
    };
    bail!(
        "--resume: {argument} differs from the study in {}: it was {was}, now {asked}; \
         give the same arguments, or another --out",
        study_file.display()
    )
}

/// An open journal.
pub struct TrialJournal {
    writer: Mutex<csv::Writer<File>>,
    path: PathBuf,
}

impl TrialJournal {
    /// Opens the journal of `study` in `dir`: a new one, or (with `resume`)
    /// the one a killed run of the same study left, returning the trials it
    /// already holds (by seed).
    pub fn open(
        dir: &Path,
        study: &Study,
        resume: bool,
    ) -> anyhow::Result<(Self, BTreeMap<u64, TrialOutcome>)> {
        let study_toml = study.to_toml()?;
        let study_toml = study_toml.as_str();
        let study_file = dir.join("study.toml");
        let study = &study_file;
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let path = dir.join("trials.partial.csv");
        let mut done = BTreeMap::new();
        if resume {
            let before = std::fs::read_to_string(study).with_context(|| {
                format!(
                    "--resume: no study to resume in {} ({} is missing)",
                    dir.display(),
                    study.display()
                )
            })?;
            check_same_study(study, &before, study_toml)?;
            // A killed study left its journal; a finished one, its trials.csv.
            let finished = dir.join("trials.csv");
            let source = if path.exists() {
                Some(&path)
            } else {
                Some(&finished).filter(|p| p.exists())
            };
            if let Some(source) = source {
                let mut reader = csv::Reader::from_path(source)
                    .with_context(|| format!("cannot read {}", source.display()))?;
                let mut unreadable = 0;
                for row in reader.deserialize::<TrialRow>() {
                    match row.ok().and_then(|r| r.outcome()) {
                        Some(outcome) => {
                            done.insert(outcome.seed, outcome);
                        }
                        None => unreadable += 1,
                    }
                }
                if unreadable > 0 {
                    tracing::warn!(
                        unreadable,
                        "rows of {} cut short by the kill: run again",
                        source.display()
                    );
                }
            }
        } else {
            crate::output::files::write_atomically(study, |out| {
                Ok(out.write_all(study_toml.as_bytes())?)
            })?;
        }
        // Rewrite the journal with the rows kept, then append.
        let file = OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(true)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        let mut writer = csv::Writer::from_writer(file);
        for outcome in done.values() {
            writer.serialize(TrialRow::from(outcome))?;
        }
        writer.flush()?;
        Ok((
            Self {
                writer: Mutex::new(writer),
                path,
            },
            done,
        ))
    }

    /// Appends one finished trial and flushes it to the file.
    pub fn record(&self, outcome: &TrialOutcome) -> anyhow::Result<()> {
        let mut writer = self.writer.lock().expect("journal lock");
        writer.serialize(TrialRow::from(outcome))?;
        writer.flush()?;
        Ok(())
    }

    /// The study is complete (its results written): the journal goes.
    pub fn finish(self) -> anyhow::Result<()> {
        drop(self.writer);
        std::fs::remove_file(&self.path)
            .with_context(|| format!("cannot remove {}", self.path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn study(trials: u64, hidden_units: usize, mass: f64) -> String {
        let mut config = hmc_config::Config::paper();
        config.agent.hidden_units = hidden_units;
        config.plant.object.mass_kg = mass;
        Study {
            trials,
            hidden_units,
            config_toml: config.to_toml(),
        }
        .to_toml()
        .unwrap()
    }

    fn refusal(old: &str, new: &str) -> String {
        format!(
            "{:#}",
            check_same_study(Path::new("study.toml"), old, new).unwrap_err()
        )
    }

    #[test]
    fn a_resume_of_another_study_names_what_differs() {
        let base = study(3000, 10, 1.0);
        check_same_study(Path::new("study.toml"), &base, &study(3000, 10, 1.0)).unwrap();
        let trials = refusal(&base, &study(100, 10, 1.0));
        assert!(
            trials.contains("--trials") && trials.contains("3000") && trials.contains("100"),
            "{trials}"
        );
        let hidden = refusal(&base, &study(3000, 6, 1.0));
        assert!(hidden.contains("--hidden"), "{hidden}");
        let config = refusal(&base, &study(3000, 10, 0.5));
        assert!(
            config.contains("plant.object.mass_kg") && config.contains("0.5"),
            "{config}"
        );
        let old = refusal("trial = 1\n", &base);
        assert!(old.contains("no [study] table"), "{old}");
    }
}
