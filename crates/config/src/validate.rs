//! Range checks of a [`Config`] whose types are already right.

use crate::{Config, ConfigError};

fn invalid(key: &str, expected: &str, found: impl std::fmt::Display) -> ConfigError {
    ConfigError::Invalid {
        key: key.to_string(),
        expected: expected.to_string(),
        found: found.to_string(),
    }
}

fn positive(key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, "a finite number > 0", value))
    }
}

fn non_negative(key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(invalid(key, "a finite number >= 0", value))
    }
}

fn finite(key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(invalid(key, "a finite number", value))
    }
}

impl Config {
    /// Checks every value that has the right type but could not be meant: see
    /// the error's key for what was expected.
    pub fn validate(&self) -> Result<(), ConfigError> {
        config(self)
    }
}

/// Validates every section of `c`.
fn config(c: &Config) -> Result<(), ConfigError> {
    let p = &c.plant;
    positive("plant.dt_s", p.dt_s)?;
    positive("plant.control_rate_hz", p.control_rate_hz)?;
    if p.steps_per_tick().is_none() {
        return Err(invalid(
            "plant.control_rate_hz",
            &format!(
                "a rate whose period is a whole number of dt_s = {} s steps",
                p.dt_s
            ),
            p.control_rate_hz,
        ));
    }
    positive("plant.mount_distance_m", p.mount_distance_m)?;

    let a = &p.actuator;
    for (key, value) in [
        ("plant.actuator.supply_pressure_pa", a.supply_pressure_pa),
        ("plant.actuator.mass_kg", a.mass_kg),
        ("plant.actuator.stroke_m", a.stroke_m),
        ("plant.actuator.piston_area_m2", a.piston_area_m2),
        ("plant.actuator.annulus_area_m2", a.annulus_area_m2),
        ("plant.actuator.line_volume_m3", a.line_volume_m3),
        ("plant.actuator.flow_gain_m2_per_m", a.flow_gain_m2_per_m),
        ("plant.actuator.spool_gain_m_per_v", a.spool_gain_m_per_v),
        (
            "plant.actuator.valve_natural_frequency_hz",
            a.valve_natural_frequency_hz,
        ),
        ("plant.actuator.valve_damping_ratio", a.valve_damping_ratio),
        (
            "plant.actuator.fluid_density_kg_per_m3",
            a.fluid_density_kg_per_m3,
        ),
        ("plant.actuator.bulk_modulus_pa", a.bulk_modulus_pa),
        (
            "plant.actuator.position_gain_v_per_m",
            a.position_gain_v_per_m,
        ),
    ] {
        positive(key, value)?;
    }
    non_negative("plant.actuator.damping_n_s_per_m", a.damping_n_s_per_m)?;
    non_negative("plant.actuator.return_pressure_pa", a.return_pressure_pa)?;
    if a.return_pressure_pa >= a.supply_pressure_pa {
        return Err(invalid(
            "plant.actuator.return_pressure_pa",
            &format!("less than the supply pressure {} Pa", a.supply_pressure_pa),
            a.return_pressure_pa,
        ));
    }

    let o = &p.object;
    positive("plant.object.mass_kg", o.mass_kg)?;
    positive("plant.object.stiffness_n_per_m", o.stiffness_n_per_m)?;
    non_negative("plant.object.damping_n_s_per_m", o.damping_n_s_per_m)?;
    positive("plant.object.length_m", o.length_m)?;
    if o.length_m >= p.mount_distance_m {
        return Err(invalid(
            "plant.object.length_m",
            &format!("shorter than the mount distance {} m", p.mount_distance_m),
            o.length_m,
        ));
    }
    positive(
        "plant.end_stop.stiffness_n_per_m",
        p.end_stop.stiffness_n_per_m,
    )?;
    non_negative(
        "plant.end_stop.damping_n_s_per_m",
        p.end_stop.damping_n_s_per_m,
    )?;

    rk4_step(c)?;
    trajectory(c)?;
    agent(c)?;
    trial(c)?;
    safety(c)
}

/// The `[safety]` limits and the `[faults]`.
fn safety(c: &Config) -> Result<(), ConfigError> {
    if let Some((key, expected)) = c.safety.invalid() {
        let found = toml::Value::try_from(&c.safety)
            .ok()
            .and_then(|t| t.get(key).map(ToString::to_string))
            .unwrap_or_default();
        return Err(invalid(&format!("safety.{key}"), expected, found));
    }
    if let Some((key, expected)) = c.faults.invalid(c.agent.dx_max_mm) {
        let found = toml::Value::try_from(&c.faults)
            .ok()
            .and_then(|t| {
                let (fault, field) = key.split_once('.')?;
                t.get(fault)?.get(field).map(ToString::to_string)
            })
            .unwrap_or_default();
        return Err(invalid(&format!("faults.{key}"), &expected, found));
    }
    Ok(())
}

