//! Desired object paths `x_M^d(t)`.

use hmc_lanes::trig::{cos, sin, sin_all_widest};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A desired path of the object's centre along the world axis (m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Trajectory {
    /// Paper eq. (8): `offset + amplitude sin(omega t)`.
    Sinusoid {
        /// Amplitude (m); the paper's 0.2.
        amplitude_m: f64,
        /// Centre of the motion (m); the paper's 0.3.
        offset_m: f64,
        /// Angular frequency (rad/s); the paper's 0.5 pi.
        angular_frequency_rad_s: f64,
    },
    /// The start-stop test path of Fig. 7 (docs/model.md, metrics and experiments): moves between `low_m`
    /// and `high_m`, each a half-cosine of `move_s` followed by a rest of `rest_s`,
    /// starting at rest at `low_m`.
    StartStop {
        /// Lower end of the moves (m).
        low_m: f64,
        /// Upper end of the moves (m).
        high_m: f64,
        /// Duration of one move (s).
        move_s: f64,
        /// Rest after each move (s).
        rest_s: f64,
    },
}

impl Default for Trajectory {
    fn default() -> Self {
        Self::paper_sinusoid()
    }
}

impl Trajectory {
    /// Eq. (8): `x_M^d = 0.2 sin(0.5 pi t) + 0.3` m.
    pub fn paper_sinusoid() -> Self {
        Self::Sinusoid {
            amplitude_m: 0.2,
            offset_m: 0.3,
            angular_frequency_rad_s: 0.5 * PI,
        }
    }

    /// docs/model.md, experiments: 100 mm <-> 500 mm, half-cosine moves of 2 s, rests of 3 s.
    pub fn paper_start_stop() -> Self {
        Self::StartStop {
            low_m: 0.1,
            high_m: 0.5,
            move_s: 2.0,
            rest_s: 3.0,
        }
    }

    /// Desired object position at time `t_s` (m); its `sin` and `cos` are
    /// the project's own ([`hmc_lanes::trig`]), the same bits on every host.
    #[inline]
    pub fn position_m(&self, t_s: f64) -> f64 {
        match *self {
            Self::Sinusoid {
                amplitude_m,
                offset_m,
                angular_frequency_rad_s,
            } => offset_m + amplitude_m * sin(angular_frequency_rad_s * t_s),
            Self::StartStop {
                low_m,
                high_m,
                move_s,
                rest_s,
            } => {
                let period = move_s + rest_s;
                let index = (t_s / period).floor().max(0.0);
                let in_move = t_s - index * period;
                let upward = (index as u64).is_multiple_of(2);
                let (from, to) = if upward {
                    (low_m, high_m)
                } else {
                    (high_m, low_m)
                };
                let progress = if in_move >= move_s {
                    1.0
                } else {
                    0.5 * (1.0 - cos(PI * in_move / move_s))
                };
                from + (to - from) * progress
            }
        }
    }

    /// Whether the path stands still at time `t_s` (a rest of the start-stop
    /// path; the sinusoid never rests).
    pub fn at_rest(&self, t_s: f64) -> bool {
        match *self {
            Self::Sinusoid { .. } => false,
            Self::StartStop { move_s, rest_s, .. } => {
                let period = move_s + rest_s;
                let index = (t_s / period).floor().max(0.0);
                t_s - index * period >= move_s
            }
        }
    }

    /// [`Trajectory::position_m`] at every time of `times_s`, in place (s in,
    /// m out): the same bits, in loops the compiler vectorizes.
    #[inline]
    pub fn positions_m(&self, times_s: &mut [f64]) {
        match *self {
            Self::Sinusoid {
                amplitude_m,
                offset_m,
                angular_frequency_rad_s,
            } => {
                times_s
                    .iter_mut()
                    .for_each(|t| *t *= angular_frequency_rad_s);
                sin_all_widest(times_s);
                times_s
                    .iter_mut()
                    .for_each(|s| *s = offset_m + amplitude_m * *s);
            }
            Self::StartStop { .. } => times_s.iter_mut().for_each(|t| *t = self.position_m(*t)),
        }
    }

    /// Lowest and highest position the path ever reaches (m).
    pub fn range_m(&self) -> (f64, f64) {
        match *self {
            Self::Sinusoid {
                amplitude_m,
                offset_m,
                ..
            } => (offset_m - amplitude_m.abs(), offset_m + amplitude_m.abs()),
            Self::StartStop { low_m, high_m, .. } => (low_m.min(high_m), low_m.max(high_m)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sinusoid_is_eq_8() {
        let path = Trajectory::paper_sinusoid();
        assert!((path.position_m(0.0) - 0.3).abs() < 1e-12);
        assert!((path.position_m(1.0) - 0.5).abs() < 1e-12);
        assert!((path.position_m(3.0) - 0.1).abs() < 1e-12);
        let (low, high) = path.range_m();
        assert!((low - 0.1).abs() < 1e-12 && (high - 0.5).abs() < 1e-12);
    }

    #[test]
    fn start_stop_moves_then_rests() {
        let path = Trajectory::paper_start_stop();
        // At rest exactly where the position does not change.
        for k in 0..6000 {
            let t = f64::from(k) * 0.01 + 0.003;
            let still = path.position_m(t) == path.position_m(t + 0.005);
            assert_eq!(path.at_rest(t), still, "t = {t}");
        }
        for (t, rest) in [
            (0.0, false),
            (1.99, false),
            (2.0, true),
            (4.99, true),
            (5.0, false),
        ] {
            assert_eq!(path.at_rest(t), rest, "t = {t}");
        }
        assert!(!Trajectory::paper_sinusoid().at_rest(1.0));
        assert!((path.position_m(0.0) - 0.1).abs() < 1e-12);
        assert!((path.position_m(1.0) - 0.3).abs() < 1e-12);
        for t in [2.0, 3.0, 4.99] {
            assert!((path.position_m(t) - 0.5).abs() < 1e-12, "t = {t}");
        }
        assert!((path.position_m(6.0) - 0.3).abs() < 1e-12);
        assert!((path.position_m(8.0) - 0.1).abs() < 1e-12);
        // Three moves start within the first 15 s: at 0, 5 and 10 s.
        assert!((path.position_m(11.0) - 0.3).abs() < 1e-12);
        // Peak speed equals eq. 8's 0.1 pi m/s.
        let speed = (path.position_m(1.0005) - path.position_m(0.9995)) / 1e-3;
        assert!((speed - 0.1 * PI).abs() < 1e-6, "speed {speed}");
    }

    #[test]
    fn positions_are_position_at_each_time() {
        for path in [Trajectory::paper_sinusoid(), Trajectory::paper_start_stop()] {
            let times: Vec<f64> = (0..5000).map(|k| k as f64 * 0.0237).collect();
            let each: Vec<u64> = times
                .iter()
                .map(|&t| path.position_m(t).to_bits())
                .collect();
            let mut all = times.clone();
            path.positions_m(&mut all);
            let all: Vec<u64> = all.iter().map(|x| x.to_bits()).collect();
            assert_eq!(all, each, "{path:?}");
        }
    }
}
