//! Studies that span processes or hosts: trials across the real processes
//! (`--distributed`) and their restarts, Monte Carlo in array-job shards
//! (docs/array-jobs.md), what makes a study resumable (its journal), and the
//! paper's report (every experiment in process).

pub mod distributed;
pub mod journal;
pub mod monte_carlo;
pub mod report;
pub mod restart;
pub mod shards;

/// Refuses, naming `flag`, a study of `trials` trials whose results would not
/// fit in this machine's memory (each trial's outcome, seed and row are held
/// until the files are written): before anything is written or run.
pub fn check_size(flag: &str, trials: u64) -> anyhow::Result<()> {
    let per_trial = std::mem::size_of::<hmc_experiments::TrialOutcome>()
        + std::mem::size_of::<u64>()
        + std::mem::size_of::<crate::output::rows::TrialRow>();
    let needed = u128::from(trials) * per_trial as u128;
    let memory = physical_memory();
    if needed > memory {
        anyhow::bail!(
            "{flag} {trials}: the study would hold about {:.1} GB of trial results in memory, \
             more than this machine's {:.1} GB; run fewer trials, or slices of them with --shard K/N",
            needed as f64 / 1e9,
            memory as f64 / 1e9
        );
    }
    Ok(())
}

/// This machine's physical memory (bytes); unbounded if it cannot be read.
fn physical_memory() -> u128 {
    // SAFETY: sysconf only reads system configuration values.
    let (pages, page) = unsafe {
        (
            libc::sysconf(libc::_SC_PHYS_PAGES),
            libc::sysconf(libc::_SC_PAGESIZE),
        )
    };
    match (u128::try_from(pages), u128::try_from(page)) {
        (Ok(pages), Ok(page)) if pages > 0 && page > 0 => pages * page,
        _ => u128::MAX,
    }
}

#[cfg(test)]
mod tests {
    /// A study of the paper's size passes; one beyond any memory is refused,
    /// naming the flag and the count.
    #[test]
    fn a_study_beyond_the_machines_memory_is_refused_naming_the_flag() {
        super::check_size("--trials", 500).unwrap();
        for trials in [100_000_000_000, u64::MAX] {
            let error = super::check_size("--trials", trials)
                .unwrap_err()
                .to_string();
            assert!(
                error.starts_with(&format!("--trials {trials}: ")),
                "{error}"
            );
            assert!(error.contains("GB"), "{error}");
        }
    }
}
