//! The journal of a running study: every finished trial is appended to
//! `DIR/trials.partial.csv` and flushed at once, so a study killed at any moment
//! loses no finished trial and `--resume` runs only the others. The study's
//! configuration is kept beside it (`DIR/study.toml`); a resume with another
//! configuration is refused.

use crate::rows::TrialRow;
use anyhow::{bail, Context};
use hmc_supervisor::TrialOutcome;
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// An open journal.
pub struct TrialJournal {
    writer: Mutex<csv::Writer<File>>,
    path: PathBuf,
}

impl TrialJournal {
    /// Opens the journal of the study in `dir` whose configuration is
    /// `study_toml`: a new one, or (with `resume`) the one a killed run left,
    /// returning the trials it already holds (by seed).
    pub fn open(
        dir: &Path,
        study_toml: &str,
        resume: bool,
    ) -> anyhow::Result<(Self, BTreeMap<u64, TrialOutcome>)> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let study = dir.join("study.toml");
        let path = dir.join("trials.partial.csv");
        let mut done = BTreeMap::new();
        if resume {
            let before = std::fs::read_to_string(&study).with_context(|| {
                format!(
                    "--resume: no study to resume in {} ({} is missing)",
                    dir.display(),
                    study.display()
                )
            })?;
            if before != study_toml {
                bail!(
                    "--resume: the study in {} was run with another configuration (see {}); \
                     give the same arguments, or another --out",
                    dir.display(),
                    study.display()
                );
            }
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
            crate::files::write_atomically(
                &study,
                |out| Ok(out.write_all(study_toml.as_bytes())?),
            )?;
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
