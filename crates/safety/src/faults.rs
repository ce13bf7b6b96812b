//! The faults of the `[faults]` section: what a simulated plant applies to
//! what it measures or receives, for tests, demos and robustness studies.
//! None by default.

use serde::{Deserialize, Serialize};

/// The `[faults]` section.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Faults {
    /// Sensor `agent` reads `force_n` at the tick nearest `at_s`.
    pub force_spike: Option<ForceSpike>,
    /// Sensor `agent` repeats its last value from the tick nearest `at_s` on.
    pub sensor_freeze: Option<SensorFreeze>,
    /// Agent `agent`'s correction, as the plant receives it, is `dx_mm` from
    /// the tick nearest `at_s` on.
    pub correction_step: Option<CorrectionStep>,
}

/// A one-tick spike of a force sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceSpike {
    /// The sensor's agent (1 or 2).
    pub agent: u8,
    /// When (s).
    pub at_s: f64,
    /// What it reads (N).
    pub force_n: f64,
}

/// A force sensor that freezes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorFreeze {
    /// The sensor's agent (1 or 2).
    pub agent: u8,
    /// From when (s).
    pub at_s: f64,
}

/// A correction that jumps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorrectionStep {
    /// The agent (1 or 2).
    pub agent: u8,
    /// From when (s).
    pub at_s: f64,
    /// The correction received from then on (mm).
    pub dx_mm: f64,
}

impl Faults {
    /// Whether any fault is set.
    pub fn any(&self) -> bool {
        self.force_spike.is_some() || self.sensor_freeze.is_some() || self.correction_step.is_some()
    }

    /// The first key whose value cannot be, and what it must be; `dx_max_mm`
    /// is the correction envelope.
    pub fn invalid(&self, dx_max_mm: f64) -> Option<(&'static str, String)> {
        let agent_ok = |agent: u8| agent == 1 || agent == 2;
        let time_ok = |at_s: f64| at_s.is_finite() && at_s >= 0.0;
        if let Some(f) = &self.force_spike {
            if !agent_ok(f.agent) {
                return Some(("force_spike.agent", "1 or 2".into()));
            }
            if !time_ok(f.at_s) {
                return Some(("force_spike.at_s", "a finite time of 0 s or more".into()));
            }
            if !f.force_n.is_finite() {
                return Some(("force_spike.force_n", "a finite force (N)".into()));
            }
        }
        if let Some(f) = &self.sensor_freeze {
            if !agent_ok(f.agent) {
                return Some(("sensor_freeze.agent", "1 or 2".into()));
            }
            if !time_ok(f.at_s) {
                return Some(("sensor_freeze.at_s", "a finite time of 0 s or more".into()));
            }
        }
        if let Some(f) = &self.correction_step {
            if !agent_ok(f.agent) {
                return Some(("correction_step.agent", "1 or 2".into()));
            }
            if !time_ok(f.at_s) {
                return Some((
                    "correction_step.at_s",
                    "a finite time of 0 s or more".into(),
                ));
            }
            if !(f.dx_mm.is_finite() && f.dx_mm.abs() <= dx_max_mm) {
                return Some((
                    "correction_step.dx_mm",
                    format!("a correction within the envelope of {dx_max_mm} mm"),
                ));
            }
        }
        None
    }
}

/// The faults of one run, resolved to ticks: applies them, tick by tick.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultInjector {
    /// Agent index, tick, force.
    spike: Option<(usize, u64, f64)>,
    /// Agent index, first tick.
    freeze: Option<(usize, u64)>,
    /// Agent index, first tick, correction.
    step: Option<(usize, u64, f64)>,
    /// The frozen sensor's last reading.
    last: f64,
}

impl FaultInjector {
    /// The faults of `faults` at `control_rate_hz` (each at the tick nearest its time).
    pub fn new(faults: &Faults, control_rate_hz: f64) -> Self {
        let tick = |at_s: f64| (at_s * control_rate_hz).round() as u64;
        let index = |agent: u8| usize::from(agent.clamp(1, 2) - 1);
        Self {
            spike: faults
                .force_spike
                .as_ref()
                .map(|f| (index(f.agent), tick(f.at_s), f.force_n)),
            freeze: faults
                .sensor_freeze
                .as_ref()
                .map(|f| (index(f.agent), tick(f.at_s))),
            step: faults
                .correction_step
                .as_ref()
                .map(|f| (index(f.agent), tick(f.at_s), f.dx_mm)),
            last: 0.0,
        }
    }

    /// Whether it injects nothing.
    pub fn is_empty(&self) -> bool {
        self.spike.is_none() && self.freeze.is_none() && self.step.is_none()
    }

    /// The sensors' readings at `tick` of true forces `forces_n`; called once
    /// a tick, in order (a frozen sensor repeats the reading of the tick
    /// before its fault, its own first one at tick 0).
    #[inline]
    pub fn sense(&mut self, tick: u64, mut forces_n: [f64; 2]) -> [f64; 2] {
        if let Some((i, from)) = self.freeze {
            if tick > from || (tick == from && tick > 0) {
                forces_n[i] = self.last;
            }
            self.last = forces_n[i];
        }
        if let Some((i, at, force_n)) = self.spike {
            if tick == at {
                forces_n[i] = force_n;
            }
        }
        forces_n
    }

    /// Agent `index`'s correction of `tick` as received, given the one it sent.
    #[inline]
    pub fn receive(&self, tick: u64, index: usize, dx_mm: f64) -> f64 {
        match self.step {
            Some((i, from, step_mm)) if i == index && tick >= from => step_mm,
            _ => dx_mm,
        }
    }
}
