//! `hmc bench`: the simulator's speed, printed (a benchmark, not a test),
//! beside a plain scalar loop of the same model as the in-run reference.

use clap::Args;
use hmc::cli::ConfigArgs;
use hmc_experiments::batch::{plants_alone_in_lanes, run_batched, SimdUnit, LANES};
use hmc_experiments::experiments::{learning_throughout, run_trials};
use hmc_experiments::run_trial;
use hmc_plant::{Plant, PlantParams, Trajectory};
use std::time::Instant;

/// Arguments of `hmc bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Rounds of the single-trial measurements, each once per round (the best time and the median ratio are reported).
    #[arg(long, default_value_t = 10)]
    pub repeat: u32,
    /// Trials of the Monte Carlo measurement (0 skips it).
    #[arg(long, default_value_t = 500)]
    pub trials: u64,
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// The times (s) of every measurement in every round of [`in_rounds`].
struct Rounds<const N: usize>(Vec<[f64; N]>);

impl<const N: usize> Rounds<N> {
    /// The best time of measurement `i`.
    fn best(&self, i: usize) -> f64 {
        self.0
            .iter()
            .map(|round| round[i])
            .fold(f64::INFINITY, f64::min)
    }

    /// Measurement `i` against measurement 0: the median of the rounds'
    /// ratios, each of two runs a few tens of ms apart.
    fn ratio(&self, i: usize) -> f64 {
        let mut ratios: Vec<f64> = self.0.iter().map(|round| round[i] / round[0]).collect();
        ratios.sort_by(f64::total_cmp);
        let middle = ratios.len() / 2;
        if ratios.len() % 2 == 1 {
            ratios[middle]
        } else {
            0.5 * (ratios[middle - 1] + ratios[middle])
        }
    }
}

/// Runs every measurement once per round, `repeat` rounds. Side by side, the
/// measurements of a round see the machine at the same speed (a shared VM's
/// can swing by 1.5x within an hour, and by more from one second to the next).
fn in_rounds<const N: usize>(
    repeat: u32,
    mut runs: [&mut dyn FnMut() -> anyhow::Result<()>; N],
) -> anyhow::Result<Rounds<N>> {
    let mut rounds = Vec::new();
    for _ in 0..repeat.max(1) {
        let mut times = [0.0; N];
        for (run, time) in runs.iter_mut().zip(&mut times) {
            let started = Instant::now();
            run()?;
            *time = started.elapsed().as_secs_f64();
        }
        rounds.push(times);
    }
    Ok(Rounds(rounds))
}

/// CPU time this process has used so far, all threads (s): beside the wall
/// time, it tells a study slowed by its own work from one that waited for a
/// core.
fn cpu_time_s() -> f64 {
    use nix::sys::resource::{getrusage, UsageWho};
    use nix::sys::time::TimeValLike;
    getrusage(UsageWho::RUSAGE_SELF).map_or(f64::NAN, |usage| {
        (usage.user_time() + usage.system_time()).num_microseconds() as f64 * 1e-6
    })
}

/// The desired path as plain code writes it: the sinusoid with the standard
/// library's `sin` (the plant uses the project's own, [`hmc_lanes::trig`]);
/// another path as the plant computes it.
fn plain_path(path: &Trajectory) -> impl Fn(f64) -> f64 + '_ {
    move |t| match *path {
        Trajectory::Sinusoid {
            amplitude_m,
            offset_m,
            angular_frequency_rad_s,
        } => offset_m + amplitude_m * (angular_frequency_rad_s * t).sin(),
        _ => path.position_m(t),
    }
}

