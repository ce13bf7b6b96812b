//! The safety layer: what stands between a learning agent and the actuators.
//!
//! Every tick, before the integrator takes the tick's corrections, the plant
//! hands its [`Monitor`] the forces it measured, the corrections it is about
//! to apply and which agents missed their deadline. A limit crossed trips the
//! monitor, and the trip is **latched**: from that tick on both corrections are
//! 0 (the paper's baseline controller) and the reference trajectory stands
//! still at its value at the trip (the safe hold); [`Limits::hold_s`] later
//! the run ends. An operator's e-stop trips it the same way.
//!
//! One implementation for every loop that runs a tick (the trial loop, the
//! lanes of a batch, the environments, the plant process) and for the
//! supervisor's second line, which runs the same monitor over the ticks the
//! plant logged. [`faults`] are what a simulated plant injects to prove it.
//! Pure logic: no I/O, no clock.

pub mod faults;
mod monitor;
#[cfg(test)]
mod tests;

pub use faults::{FaultInjector, Faults};
pub use monitor::{Check, Monitor, Sample};

use serde::{Deserialize, Serialize};
use std::fmt;

/// The limits of the `[safety]` section (defaults: from the measured margins
/// of the paper's experiments, docs/safety.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// A force sample with `|F_i|` above this trips (N).
    pub max_force_n: f64,
    /// A correction that moves `|dx_i(k) - dx_i(k - 1)|` more than this trips (mm).
    pub max_dx_step_mm: f64,
    /// A force sample bit-identical for this many consecutive ticks trips (a frozen sensor).
    pub stale_ticks: u64,
    /// Real time: this many consecutive missed deadlines of one agent trip.
    pub max_missed_deadlines: u64,
    /// After a trip the safe hold lasts this long (s), then the run ends.
    pub hold_s: f64,
    /// Whether a crossed limit trips (an operator's e-stop always does).
    pub enabled: bool,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            // Measured maxima (docs/safety.md, "Defaults from measurements"):
            // 70.49 N x 2, rounded up; 20 mm, the envelope 2 * dx_max (the
            // robustness study's stiffness x4 change swings a correction across
            // it); 2 ticks x 10; real time: 10 ticks (100 ms) where quiet runs
            // missed none in a row.
            max_force_n: 150.0,
            max_dx_step_mm: 20.0,
            stale_ticks: 20,
            max_missed_deadlines: 20,
            hold_s: 1.0,
            enabled: true,
        }
    }
}

impl Limits {
    /// The first key whose value cannot be a limit, and what it must be.
    pub fn invalid(&self) -> Option<(&'static str, &'static str)> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.max_force_n) {
            return Some(("max_force_n", "a finite force above 0 N"));
        }
        if !positive(self.max_dx_step_mm) {
            return Some(("max_dx_step_mm", "a finite step above 0 mm"));
        }
        if self.stale_ticks < 2 {
            return Some(("stale_ticks", "2 ticks or more (one sample is never stale)"));
        }
        if self.max_missed_deadlines < 1 {
            return Some(("max_missed_deadlines", "1 or more"));
        }
        if !(self.hold_s.is_finite() && self.hold_s >= 0.0) {
            return Some(("hold_s", "a finite time of 0 s or more"));
        }
        None
    }

    /// Ticks of the safe hold at `control_rate_hz` (the tick nearest `hold_s`).
    pub fn hold_ticks(&self, control_rate_hz: f64) -> u64 {
        (self.hold_s * control_rate_hz).round() as u64
    }
}

/// What tripped the monitor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum TripCause {
    /// A force above `max_force_n`.
    MaxForceN,
    /// A correction step above `max_dx_step_mm`.
    MaxDxStepMm,
    /// A force sensor frozen for `stale_ticks`.
    StaleTicks,
    /// `max_missed_deadlines` in a row.
    MaxMissedDeadlines,
    /// An operator's e-stop.
    OperatorEstop,
}

impl TripCause {
    /// Every cause, in the order the monitor checks them at a tick.
    pub const ALL: [TripCause; 5] = [
        Self::OperatorEstop,
        Self::MaxForceN,
        Self::StaleTicks,
        Self::MaxDxStepMm,
        Self::MaxMissedDeadlines,
    ];

    /// Its name in logs, safety.json and the environments' infos (the
    /// `[safety]` key whose limit was crossed).
    pub fn name(self) -> &'static str {
        match self {
            Self::MaxForceN => "max_force_n",
            Self::MaxDxStepMm => "max_dx_step_mm",
            Self::StaleTicks => "stale_ticks",
            Self::MaxMissedDeadlines => "max_missed_deadlines",
            Self::OperatorEstop => "operator_estop",
        }
    }

    /// What it means, for a person.
    pub fn description(self) -> &'static str {
        match self {
            Self::MaxForceN => "force above max_force_n",
            Self::MaxDxStepMm => "correction step above max_dx_step_mm",
            Self::StaleTicks => "force sensor frozen for stale_ticks",
            Self::MaxMissedDeadlines => "max_missed_deadlines missed in a row",
            Self::OperatorEstop => "operator e-stop",
        }
    }
}

