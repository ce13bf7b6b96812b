//! Round trips and refusals of the wire format.

use super::*;

fn sample() -> ForceSample {
    ForceSample {
        header: Header::new(42, 7),
        time_s: 0.07,
        force_n: -3.25,
    }
}

#[test]
fn every_message_round_trips_exactly() {
    let f = sample();
    assert_eq!(ForceSample::decode(&f.encode()).unwrap(), f);
    let c = Correction {
        header: Header::new(1, 2),
        dx_mm: 0.1 + 0.2,
        mu_mm: f64::MIN_POSITIVE,
        sigma_mm: 0.5,
        reward: 0.9,
        reward_estimate: 0.8,
        clipped: true,
    };
    assert_eq!(Correction::decode(&c.encode()).unwrap(), c);
    let cmd = Command {
        header: Header::new(9, 0),
        kind: CommandKind::Start(RunSpec {
            config_toml: "[trial]\nseed = 3\n".into(),
            clock: Clock::Realtime,
            tick_timeout_ms: 500,
        }),
    };
    assert_eq!(Command::decode(&cmd.encode()).unwrap(), cmd);
    let status = Status {
        header: Header::new(9, 100),
        role: Role::Agent(2),
        kind: StatusKind::Failed {
            message: "boom".into(),
        },
    };
    assert_eq!(Status::decode(&status.encode()).unwrap(), status);
}

#[test]
fn other_versions_truncations_and_garbage_are_refused() {
    let mut bytes = sample().encode();
    bytes[0] = 2; // protocol version 2 (varint)
    assert!(matches!(
        ForceSample::decode(&bytes),
        Err(DecodeError::Version { found: 2, .. })
    ));
    let bytes = sample().encode();
    assert!(matches!(
        ForceSample::decode(&bytes[..bytes.len() - 1]),
        Err(DecodeError::Malformed { .. })
    ));
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(matches!(
        ForceSample::decode(&longer),
        Err(DecodeError::Malformed { .. })
    ));
    assert!(ForceSample::decode(&[]).is_err());
    assert!(Command::decode(&[1, 0, 0, 77]).is_err());
}

#[test]
fn keys_and_encodings() {
    let keys = Keys::new("lab/rig");
    assert_eq!(keys.force(1), "lab/rig/plant/force/1");
    assert_eq!(keys.correction(2), "lab/rig/agent/2/correction");
    assert_eq!(keys.status(Role::Agent(1)), "lab/rig/agent/1/status");
    assert_eq!(
        keys.role_of_alive("lab/rig/alive/agent/2"),
        Some(Role::Agent(2))
    );
    assert_eq!(keys.role_of_alive("lab/rig/alive/plant"), Some(Role::Plant));
    assert_eq!(keys.role_of_alive("other/alive/plant"), None);
    assert_eq!(
        ForceSample::encoding(),
        "application/x-postcard;hmc.ForceSample.v1"
    );
}