/// The plant alone, written as plainly as possible: the 14 states in locals
/// of one array, the model inline, RK4, no corrections, no checks. The
/// reference the plant's cost is measured against; returns the final state.
fn plain_plant(p: &PlantParams, path: &Trajectory, steps: u64) -> [f64; 14] {
    let desired = plain_path(path);
    let a = &p.actuator;
    let o = &p.object;
    let omega = 2.0 * std::f64::consts::PI * a.valve_natural_frequency_hz;
    let orifice = a.flow_gain_m2_per_m * (2.0 / a.fluid_density_kg_per_m3).sqrt();
    let half = 0.5 * o.length_m;
    let (ps, pr, stroke) = (a.supply_pressure_pa, a.return_pressure_pa, a.stroke_m);
    let f = |s: &[f64; 14], xd: f64| -> [f64; 14] {
        let f1 = o.stiffness_n_per_m * (s[0] - s[12] + half) + o.damping_n_s_per_m * (s[1] - s[13]);
        let f2 = o.stiffness_n_per_m * (s[12] + half - (p.mount_distance_m - s[6]))
            + o.damping_n_s_per_m * (s[13] + s[7]);
        let commands = [xd - half, p.mount_distance_m - xd - half];
        let mut d = [0.0; 14];
        for (i, load) in [f1, f2].into_iter().enumerate() {
            let k = 6 * i;
            let (y, v, p1, p2, xv, vv) = (s[k], s[k + 1], s[k + 2], s[k + 3], s[k + 4], s[k + 5]);
            let root = |x: f64| if x >= 0.0 { x.sqrt() } else { -(-x).sqrt() };
            let (q1, q2) = if xv >= 0.0 {
                (orifice * xv * root(ps - p1), orifice * xv * root(p2 - pr))
            } else {
                (orifice * xv * root(p1 - pr), orifice * xv * root(ps - p2))
            };
            let stop = if y < 0.0 {
                (-p.end_stop.stiffness_n_per_m * y - p.end_stop.damping_n_s_per_m * v).max(0.0)
            } else if y > stroke {
                (-p.end_stop.stiffness_n_per_m * (y - stroke) - p.end_stop.damping_n_s_per_m * v)
                    .min(0.0)
            } else {
                0.0
            };
            d[k] = v;
            d[k + 1] =
                (-a.damping_n_s_per_m * v + a.piston_area_m2 * p1 - a.annulus_area_m2 * p2 - load
                    + stop)
                    / a.mass_kg;
            d[k + 2] = a.bulk_modulus_pa / (a.piston_area_m2 * y + a.line_volume_m3)
                * (q1 - a.piston_area_m2 * v);
            d[k + 3] = a.bulk_modulus_pa / (a.annulus_area_m2 * (stroke - y) + a.line_volume_m3)
                * (-q2 + a.annulus_area_m2 * v);
            d[k + 4] = vv;
            d[k + 5] = -omega * omega * xv - 2.0 * a.valve_damping_ratio * omega * vv
                + a.position_gain_v_per_m
                    * a.spool_gain_m_per_v
                    * omega
                    * omega
                    * (commands[i] - y);
        }
        d[12] = s[13];
        d[13] = (f1 - f2) / o.mass_kg;
        d
    };
    let x0 = desired(0.0);
    let p1 = ps * a.annulus_area_m2 / (a.piston_area_m2 + a.annulus_area_m2);
    let p2 = p1 * a.piston_area_m2 / a.annulus_area_m2;
    let (y1, y2) = (x0 - half, p.mount_distance_m - x0 - half);
    let mut s = [
        y1, 0.0, p1, p2, 0.0, 0.0, y2, 0.0, p1, p2, 0.0, 0.0, x0, 0.0,
    ];
    let h = p.dt_s;
    let add = |s: &[f64; 14], k: &[f64; 14], c: f64| std::array::from_fn(|i| s[i] + c * k[i]);
    for step in 0..steps {
        let t = step as f64 * h;
        let k1 = f(&s, desired(t));
        let mid = desired(t + 0.5 * h);
        let k2 = f(&add(&s, &k1, 0.5 * h), mid);
        let k3 = f(&add(&s, &k2, 0.5 * h), mid);
        let k4 = f(&add(&s, &k3, h), desired(t + h));
        s = std::array::from_fn(|i| s[i] + h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]));
    }
    s
}

