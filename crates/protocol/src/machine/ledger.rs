//! The book of a Monte Carlo job farmed out to workers, as the coordinator keeps
//! it: which seed has its outcome, which is leased to which worker until when,
//! which waits. Pure: the caller passes the time in (deadlines are `Instant`s it
//! chose) and carries the messages (`TaskRequest`, `Task`, `BatchResult`).
//!
//! A lease's seeds without an outcome wait again when the lease is released (its
//! worker is gone, or asked again without listing it) or expires. Outcomes are
//! kept by seed, the first one wins and later duplicates are only counted, so the
//! study is the same whoever ran which seed.

use crate::SeedOutcome;
use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;

/// Seeds handed to one worker.
#[derive(Debug)]
struct Lease {
    worker: String,
    seeds: Vec<u64>,
    deadline: Instant,
}

/// Which seed has its outcome, which is leased to whom, which waits.
#[derive(Debug)]
pub struct Ledger {
    results: Vec<Option<SeedOutcome>>,
    /// Seeds still without an outcome.
    pub remaining: u64,
    pending: BTreeSet<u64>,
    leases: BTreeMap<u64, Lease>,
    next_lease: u64,
    fresh: Vec<u64>,
    /// Seeds handed out again after their lease ended without their outcome.
    pub handed_out_again: u64,
    /// Outcomes of seeds that had one already (ignored).
    pub duplicates: u64,
    /// Outcomes of seeds the job does not have (ignored).
    pub out_of_range: u64,
    /// Outcomes taken from each worker.
    pub per_worker: BTreeMap<String, u64>,
}

impl Ledger {
    /// The book of a job of `trials` seeds, all waiting.
    pub fn new(trials: u64) -> Self {
        Self {
            results: (0..trials).map(|_| None).collect(),
            remaining: trials,
            pending: (0..trials).collect(),
            leases: BTreeMap::new(),
            next_lease: 0,
            fresh: Vec::new(),
            handed_out_again: 0,
            duplicates: 0,
            out_of_range: 0,
            per_worker: BTreeMap::new(),
        }
    }

    /// Whether every seed has its outcome.
    pub fn done(&self) -> bool {
        self.remaining == 0
    }

    /// Leases up to `want` of the lowest waiting seeds to `worker`.
    pub fn lease(
        &mut self,
        worker: &str,
        want: usize,
        deadline: Instant,
    ) -> Option<(u64, Vec<u64>)> {
        let seeds: Vec<u64> = self.pending.iter().copied().take(want).collect();
        if seeds.is_empty() {
            return None;
        }
        for seed in &seeds {
            self.pending.remove(seed);
        }
        let id = self.next_lease;
        self.next_lease += 1;
        self.leases.insert(
            id,
            Lease {
                worker: worker.to_string(),
                seeds: seeds.clone(),
                deadline,
            },
        );
        Some((id, seeds))
    }

    /// Ends lease `id`: its seeds without an outcome wait again. Returns how many.
    pub fn release(&mut self, id: u64) -> usize {
        let Some(lease) = self.leases.remove(&id) else {
            return 0;
        };
        let mut again = 0;
        for seed in lease.seeds {
            if self.results[seed as usize].is_none() {
                self.pending.insert(seed);
                again += 1;
            }
        }
        self.handed_out_again += again as u64;
        again
    }

    /// Ends every lease of `worker` but those in `keep`. Returns the seeds that wait again.
    pub fn release_worker_except(&mut self, worker: &str, keep: &[u64]) -> usize {
        let ids: Vec<u64> = self
            .leases
            .iter()
            .filter(|(id, lease)| lease.worker == worker && !keep.contains(id))
            .map(|(id, _)| *id)
            .collect();
        ids.into_iter().map(|id| self.release(id)).sum()
    }

    /// Ends the leases whose deadline has passed: (lease, worker, seeds waiting again).
    pub fn expire(&mut self, now: Instant) -> Vec<(u64, String, usize)> {
        let ids: Vec<(u64, String)> = self
            .leases
            .iter()
            .filter(|(_, lease)| lease.deadline <= now)
            .map(|(id, lease)| (*id, lease.worker.clone()))
            .collect();
        ids.into_iter()
            .map(|(id, worker)| {
                let again = self.release(id);
                (id, worker, again)
            })
            .collect()
    }

    /// Takes the outcomes of lease `lease` from `worker`; ends the lease. Returns
    /// how many were new.
    pub fn record(&mut self, lease: u64, worker: &str, outcomes: &[SeedOutcome]) -> u32 {
        let mut accepted = 0;
        for outcome in outcomes {
            let Some(slot) = self.results.get_mut(outcome.seed as usize) else {
                self.out_of_range += 1;
                continue;
            };
            if slot.is_some() {
                self.duplicates += 1;
                continue;
            }
            *slot = Some(outcome.clone());
            self.remaining -= 1;
            self.pending.remove(&outcome.seed);
            self.fresh.push(outcome.seed);
            *self.per_worker.entry(worker.to_string()).or_default() += 1;
            accepted += 1;
        }
        // Seeds of the lease that came without an outcome wait again.
        self.release(lease);
        accepted
    }

