//! Conversions between the libraries' types and the wire's (the protocol crate
//! owns its shapes and knows nothing of the plant or the agent): what the
//! processes send, and what a replay recomputes and compares, built once.

use hmc_agent::AgentOutput;
use hmc_plant::{Observation, SensorForces};
use hmc_protocol::{Applied, Correction, Header, PlantState};

/// The correction message of an agent's output.
pub fn correction(header: Header, output: &AgentOutput) -> Correction {
    Correction {
        header,
        dx_mm: output.dx_mm,
        mu_mm: output.mu_mm,
        sigma_mm: output.sigma_mm,
        reward: output.reward,
        reward_estimate: output.reward_estimate,
        clipped: output.clipped,
    }
}

/// An agent's output as its correction message carries it.
pub fn output(correction: &Correction) -> AgentOutput {
    AgentOutput {
        dx_mm: correction.dx_mm,
        mu_mm: correction.mu_mm,
        sigma_mm: correction.sigma_mm,
        reward: correction.reward,
        reward_estimate: correction.reward_estimate,
        clipped: correction.clipped,
    }
}

/// The state message of an observation.
pub fn plant_state(
    header: Header,
    observation: &Observation,
    end_stop_steps: u64,
    previous_tick: Applied,
) -> PlantState {
    PlantState {
        header,
        time_s: observation.time_s,
        desired_position_m: observation.desired_position_m,
        object_position_m: observation.object_position_m,
        object_velocity_m_s: observation.object_velocity_m_s,
        f1_n: observation.forces.f1_n,
        f2_n: observation.forces.f2_n,
        end_stop_steps,
        previous_tick,
    }
}

/// The observation a state message carries.
pub fn observation(state: &PlantState) -> Observation {
    Observation {
        tick: state.header.tick,
        time_s: state.time_s,
        desired_position_m: state.desired_position_m,
        object_position_m: state.object_position_m,
        object_velocity_m_s: state.object_velocity_m_s,
        forces: SensorForces {
            f1_n: state.f1_n,
            f2_n: state.f2_n,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hmc_protocol::SessionId;

    #[test]
    fn outputs_and_observations_survive_their_messages() {
        let output = AgentOutput {
            dx_mm: -1.25,
            mu_mm: 0.5,
            sigma_mm: 0.75,
            reward: 0.1,
            reward_estimate: 0.2,
            clipped: true,
        };
        let header = Header::new(SessionId(1), 2, 3);
        assert_eq!(self::output(&correction(header, &output)), output);
        let observation = Observation {
            tick: 3,
            time_s: 0.03,
            desired_position_m: 0.1,
            object_position_m: 0.09,
            object_velocity_m_s: -0.2,
            forces: SensorForces {
                f1_n: 1.0,
                f2_n: -1.0,
            },
        };
        let state = plant_state(header, &observation, 4, Applied::default());
        assert_eq!(self::observation(&state), observation);
    }
}
