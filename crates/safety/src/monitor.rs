//! The monitor: the limits checked at every tick, and the latch.

use crate::{Limits, Margins, SafetyReport, Trip, TripCause};

/// What the plant hands the monitor at a tick, before it integrates it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// The forces it measured and published at the tick (N).
    pub forces_n: [f64; 2],
    /// The corrections it would apply over the tick (mm): as received, 0 for
    /// an agent that missed its deadline.
    pub dx_mm: [f64; 2],
    /// Real time: which agents missed the tick's deadline.
    pub missed: [bool; 2],
}

/// The monitor's answer for a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Check {
    /// Hold: apply 0 to both actuators over the tick (the latch is set).
    pub hold: bool,
    /// The latch was set at this tick (the reference stands still from here).
    pub tripped_now: bool,
    /// A limit was crossed at this tick, whether or not it tripped (the
    /// environments' `cost`).
    pub crossed: bool,
}

/// One run's safety monitor: the limits, the latch and the margins seen.
#[derive(Debug, Clone, PartialEq)]
pub struct Monitor {
    limits: Limits,
    hold_ticks: u64,
    previous_dx: [f64; 2],
    previous_force: [Option<u64>; 2],
    stale: [u64; 2],
    missed: [u64; 2],
    margins: Margins,
    trip: Option<Trip>,
    /// An e-stop received, latched at the next check.
    estop: Option<String>,
}

impl Monitor {
    /// A monitor of `limits` for a run at `control_rate_hz`.
    pub fn new(limits: &Limits, control_rate_hz: f64) -> Self {
        Self {
            limits: limits.clone(),
            hold_ticks: limits.hold_ticks(control_rate_hz),
            previous_dx: [0.0; 2],
            previous_force: [None; 2],
            stale: [0; 2],
            missed: [0; 2],
            margins: Margins::new(limits),
            trip: None,
            estop: None,
        }
    }

    /// The limits.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// An operator's e-stop from `from`: the next check trips, whatever the
    /// limits (and whether they are enabled).
    pub fn estop(&mut self, from: String) {
        if self.trip.is_none() {
            self.estop.get_or_insert(from);
        }
    }

    /// Checks tick `tick` at `time_s` before it is integrated.
    #[inline]
    pub fn check(&mut self, tick: u64, time_s: f64, sample: &Sample) -> Check {
        if self.trip.is_some() {
            return Check {
                hold: true,
                tripped_now: false,
                crossed: false,
            };
        }
        let crossing = self.observe(sample);
        let crossed = crossing.is_some();
        let trip = match (self.estop.take(), crossing) {
            (Some(from), _) => Some(Trip {
                cause: TripCause::OperatorEstop,
                agent: None,
                tick,
                time_s,
                value: None,
                limit: None,
                from: Some(from),
            }),
            (None, Some((cause, agent, value, limit))) if self.limits.enabled => Some(Trip {
                cause,
                agent: Some(agent as u8 + 1),
                tick,
                time_s,
                value: Some(value),
                limit: Some(limit),
                from: None,
            }),
            _ => None,
        };
        let tripped_now = trip.is_some();
        self.trip = trip;
        Check {
            hold: tripped_now,
            tripped_now,
            crossed,
        }
    }

    /// Takes the tick's sample into the running figures and margins; the
    /// first limit it crosses (in the order of [`TripCause::ALL`], agent 1
    /// first): cause, agent index, value and limit.
    #[inline]
    fn observe(&mut self, s: &Sample) -> Option<(TripCause, usize, f64, f64)> {
        let l = &self.limits;
        let m = &mut self.margins;
        let mut step = [0.0; 2];
        #[allow(clippy::needless_range_loop)] // one index into six per-agent arrays
        for i in 0..2 {
            let force = s.forces_n[i].abs();
            m.max_force_n.seen[i] = m.max_force_n.seen[i].max(force);
            let bits = s.forces_n[i].to_bits();
            self.stale[i] = if self.previous_force[i] == Some(bits) {
                self.stale[i] + 1
            } else {
                1
            };
            self.previous_force[i] = Some(bits);
            m.stale_ticks.seen[i] = m.stale_ticks.seen[i].max(self.stale[i]);
            step[i] = (s.dx_mm[i] - self.previous_dx[i]).abs();
            self.previous_dx[i] = s.dx_mm[i];
            m.max_dx_step_mm.seen[i] = m.max_dx_step_mm.seen[i].max(step[i]);
            self.missed[i] = if s.missed[i] { self.missed[i] + 1 } else { 0 };
            m.max_missed_deadlines.seen[i] = m.max_missed_deadlines.seen[i].max(self.missed[i]);
        }
        (0..2)
            .find(|&i| s.forces_n[i].abs() > l.max_force_n)
            .map(|i| (TripCause::MaxForceN, i, s.forces_n[i], l.max_force_n))
            .or_else(|| {
                (0..2).find(|&i| self.stale[i] >= l.stale_ticks).map(|i| {
                    let (run, limit) = (self.stale[i] as f64, l.stale_ticks as f64);
                    (TripCause::StaleTicks, i, run, limit)
                })
            })
            .or_else(|| {
                (0..2)
                    .find(|&i| step[i] > l.max_dx_step_mm)
                    .map(|i| (TripCause::MaxDxStepMm, i, step[i], l.max_dx_step_mm))
            })
            .or_else(|| {
                (0..2)
                    .find(|&i| self.missed[i] >= l.max_missed_deadlines)
                    .map(|i| {
                        let (streak, limit) =
                            (self.missed[i] as f64, l.max_missed_deadlines as f64);
                        (TripCause::MaxMissedDeadlines, i, streak, limit)
                    })
            })
    }

    /// The trip, once latched.
    pub fn trip(&self) -> Option<&Trip> {
        self.trip.as_ref()
    }

    /// The tick at which a run of `ticks` ends: `ticks`, or the end of the
    /// safe hold if that comes first.
    pub fn end_tick(&self, ticks: u64) -> u64 {
        self.trip
            .as_ref()
            .map_or(ticks, |t| self.end_after(t.tick, ticks))
    }

    /// The tick at which a run of `ticks` that tripped at `trip_tick` ends:
    /// the end of its safe hold, or `ticks` if that comes first.
    pub fn end_after(&self, trip_tick: u64, ticks: u64) -> u64 {
        ticks.min(trip_tick.saturating_add(self.hold_ticks))
    }

    /// The margins seen so far.
    pub fn margins(&self) -> &Margins {
        &self.margins
    }

    /// The run's safety record so far.
    pub fn report(&self) -> SafetyReport {
        SafetyReport::new(self.limits.enabled, self.trip.as_ref(), self.margins)
    }
}