/// `|R(z)|` of the classical Runge-Kutta scheme, `R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24`,
/// for complex `z = re + i im`: a mode `exp(lambda t)` stays bounded over a step `h`
/// when `|R(h lambda)| <= 1`.
fn rk4_gain(re: f64, im: f64) -> f64 {
    let (mut pr, mut pi) = (1.0, 0.0); // z^n / n!
    let (mut sr, mut si) = (1.0, 0.0);
    for n in 1..=4 {
        let (r, i) = (pr * re - pi * im, pr * im + pi * re);
        (pr, pi) = (r / f64::from(n), i / f64::from(n));
        sr += pr;
        si += pi;
    }
    sr.hypot(si)
}

/// The object against the pistons (both contacts: stiffness `2k`, damping `2d`,
/// reduced mass from `1/M + 1/(2m)`) must be a mode the RK4 step keeps
/// bounded; a large `d/M` is what breaks it (`2d/M` near 2.8 per step).
fn rk4_step(c: &Config) -> Result<(), ConfigError> {
    let (o, a, h) = (&c.plant.object, &c.plant.actuator, c.plant.dt_s);
    let inverse_mass = 1.0 / o.mass_kg + 1.0 / (2.0 * a.mass_kg);
    let damping = 2.0 * o.damping_n_s_per_m * inverse_mass; // r'' + damping r' + stiffness r = 0
    let stiffness = 2.0 * o.stiffness_n_per_m * inverse_mass;
    let discriminant = damping * damping / 4.0 - stiffness;
    let roots = if discriminant >= 0.0 {
        let root = discriminant.sqrt();
        [(-damping / 2.0 - root, 0.0), (-damping / 2.0 + root, 0.0)]
    } else {
        let root = (-discriminant).sqrt();
        [(-damping / 2.0, root), (-damping / 2.0, -root)]
    };
    let worst = roots
        .iter()
        .map(|&(re, im)| rk4_gain(re * h, im * h))
        .fold(0.0, f64::max);
    if worst > 1.0 {
        return Err(invalid(
            "plant.object.damping_n_s_per_m",
            &format!(
                "a contact the {h}-s RK4 step can integrate (with mass_kg = {} and \
                 stiffness_n_per_m = {} the object's fastest mode grows by {worst:.3} per step): \
                 lower the damping or the stiffness, raise the mass, or shorten plant.dt_s",
                o.mass_kg, o.stiffness_n_per_m
            ),
            o.damping_n_s_per_m,
        ));
    }
    Ok(())
}

/// The path, plus the correction envelope, must fit in both actuators' strokes.
fn trajectory(c: &Config) -> Result<(), ConfigError> {
    use hmc_plant::Trajectory;
    match c.trajectory {
        Trajectory::Sinusoid {
            amplitude_m,
            offset_m,
            angular_frequency_rad_s,
        } => {
            finite("trajectory.amplitude_m", amplitude_m)?;
            finite("trajectory.offset_m", offset_m)?;
            finite(
                "trajectory.angular_frequency_rad_s",
                angular_frequency_rad_s,
            )?;
        }
        Trajectory::StartStop {
            low_m,
            high_m,
            move_s,
            rest_s,
        } => {
            finite("trajectory.low_m", low_m)?;
            finite("trajectory.high_m", high_m)?;
            positive("trajectory.move_s", move_s)?;
            non_negative("trajectory.rest_s", rest_s)?;
        }
    }
    let p = &c.plant;
    let half = 0.5 * p.object.length_m;
    let envelope_m = c.agent.dx_max_mm * 1e-3;
    let (low, high) = c.trajectory.range_m();
    // Extensions: y1 = x - l/2 (+dx), y2 = D - x - l/2 (+dx).
    let needed_low = (low - half).min(p.mount_distance_m - high - half) - envelope_m;
    let needed_high = (high - half).max(p.mount_distance_m - low - half) + envelope_m;
    if needed_low < 0.0 {
        return Err(invalid(
            "trajectory",
            &format!(
                "a path whose actuator extensions stay >= 0 (with the {} mm envelope); \
                 it needs {:.4} m",
                c.agent.dx_max_mm, needed_low
            ),
            format!("a path over [{low}, {high}] m"),
        ));
    }
    if needed_high > p.actuator.stroke_m {
        return Err(invalid(
            "plant.actuator.stroke_m",
            &format!(
                "a stroke of at least {needed_high:.4} m: the path over [{low}, {high}] m \
                 with the {} mm envelope needs it",
                c.agent.dx_max_mm
            ),
            p.actuator.stroke_m,
        ));
    }
    Ok(())
}