/// Runs `hmc bench`.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    args.config.refuse_zenoh_file("hmc bench")?;
    let config = learning_throughout(&args.config.load()?);
    let ticks = config.trial.ticks(config.plant.control_rate_hz);
    let steps = ticks * u64::from(config.plant.steps_per_tick().unwrap_or(1));
    let per_trial = |seconds: f64| {
        format!(
            "{:.1} ms per {} s trial ({:.0} ns per RK4 step)",
            seconds * 1e3,
            config.trial.duration_s,
            seconds / steps as f64 * 1e9
        )
    };

    let seeds: Vec<u64> = (0..LANES as u64).collect();
    let rounds = in_rounds(
        args.repeat,
        [
            &mut || {
                let steps = std::hint::black_box(steps);
                std::hint::black_box(plain_plant(&config.plant, &config.trajectory, steps));
                Ok(())
            },
            &mut || {
                let mut plant = Plant::new(&config.plant, config.trajectory.clone())?;
                for _ in 0..ticks {
                    plant.advance_tick([0.0, 0.0])?;
                }
                Ok(())
            },
            &mut || {
                std::hint::black_box(run_trial(&config, |_| {}).ok());
                Ok(())
            },
            &mut || {
                std::hint::black_box(plants_alone_in_lanes(&config)?);
                Ok(())
            },
            &mut || {
                std::hint::black_box(run_batched(&config, &seeds));
                Ok(())
            },
        ],
    )?;
    // Each figure: its best time, and its ratio to the reference as the
    // median of the rounds' ratios (best against best beside it).
    let against = |i: usize, per: f64| {
        format!(
            "{:.2}x the reference (best against best: {:.2}x)",
            rounds.ratio(i) / per,
            rounds.best(i) / per / rounds.best(0)
        )
    };
    let lanes = LANES as f64;
    hmc::outln!(
        "plain scalar reference (plant alone): {}",
        per_trial(rounds.best(0))
    )?;
    hmc::outln!(
        "plant alone: {}; {}",
        per_trial(rounds.best(1)),
        against(1, 1.0)
    )?;
    hmc::outln!(
        "learning trial: {:.1} ms per {} s trial (plant and both RLNNs, {ticks} ticks); {}",
        rounds.best(2) * 1e3,
        config.trial.duration_s,
        against(2, 1.0)
    )?;
    let unit = SimdUnit::detect().name();
    hmc::outln!(
        "plant alone, batched ({LANES} lanes, {unit}): {:.1} ms per trial; {}",
        rounds.best(3) / lanes * 1e3,
        against(3, lanes)
    )?;
    hmc::outln!(
        "learning trial, batched ({LANES} lanes, {unit}): {:.1} ms per trial; {}",
        rounds.best(4) / lanes * 1e3,
        against(4, lanes)
    )?;

    if args.trials > 0 {
        let (started, cpu) = (Instant::now(), cpu_time_s());
        let outcomes = run_trials(&config, 0..args.trials, &|_| {});
        let (wall, cpu) = (started.elapsed().as_secs_f64(), cpu_time_s() - cpu);
        hmc::outln!(
            "monte carlo: {} trials in {wall:.2} s on {} threads ({:.1} ms per trial per thread; \
             {:.1} ms of CPU per trial; {} stopped)",
            args.trials,
            rayon::current_num_threads(),
            wall * 1e3 * rayon::current_num_threads() as f64 / args.trials as f64,
            cpu * 1e3 / args.trials as f64,
            outcomes.iter().filter(|o| o.result.is_err()).count()
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::plain_plant;
    use hmc_config::Config;
    use hmc_plant::Plant;

    /// The reference computes the plant's trial (so the ratio compares the same
    /// work): over 1 s without corrections, every state agrees to 1e-9 relative
    /// (the path's `sin` differs in its last bits), and the state has moved.
    #[test]
    fn the_plain_reference_computes_what_the_plant_computes() {
        let config = Config::paper();
        let plain = plain_plant(&config.plant, &config.trajectory, 1000);
        let mut plant = Plant::new(&config.plant, config.trajectory.clone()).unwrap();
        let start = *plant.state();
        for _ in 0..100 {
            plant.advance_tick([0.0; 2]).unwrap();
        }
        let state = plant.state();
        for (i, (ours, theirs)) in state.iter().zip(&plain).enumerate() {
            let scale = ours.abs().max(theirs.abs());
            assert!(
                (ours - theirs).abs() <= 1e-9 * scale,
                "state {i}: plant {ours:e}, reference {theirs:e}"
            );
        }
        let moved = state.iter().zip(&start).filter(|(a, b)| a != b).count();
        assert!(moved >= 12, "{moved} of 14 states moved");
    }
}
