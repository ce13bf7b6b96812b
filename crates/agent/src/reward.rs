//! The evaluation function of paper eq. (6).

use hmc_lanes::Lane;

/// Reinforcement `r` in `[0, 1]` for a measured interaction force (N), eq. (6):
/// piecewise linear in `|F|`, continuous at 10, 50 and 100 N.
pub fn reward(force_n: f64) -> f64 {
    reward_lanes(force_n)
}

/// [`reward`] in every lane.
#[inline(always)]
pub fn reward_lanes<L: Lane>(force_n: L) -> L {
    let f = force_n.abs();
    let piece = |slope: f64, at_zero: f64| f * slope + at_zero;
    L::select(
        f.lt(L::splat(10.0)),
        piece(-0.05, 1.0),
        L::select(
            f.lt(L::splat(50.0)),
            piece(-0.0075, 0.575),
            L::select(f.lt(L::splat(100.0)), piece(-0.004, 0.4), L::splat(0.0)),
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::reward;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn values_at_and_around_each_breakpoint() {
        assert!(close(reward(0.0), 1.0));
        assert!(close(reward(5.0), 0.75));
        assert!(close(reward(-5.0), 0.75), "sign of F is ignored");
        // 10 N: both branches give 0.5.
        assert!((reward(10.0 - 1e-9) - 0.5).abs() < 1e-9);
        assert!(close(reward(10.0), 0.5));
        assert!(close(reward(20.0), 0.425));
        // 50 N: both branches give 0.2.
        assert!((reward(50.0 - 1e-9) - 0.2).abs() < 1e-9);
        assert!(close(reward(50.0), 0.2));
        assert!(close(reward(75.0), 0.1));
        // 100 N and beyond: nothing.
        assert!(reward(100.0 - 1e-9).abs() < 1e-9);
        assert_eq!(reward(100.0), 0.0);
        assert_eq!(reward(1e6), 0.0);
    }

    #[test]
    fn slopes_of_each_branch() {
        let slope = |a: f64, b: f64| (reward(b) - reward(a)) / (b - a);
        assert!(close(slope(1.0, 2.0), -0.05));
        assert!(close(slope(11.0, 12.0), -0.0075));
        assert!(close(slope(60.0, 61.0), -0.004));
        assert!(close(slope(101.0, 102.0), 0.0));
    }

    #[test]
    fn monotone_and_bounded() {
        let mut last = reward(0.0);
        for i in 1..2000 {
            let r = reward(i as f64 * 0.1);
            assert!((0.0..=1.0).contains(&r));
            assert!(r <= last + 1e-15);
            last = r;
        }
    }
}