fn agent(c: &Config) -> Result<(), ConfigError> {
    let a = &c.agent;
    if !(1..=1024).contains(&a.hidden_units) {
        return Err(invalid(
            "agent.hidden_units",
            "a whole number from 1 to 1024",
            a.hidden_units,
        ));
    }
    non_negative("agent.control_output_rate", a.control_output_rate)?;
    non_negative("agent.control_hidden_rate", a.control_hidden_rate)?;
    non_negative("agent.estimator_rate", a.estimator_rate)?;
    positive("agent.input_scale", a.input_scale)?;
    positive("agent.dx_max_mm", a.dx_max_mm)?;
    non_negative("agent.initial_weight_bound", a.initial_weight_bound)?;
    Ok(())
}

fn trial(c: &Config) -> Result<(), ConfigError> {
    let t = &c.trial;
    positive("trial.duration_s", t.duration_s)?;
    positive("trial.metrics_window_s", t.metrics_window_s)?;
    if t.metrics_window_s > t.duration_s {
        return Err(invalid(
            "trial.metrics_window_s",
            &format!("at most the duration {} s", t.duration_s),
            t.metrics_window_s,
        ));
    }
    let period = 1.0 / c.plant.control_rate_hz;
    let ticks = t.duration_s * c.plant.control_rate_hz;
    if (ticks - ticks.round()).abs() > 1e-6 || ticks.round() < 1.0 {
        return Err(invalid(
            "trial.duration_s",
            &format!("a whole number (at least 1) of control periods of {period} s"),
            t.duration_s,
        ));
    }
    if t.metrics_window_s * c.plant.control_rate_hz < 1.0 - 1e-9 {
        return Err(invalid(
            "trial.metrics_window_s",
            &format!("at least one control period ({period} s): the metrics need a sample"),
            t.metrics_window_s,
        ));
    }
    let Some(first) = t.phases.first() else {
        return Err(invalid("trial.phases", "at least one phase", "[]"));
    };
    if first.start_s != 0.0 {
        return Err(invalid(
            "trial.phases[0].start_s",
            "0 (the first phase starts the trial)",
            first.start_s,
        ));
    }
    for (i, pair) in t.phases.windows(2).enumerate() {
        finite(&format!("trial.phases[{}].start_s", i + 1), pair[1].start_s)?;
        if pair[1].start_s <= pair[0].start_s {
            return Err(invalid(
                &format!("trial.phases[{}].start_s", i + 1),
                &format!("later than the previous phase's {} s", pair[0].start_s),
                pair[1].start_s,
            ));
        }
    }
    if let Some(change) = &t.object_change {
        object_change(c, change)?;
    }
    Ok(())
}

/// The change must fall inside the trial and give a possible object (the same
/// ranges as `plant.object`).
fn object_change(c: &Config, change: &crate::ObjectChange) -> Result<(), ConfigError> {
    let t = &c.trial;
    let rate = c.plant.control_rate_hz;
    non_negative("trial.object_change.at_s", change.at_s)?;
    if change.tick(rate) >= t.ticks(rate) {
        return Err(invalid(
            "trial.object_change.at_s",
            &format!(
                "a time within the trial, before its last control tick ({} s)",
                t.duration_s - 1.0 / rate
            ),
            change.at_s,
        ));
    }
    if let Some(mass) = change.mass_kg {
        positive("trial.object_change.mass_kg", mass)?;
    }
    if let Some(stiffness) = change.stiffness_n_per_m {
        positive("trial.object_change.stiffness_n_per_m", stiffness)?;
    }
    if let Some(damping) = change.damping_n_s_per_m {
        non_negative("trial.object_change.damping_n_s_per_m", damping)?;
    }
    if change.mass_kg.is_none()
        && change.stiffness_n_per_m.is_none()
        && change.damping_n_s_per_m.is_none()
    {
        return Err(invalid(
            "trial.object_change",
            "at least one of mass_kg, stiffness_n_per_m, damping_n_s_per_m",
            "none",
        ));
    }
    Ok(())
}
