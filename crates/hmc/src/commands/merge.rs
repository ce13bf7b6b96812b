//! `hmc experiment merge DIR...`: the slices of `monte-carlo --shard K/N` joined
//! into the files of one study (the logic is in `hmc::study::shards`).

use clap::Args;
use hmc::output::files::write_atomically;
use std::path::PathBuf;

/// Arguments of `hmc experiment merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The --out directories of every slice `monte-carlo --shard K/N` of one study, any order.
    #[arg(required = true, value_name = "DIR")]
    pub slices: Vec<PathBuf>,
    /// Output directory: study.toml, trials.csv, summary.json and fig4.png, as a single run writes them.
    #[arg(long, default_value = "results/monte-carlo")]
    pub out: PathBuf,
}

/// Joins the slices and writes the study's files.
pub fn run(args: &MergeArgs) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    let merged = hmc::study::shards::merge(&args.slices)?;
    write_atomically(&args.out.join("study.toml"), |out| {
        Ok(out.write_all(merged.study_toml.as_bytes())?)
    })?;
    super::study_files::write(&args.out, &merged.outcomes, &merged.summary)?;
    hmc::outln!(
        "merged {} slices (the time below is the merge's)",
        args.slices.len()
    )?;
    super::study_files::print_summary(&merged.summary, started.elapsed().as_secs_f64())?;
    hmc::outln!("  wrote {}", args.out.display())?;
    Ok(())
}
