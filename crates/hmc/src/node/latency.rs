//! Correction latencies of a real-time run, kept as a histogram of 1-us bins so
//! that the plant's memory does not grow with the length of the run (a 30-min
//! soak kept 360,000 samples, 2.9 MB, before this).

/// Width of one bin (us): the resolution of the reported percentiles.
const BIN_US: f64 = 1.0;
/// Number of bins: latencies up to 50 ms are binned, longer ones only counted
/// (and the longest kept exactly).
const BINS: usize = 50_000;

/// A histogram of latencies (us) with exact count and maximum.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    bins: Vec<u64>,
    count: u64,
    max_us: f64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self {
            bins: vec![0; BINS],
            count: 0,
            max_us: 0.0,
        }
    }
}

impl LatencyHistogram {
    /// Counts one latency (us); negative values count as 0, NaN is ignored.
    pub fn record(&mut self, latency_us: f64) {
        if latency_us.is_nan() {
            return;
        }
        let latency_us = latency_us.max(0.0);
        // Beyond the bins a latency is only counted: its rank gives the maximum.
        if let Some(bin) = self.bins.get_mut((latency_us / BIN_US) as usize) {
            *bin += 1;
        }
        self.count += 1;
        self.max_us = self.max_us.max(latency_us);
    }

    /// How many latencies were counted.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q` quantile (nearest rank), as the upper edge of its bin capped at the
    /// maximum: at most one bin (1 us) above the exact value. Ranks beyond the
    /// binned range give the maximum; `q = 1` gives the exact maximum; 0 for none.
    pub fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((self.count as f64 * q).ceil() as u64).clamp(1, self.count);
        let mut seen = 0;
        for (bin, &count) in self.bins.iter().enumerate() {
            seen += count;
            if seen >= rank {
                return ((bin + 1) as f64 * BIN_US).min(self.max_us);
            }
        }
        self.max_us
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The exact nearest-rank quantile of `values`.
    fn exact(values: &mut [f64], q: f64) -> f64 {
        values.sort_by(f64::total_cmp);
        let rank = ((values.len() as f64 * q).ceil() as usize).clamp(1, values.len());
        values[rank - 1]
    }

    #[test]
    fn quantiles_are_within_one_bin_of_the_exact_ones() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut values: Vec<f64> = (0..20_000)
            .map(|_| 200.0 + rng.random::<f64>().powi(4) * 30_000.0)
            .collect();
        let mut histogram = LatencyHistogram::default();
        values.iter().for_each(|&v| histogram.record(v));
        assert_eq!(histogram.count(), 20_000);
        for q in [0.0, 0.1, 0.5, 0.9, 0.99, 0.999] {
            let (binned, exact) = (histogram.quantile(q), exact(&mut values, q));
            assert!(
                binned >= exact && binned - exact <= BIN_US,
                "q {q}: {binned} vs exact {exact}"
            );
        }
        assert_eq!(histogram.quantile(1.0), exact(&mut values, 1.0));
    }

    #[test]
    fn latencies_beyond_the_bins_are_counted_and_the_maximum_kept() {
        let mut histogram = LatencyHistogram::default();
        for latency in [100.0, 200.0, 80_000.0, 120_000.5] {
            histogram.record(latency);
        }
        assert_eq!(histogram.count(), 4);
        assert_eq!(histogram.quantile(0.5), 201.0);
        assert_eq!(histogram.quantile(0.75), 120_000.5);
        assert_eq!(histogram.quantile(1.0), 120_000.5);
    }

    #[test]
    fn empty_nan_and_negative() {
        let mut histogram = LatencyHistogram::default();
        assert_eq!(histogram.quantile(0.5), 0.0);
        histogram.record(f64::NAN);
        assert_eq!(histogram.count(), 0);
        histogram.record(-3.0);
        assert_eq!((histogram.count(), histogram.quantile(1.0)), (1, 0.0));
    }
}
