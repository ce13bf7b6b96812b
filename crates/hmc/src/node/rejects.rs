//! Counting refused samples: each cause is logged once, then only counted.

use std::collections::BTreeMap;
use std::sync::Mutex;

/// Refused samples by cause.
#[derive(Debug, Default)]
pub struct Rejects {
    counts: Mutex<BTreeMap<String, u64>>,
}

impl Rejects {
    /// Counts one sample refused for `cause`; logs `detail` the first time.
    pub fn reject(&self, cause: &str, detail: impl std::fmt::Display) {
        let mut counts = self.counts.lock().expect("reject counter lock");
        let count = counts.entry(cause.to_string()).or_insert(0);
        if *count == 0 {
            tracing::warn!(
                cause,
                "refused a sample: {detail} (further ones with this cause are only counted)"
            );
        }
        *count += 1;
    }

    /// Total refused samples.
    pub fn total(&self) -> u64 {
        self.counts
            .lock()
            .expect("reject counter lock")
            .values()
            .sum()
    }

    /// Logs the counts, if any.
    pub fn log_summary(&self, who: &str) {
        let counts = self.counts.lock().expect("reject counter lock");
        for (cause, count) in counts.iter() {
            tracing::warn!(who, cause, count, "refused samples");
        }
    }
}
