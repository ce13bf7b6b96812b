//! Conversions between the libraries' types and the wire's (the protocol crate
//! owns its shapes and knows nothing of the plant, the agent or the metrics).

use hmc_experiments::{TrialOutcome, TrialSummary, WindowMetrics};
use hmc_protocol::{SeedOutcome, SessionId, TrialFigures, WindowFigures};
pub use hmc_recording::convert::{correction, observation, output, plant_state};

/// The protocol's id of a Zenoh session.
pub fn session_id(session: &zenoh::Session) -> SessionId {
    SessionId::from_le_bytes(session.zid().to_le_bytes())
}

fn window_figures(m: &WindowMetrics) -> WindowFigures {
    WindowFigures {
        rms_f1_n: m.rms_f1_n,
        rms_f2_n: m.rms_f2_n,
        rms_interaction_n: m.rms_interaction_n,
        peak_f1_n: m.peak_f1_n,
        peak_f2_n: m.peak_f2_n,
        peak_to_peak_f1_n: m.peak_to_peak_f1_n,
        peak_to_peak_f2_n: m.peak_to_peak_f2_n,
        rms_internal_n: m.rms_internal_n,
        peak_internal_n: m.peak_internal_n,
        max_position_error_mm: m.max_position_error_mm,
        window_s: m.window_s,
        samples: m.samples,
    }
}

fn window_metrics(f: &WindowFigures) -> WindowMetrics {
    WindowMetrics {
        rms_f1_n: f.rms_f1_n,
        rms_f2_n: f.rms_f2_n,
        rms_interaction_n: f.rms_interaction_n,
        peak_f1_n: f.peak_f1_n,
        peak_f2_n: f.peak_f2_n,
        peak_to_peak_f1_n: f.peak_to_peak_f1_n,
        peak_to_peak_f2_n: f.peak_to_peak_f2_n,
        rms_internal_n: f.rms_internal_n,
        peak_internal_n: f.peak_internal_n,
        max_position_error_mm: f.max_position_error_mm,
        window_s: f.window_s,
        samples: f.samples,
    }
}

/// A trial's outcome as a worker sends it.
pub fn seed_outcome(outcome: &TrialOutcome) -> SeedOutcome {
    SeedOutcome {
        seed: outcome.seed,
        result: outcome
            .result
            .as_ref()
            .map_err(Clone::clone)
            .map(|s| TrialFigures {
                metrics: window_figures(&s.metrics),
                envelope_hits: s.envelope_hits,
                end_stop_steps: s.end_stop_steps,
                safety: s.safety.clone(),
            }),
    }
}

/// A worker's outcome as the study keeps it.
pub fn trial_outcome(outcome: &SeedOutcome) -> TrialOutcome {
    TrialOutcome {
        seed: outcome.seed,
        result: outcome
            .result
            .as_ref()
            .map_err(Clone::clone)
            .map(|f| TrialSummary {
                seed: outcome.seed,
                metrics: window_metrics(&f.metrics),
                envelope_hits: f.envelope_hits,
                end_stop_steps: f.end_stop_steps,
                safety: f.safety.clone(),
            }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outcomes_convert_to_the_wire_and_back_exactly() {
        let metrics = WindowMetrics {
            rms_f1_n: 0.1 + 0.2,
            rms_f2_n: f64::MIN_POSITIVE,
            rms_interaction_n: 1.0 / 3.0,
            peak_f1_n: f64::MAX,
            peak_f2_n: -0.0,
            peak_to_peak_f1_n: 4.0,
            peak_to_peak_f2_n: f64::INFINITY,
            rms_internal_n: 2.5,
            peak_internal_n: 3.5,
            max_position_error_mm: 1e-300,
            window_s: [110.0, 120.0],
            samples: 1000,
        };
        let outcome = TrialOutcome {
            seed: 12,
            result: Ok(TrialSummary {
                seed: 12,
                metrics,
                envelope_hits: 3,
                end_stop_steps: 0,
                safety: hmc_safety::Monitor::new(&Default::default(), 100.0).report(),
            }),
        };
        let back = trial_outcome(&seed_outcome(&outcome));
        assert_eq!(back, outcome);
        assert_eq!(
            back.result.unwrap().metrics.peak_f2_n.to_bits(),
            (-0.0f64).to_bits()
        );
        let failed = TrialOutcome {
            seed: 13,
            result: Err("boom".into()),
        };
        assert_eq!(trial_outcome(&seed_outcome(&failed)), failed);
    }
}