/// A latched safety stop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Trip {
    /// What tripped.
    pub cause: TripCause,
    /// The agent whose limit was crossed (1 or 2); `None` for an e-stop.
    pub agent: Option<u8>,
    /// The tick from which both corrections are held at 0.
    pub tick: u64,
    /// Its simulated time (s).
    pub time_s: f64,
    /// The value that crossed the limit (N, mm or ticks); `None` for an e-stop.
    pub value: Option<f64>,
    /// The limit it crossed; `None` for an e-stop.
    pub limit: Option<f64>,
    /// An e-stop's sender (its session, or who else sent it).
    pub from: Option<String>,
}

impl fmt::Display for Trip {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "safety stop at tick {} (t = {:.3} s): {}",
            self.tick,
            self.time_s,
            self.cause.description()
        )?;
        if let Some(from) = &self.from {
            write!(f, " from {from}")?;
        }
        if let (Some(agent), Some(value), Some(limit)) = (self.agent, self.value, self.limit) {
            write!(f, " (agent {agent}, value {value}, limit {limit})")?;
        }
        Ok(())
    }
}

/// The largest value a limit saw for each agent, beside the limit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Margin<T> {
    /// Per agent (agent 1 first), the largest value seen.
    pub seen: [T; 2],
    /// The limit.
    pub limit: T,
}

impl<T: Copy + Default> Margin<T> {
    /// Nothing seen yet (zero), beside `limit`.
    fn unseen(limit: T) -> Self {
        Self {
            seen: [T::default(); 2],
            limit,
        }
    }
}

/// What every limit saw in a run, tripped or not, up to the trip.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Margins {
    /// The largest `|F_i|` (N).
    pub max_force_n: Margin<f64>,
    /// The largest correction step (mm).
    pub max_dx_step_mm: Margin<f64>,
    /// The longest run of bit-identical force samples (ticks).
    pub stale_ticks: Margin<u64>,
    /// The longest streak of missed deadlines (ticks).
    pub max_missed_deadlines: Margin<u64>,
}

impl Margins {
    /// Nothing seen yet, beside `limits`.
    pub fn new(limits: &Limits) -> Self {
        Self {
            max_force_n: Margin::unseen(limits.max_force_n),
            max_dx_step_mm: Margin::unseen(limits.max_dx_step_mm),
            stale_ticks: Margin::unseen(limits.stale_ticks),
            max_missed_deadlines: Margin::unseen(limits.max_missed_deadlines),
        }
    }

    /// The larger of each figure of `self` and `other` (for a study's margins).
    pub fn merge(&mut self, other: &Margins) {
        fn most<T: PartialOrd + Copy>(a: &mut Margin<T>, b: &Margin<T>) {
            for (a, b) in a.seen.iter_mut().zip(b.seen) {
                if b > *a {
                    *a = b;
                }
            }
        }
        most(&mut self.max_force_n, &other.max_force_n);
        most(&mut self.max_dx_step_mm, &other.max_dx_step_mm);
        most(&mut self.stale_ticks, &other.stale_ticks);
        most(&mut self.max_missed_deadlines, &other.max_missed_deadlines);
    }
}

/// A run's safety record (safety.json): whether it tripped, how (the fields
/// of its [`Trip`], `null` when it did not), and the margins it saw. Flat, and
/// without serde's `flatten`, which postcard cannot write.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct SafetyReport {
    /// Whether crossed limits trip (an e-stop always does).
    pub enabled: bool,
    /// Whether the run tripped.
    pub tripped: bool,
    /// What tripped.
    pub cause: Option<TripCause>,
    /// The agent whose limit was crossed (1 or 2).
    pub agent: Option<u8>,
    /// The tick of the trip.
    pub tick: Option<u64>,
    /// Its simulated time (s).
    pub time_s: Option<f64>,
    /// The value that crossed the limit.
    pub value: Option<f64>,
    /// The limit it crossed.
    pub limit: Option<f64>,
    /// An e-stop's sender.
    pub from: Option<String>,
    /// What each limit saw.
    pub margins: Margins,
}

impl SafetyReport {
    /// The record of a run with `trip` (if it tripped) and `margins`.
    pub fn new(enabled: bool, trip: Option<&Trip>, margins: Margins) -> Self {
        Self {
            enabled,
            tripped: trip.is_some(),
            cause: trip.map(|t| t.cause),
            agent: trip.and_then(|t| t.agent),
            tick: trip.map(|t| t.tick),
            time_s: trip.map(|t| t.time_s),
            value: trip.and_then(|t| t.value),
            limit: trip.and_then(|t| t.limit),
            from: trip.and_then(|t| t.from.clone()),
            margins,
        }
    }

    /// The trip, if the run tripped.
    pub fn trip(&self) -> Option<Trip> {
        Some(Trip {
            cause: self.cause?,
            agent: self.agent,
            tick: self.tick?,
            time_s: self.time_s?,
            value: self.value,
            limit: self.limit,
            from: self.from.clone(),
        })
    }
}
