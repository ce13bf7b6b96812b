//! Figures of merit over the metrics window of a trial (docs/model.md, metrics and experiments).

use serde::{Deserialize, Serialize};

/// The figures the paper and the reference implementation report, over the window `[t0, t1)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WindowMetrics {
    /// RMS of `F1` (N).
    pub rms_f1_n: f64,
    /// RMS of `F2` (N).
    pub rms_f2_n: f64,
    /// "RMS interaction force": `(RMS(F1) + RMS(F2)) / 2` (N).
    pub rms_interaction_n: f64,
    /// Peak of `|F1|` (N).
    pub peak_f1_n: f64,
    /// Peak of `|F2|` (N).
    pub peak_f2_n: f64,
    /// Peak-to-peak amplitude of `F1` (N).
    pub peak_to_peak_f1_n: f64,
    /// Peak-to-peak amplitude of `F2` (N).
    pub peak_to_peak_f2_n: f64,
    /// RMS of the internal force `(F1 + F2) / 2` (N).
    pub rms_internal_n: f64,
    /// Peak of the absolute internal force (N).
    pub peak_internal_n: f64,
    /// Largest `|x_M^d - x_M|` (mm).
    pub max_position_error_mm: f64,
    /// The window `[start, end)` (s).
    pub window_s: [f64; 2],
    /// Control ticks in the window.
    pub samples: u64,
}

/// Accumulates [`WindowMetrics`] from one sample per control tick.
#[derive(Debug, Clone)]
pub struct MetricsAccumulator {
    first_tick: u64,
    end_tick: u64,
    window_s: [f64; 2],
    samples: u64,
    sum_sq_f1: f64,
    sum_sq_f2: f64,
    sum_sq_internal: f64,
    range_f1: [f64; 2],
    range_f2: [f64; 2],
    peak_internal: f64,
    max_error_m: f64,
}

impl MetricsAccumulator {
    /// Takes the ticks from `first_tick` on; `window_s` is reported as given.
    pub fn new(first_tick: u64, window_s: [f64; 2]) -> Self {
        Self::between(first_tick, u64::MAX, window_s)
    }

    /// Takes the ticks in `[first_tick, end_tick)`; `window_s` is reported as given.
    pub fn between(first_tick: u64, end_tick: u64, window_s: [f64; 2]) -> Self {
        Self {
            first_tick,
            end_tick,
            window_s,
            samples: 0,
            sum_sq_f1: 0.0,
            sum_sq_f2: 0.0,
            sum_sq_internal: 0.0,
            range_f1: [f64::INFINITY, f64::NEG_INFINITY],
            range_f2: [f64::INFINITY, f64::NEG_INFINITY],
            peak_internal: 0.0,
            max_error_m: 0.0,
        }
    }

    /// Adds the sample of tick `tick` if it lies in the window.
    pub fn add(&mut self, tick: u64, f1_n: f64, f2_n: f64, position_error_m: f64) {
        if tick < self.first_tick || tick >= self.end_tick {
            return;
        }
        let internal = 0.5 * (f1_n + f2_n);
        self.samples += 1;
        self.sum_sq_f1 += f1_n * f1_n;
        self.sum_sq_f2 += f2_n * f2_n;
        self.sum_sq_internal += internal * internal;
        self.range_f1 = [self.range_f1[0].min(f1_n), self.range_f1[1].max(f1_n)];
        self.range_f2 = [self.range_f2[0].min(f2_n), self.range_f2[1].max(f2_n)];
        self.peak_internal = self.peak_internal.max(internal.abs());
        self.max_error_m = self.max_error_m.max(position_error_m.abs());
    }

    /// The figures so far (zeros for an empty window).
    pub fn finish(&self) -> WindowMetrics {
        let n = self.samples.max(1) as f64;
        let rms = |sum: f64| (sum / n).sqrt();
        let peak = |r: [f64; 2]| {
            if self.samples == 0 {
                0.0
            } else {
                r[0].abs().max(r[1].abs())
            }
        };
        let span = |r: [f64; 2]| if self.samples == 0 { 0.0 } else { r[1] - r[0] };
        let rms_f1_n = rms(self.sum_sq_f1);
        let rms_f2_n = rms(self.sum_sq_f2);
        WindowMetrics {
            rms_f1_n,
            rms_f2_n,
            rms_interaction_n: 0.5 * (rms_f1_n + rms_f2_n),
            peak_f1_n: peak(self.range_f1),
            peak_f2_n: peak(self.range_f2),
            peak_to_peak_f1_n: span(self.range_f1),
            peak_to_peak_f2_n: span(self.range_f2),
            rms_internal_n: rms(self.sum_sq_internal),
            peak_internal_n: self.peak_internal,
            max_position_error_mm: self.max_error_m * 1e3,
            window_s: self.window_s,
            samples: self.samples,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_peaks_and_window() {
        let mut acc = MetricsAccumulator::new(2, [0.02, 0.06]);
        acc.add(0, 100.0, 100.0, 1.0); // before the window: ignored
        acc.add(1, 100.0, 100.0, 1.0);
        for (tick, f1, f2, e) in [
            (2, 3.0, -1.0, 0.001),
            (3, -4.0, 1.0, -0.002),
            (4, 0.0, 1.0, 0.0),
            (5, 0.0, -1.0, 0.0),
        ] {
            acc.add(tick, f1, f2, e);
        }
        let m = acc.finish();
        assert_eq!(m.samples, 4);
        assert!((m.rms_f1_n - 2.5).abs() < 1e-12);
        assert!((m.rms_f2_n - 1.0).abs() < 1e-12);
        assert!((m.rms_interaction_n - 1.75).abs() < 1e-12);
        assert_eq!(m.peak_f1_n, 4.0);
        assert_eq!(m.peak_to_peak_f1_n, 7.0);
        assert_eq!(m.peak_to_peak_f2_n, 2.0);
        assert!((m.peak_internal_n - 1.5).abs() < 1e-12);
        assert!((m.max_position_error_mm - 2.0).abs() < 1e-12);
    }
}
