//! Physical parameters of the plant: Table I (actuators), Table II (object), the
//! mount distance, the end stops of the stroke and the integration timing.
//!
//! Every struct deserializes with paper defaults for missing keys and rejects
//! unknown keys, so that one TOML file (or none) configures the plant.

use serde::{Deserialize, Serialize};

/// One servo-valve controlled hydraulic actuator (paper Table I). Both actuators
/// share these values, as in the paper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActuatorParams {
    /// Supply pressure `Ps` (Pa).
    pub supply_pressure_pa: f64,
    /// Return pressure `Pr` (Pa).
    pub return_pressure_pa: f64,
    /// Total mass of piston and rod `m` (kg).
    pub mass_kg: f64,
    /// Viscous damping coefficient `b` (N s/m).
    pub damping_n_s_per_m: f64,
    /// Actuator stroke `L` (m).
    pub stroke_m: f64,
    /// Piston area `A1` (m^2).
    pub piston_area_m2: f64,
    /// Piston annulus area `A2` (m^2).
    pub annulus_area_m2: f64,
    /// Volume of the connecting lines `V` (m^3).
    pub line_volume_m3: f64,
    /// Valve flow gain `Kf` (m^2/m).
    pub flow_gain_m2_per_m: f64,
    /// Valve spool position gain `kv` (m/V).
    pub spool_gain_m_per_v: f64,
    /// Valve natural frequency (Hz); the model uses `omega_v = 2 pi f`.
    pub valve_natural_frequency_hz: f64,
    /// Valve damping ratio `zeta_v`.
    pub valve_damping_ratio: f64,
    /// Density of the hydraulic fluid `rho` (kg/m^3).
    pub fluid_density_kg_per_m3: f64,
    /// Bulk modulus of the hydraulic fluid `beta` (Pa).
    pub bulk_modulus_pa: f64,
    /// Closed-loop proportional position gain `Kp` (V/m).
    pub position_gain_v_per_m: f64,
}

impl Default for ActuatorParams {
    fn default() -> Self {
        Self {
            supply_pressure_pa: 6.9e6,
            return_pressure_pa: 0.0,
            mass_kg: 10.0,
            damping_n_s_per_m: 350.0,
            stroke_m: 0.6096,
            piston_area_m2: 1.14e-3,
            annulus_area_m2: 6.33e-4,
            line_volume_m3: 4.15e-5,
            flow_gain_m2_per_m: 0.01245,
            spool_gain_m_per_v: 4.06e-5,
            valve_natural_frequency_hz: 150.0,
            valve_damping_ratio: 0.5,
            fluid_density_kg_per_m3: 847.0,
            bulk_modulus_pa: 689e6,
            position_gain_v_per_m: 250.0,
        }
    }
}

/// The manipulated object: a lumped mass joined to each end effector by a
/// spring/damper pair (paper Table II).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObjectParams {
    /// Mass `M` (kg).
    pub mass_kg: f64,
    /// Contact stiffness `k` (N/m).
    pub stiffness_n_per_m: f64,
    /// Contact damping `d` (N s/m).
    pub damping_n_s_per_m: f64,
    /// Length `l` (m).
    pub length_m: f64,
}

impl Default for ObjectParams {
    fn default() -> Self {
        Self {
            mass_kg: 0.296,
            stiffness_n_per_m: 3002.0,
            damping_n_s_per_m: 47.0,
            length_m: 0.120,
        }
    }
}

/// Physical end stops of the stroke: a stiff, damped, push-only contact at
/// `y = 0` and `y = L` (not in the paper; docs/model.md, plant details).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EndStopParams {
    /// Contact stiffness (N/m). 1e7 keeps RK4 at 1 ms stable with the 10 kg piston.
    pub stiffness_n_per_m: f64,
    /// Contact damping (N s/m).
    pub damping_n_s_per_m: f64,
}

impl Default for EndStopParams {
    fn default() -> Self {
        Self {
            stiffness_n_per_m: 1e7,
            damping_n_s_per_m: 1e4,
        }
    }
}

/// Everything the plant needs: both actuators, the object, the geometry and timing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantParams {
    /// Distance `D` between the two actuator mounts (m).
    pub mount_distance_m: f64,
    /// Integration step of the fourth-order Runge-Kutta scheme (s).
    pub dt_s: f64,
    /// Rate of the learning controllers (Hz); a correction is held between ticks.
    pub control_rate_hz: f64,
    /// Parameters shared by both actuators.
    pub actuator: ActuatorParams,
    /// The manipulated object.
    pub object: ObjectParams,
    /// End stops of the stroke.
    pub end_stop: EndStopParams,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            mount_distance_m: 0.6,
            dt_s: 1e-3,
            control_rate_hz: 100.0,
            actuator: ActuatorParams::default(),
            object: ObjectParams::default(),
            end_stop: EndStopParams::default(),
        }
    }
}

impl PlantParams {
    /// Number of integration steps in one control period, if `dt_s` divides it
    /// (within 1e-6 of a whole number of steps).
    pub fn steps_per_tick(&self) -> Option<u32> {
        let steps = 1.0 / (self.control_rate_hz * self.dt_s);
        let rounded = steps.round();
        (steps.is_finite() && rounded >= 1.0 && (steps - rounded).abs() < 1e-6)
            .then_some(rounded as u32)
    }
}