    /// Whether any lease is out.
    pub fn has_leases(&self) -> bool {
        !self.leases.is_empty()
    }

    /// The outcomes that came since the last call.
    pub fn take_fresh(&mut self) -> Vec<SeedOutcome> {
        let fresh = std::mem::take(&mut self.fresh);
        fresh
            .into_iter()
            .filter_map(|seed| self.results[seed as usize].clone())
            .collect()
    }

    /// Every outcome in seed order, once all are in.
    pub fn into_outcomes(self) -> Option<Vec<SeedOutcome>> {
        self.results.into_iter().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TrialFigures;
    use std::time::Duration;

    fn outcome(seed: u64) -> SeedOutcome {
        SeedOutcome {
            seed,
            result: if seed.is_multiple_of(2) {
                Err(format!("stopped {seed}"))
            } else {
                Ok(TrialFigures {
                    metrics: crate::WindowFigures {
                        rms_f1_n: seed as f64,
                        rms_f2_n: 0.0,
                        rms_interaction_n: 0.5 * seed as f64,
                        peak_f1_n: 0.0,
                        peak_f2_n: 0.0,
                        peak_to_peak_f1_n: 0.0,
                        peak_to_peak_f2_n: 0.0,
                        rms_internal_n: 0.0,
                        peak_internal_n: 0.0,
                        max_position_error_mm: 0.0,
                        window_s: [0.0, 1.0],
                        samples: 1,
                    },
                    envelope_hits: 0,
                    end_stop_steps: 0,
                    safety: crate::tests::safety_report(),
                })
            },
        }
    }

    fn later() -> Instant {
        Instant::now() + Duration::from_secs(3600)
    }

    #[test]
    fn leases_hand_out_the_lowest_waiting_seeds_and_results_end_them() {
        let mut ledger = Ledger::new(5);
        assert_eq!(ledger.lease("a", 2, later()), Some((0, vec![0, 1])));
        assert_eq!(ledger.lease("b", 2, later()), Some((1, vec![2, 3])));
        assert_eq!(ledger.lease("a", 2, later()), Some((2, vec![4])));
        assert_eq!(ledger.lease("b", 2, later()), None, "all leased");
        assert_eq!(ledger.record(1, "b", &[outcome(2), outcome(3)]), 2);
        assert_eq!(ledger.take_fresh().len(), 2);
        assert!(ledger.take_fresh().is_empty());
        assert_eq!(ledger.record(0, "a", &[outcome(0), outcome(1)]), 2);
        assert_eq!(ledger.record(2, "a", &[outcome(4)]), 1);
        assert!(ledger.done());
        assert_eq!(ledger.per_worker["a"], 3);
        let outcomes = ledger.into_outcomes().unwrap();
        let seeds: Vec<u64> = outcomes.iter().map(|o| o.seed).collect();
        assert_eq!(seeds, [0, 1, 2, 3, 4]);
        assert_eq!(outcomes[3], outcome(3));
    }

    #[test]
    fn a_dead_workers_seeds_wait_again_and_late_duplicates_are_ignored() {
        let mut ledger = Ledger::new(4);
        ledger.lease("a", 2, later());
        ledger.lease("b", 2, later());
        // a died: its seeds go to b.
        assert_eq!(ledger.release_worker_except("a", &[]), 2);
        assert_eq!(ledger.lease("b", 8, later()), Some((2, vec![0, 1])));
        assert_eq!(ledger.record(2, "b", &[outcome(0), outcome(1)]), 2);
        // a was not dead after all: its late outcomes change nothing.
        assert_eq!(ledger.record(0, "a", &[outcome(0), outcome(1)]), 0);
        assert_eq!(ledger.duplicates, 2);
        assert_eq!(ledger.handed_out_again, 2);
        // Out-of-range seeds are counted, not stored.
        assert_eq!(ledger.record(1, "b", &[outcome(2), outcome(99)]), 1);
        assert_eq!(ledger.out_of_range, 1);
        // The seed missing from lease 1's result waits again.
        assert_eq!(ledger.lease("b", 8, later()), Some((3, vec![3])));
        assert!(!ledger.done());
    }

    #[test]
    fn leases_not_held_any_more_or_expired_are_handed_out_again() {
        let mut ledger = Ledger::new(6);
        ledger.lease("a", 2, later());
        ledger.lease("a", 2, later());
        // a asks again holding only lease 1: lease 0's reply was lost.
        assert_eq!(ledger.release_worker_except("a", &[1]), 2);
        assert_eq!(ledger.lease("c", 1, Instant::now()), Some((2, vec![0])));
        let expired = ledger.expire(Instant::now() + Duration::from_millis(1));
        assert_eq!(expired, [(2, "c".to_string(), 1)]);
        assert_eq!(ledger.lease("b", 9, later()), Some((3, vec![0, 1, 4, 5])));
    }
}
