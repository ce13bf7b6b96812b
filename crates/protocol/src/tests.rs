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
            agents: AgentStart::Continue,
        }),
    };
    assert_eq!(Command::decode(&cmd.encode()).unwrap(), cmd);
    let status = Status {
        header: Header::new(9, 100),
        role: Role::Agent(AgentId::Two),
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
    assert_eq!(keys.force(AgentId::One), "lab/rig/plant/force/1");
    assert_eq!(keys.correction(AgentId::Two), "lab/rig/agent/2/correction");
    assert_eq!(
        keys.status(Role::Agent(AgentId::One)),
        "lab/rig/agent/1/status"
    );
    assert_eq!(
        keys.role_of_alive("lab/rig/alive/agent/2"),
        Some(Role::Agent(AgentId::Two))
    );
    assert_eq!(keys.role_of_alive("lab/rig/alive/plant"), Some(Role::Plant));
    assert_eq!(keys.role_of_alive("other/alive/plant"), None);
    assert_eq!(
        ForceSample::encoding(),
        "application/x-postcard;hmc.ForceSample.v1"
    );
}

#[test]
fn payloads_decode_to_json_by_their_encoding() {
    let f = sample();
    let decoded = decode_json(&ForceSample::encoding(), &f.encode()).unwrap();
    assert_eq!(decoded.type_name, "ForceSample");
    assert_eq!(decoded.value["header"]["tick"], 7);
    assert_eq!(decoded.value["force_n"], -3.25);
    for (encoding, name) in [
        (ForceSample::encoding(), "ForceSample"),
        (Correction::encoding(), "Correction"),
        (PlantState::encoding(), "PlantState"),
        (Command::encoding(), "Command"),
        (Status::encoding(), "Status"),
    ] {
        assert_eq!(message_type_of(&encoding), Some(name));
    }
    assert_eq!(message_type_names().count(), 5);
    let status = Status {
        header: Header::new(9, 100),
        role: Role::Agent(AgentId::Two),
        kind: StatusKind::Ready,
    };
    let decoded = decode_json(&Status::encoding(), &status.encode()).unwrap();
    assert_eq!(decoded.value["role"]["Agent"], 2);
}

#[test]
fn unknown_encodings_and_bad_payloads_are_errors_not_panics() {
    let bytes = sample().encode();
    for encoding in [
        "",
        "zenoh/bytes",
        "application/json",
        "application/x-postcard",
        "application/x-postcard;hmc.Nothing.v1",
        "application/x-postcard;other.ForceSample.v1",
        "text/plain;hmc.ForceSample.v1",
    ] {
        assert!(
            matches!(
                decode_json(encoding, &bytes),
                Err(JsonDecodeError::UnknownEncoding(_))
            ),
            "{encoding}"
        );
        assert_eq!(message_type_of(encoding), None);
    }
    assert!(matches!(
        decode_json("application/x-postcard;hmc.ForceSample.v2", &bytes),
        Err(JsonDecodeError::Version { .. })
    ));
    assert!(matches!(
        decode_json(&ForceSample::encoding(), &bytes[..3]),
        Err(JsonDecodeError::Decode(DecodeError::Malformed { .. }))
    ));
    // A force payload announced as a command, and garbage of every short length.
    assert!(decode_json(&Command::encoding(), &bytes).is_err());
    for len in 0..64u8 {
        let garbage: Vec<u8> = (0..len).map(|i| i.wrapping_mul(37) ^ 0xA5).collect();
        for name in message_type_names() {
            let encoding = format!("application/x-postcard;hmc.{name}.v1");
            let _ = decode_json(&encoding, &garbage);
        }
    }
    // Non-finite floats become null rather than failing.
    let mut f = sample();
    f.force_n = f64::NAN;
    let decoded = decode_json(&ForceSample::encoding(), &f.encode()).unwrap();
    assert!(decoded.value["force_n"].is_null());
}

proptest::proptest! {
    /// Fuzzing the decoders: any bytes give a message or an error, never a panic.
    #[test]
    fn decoders_never_panic(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..512)) {
        let _ = ForceSample::decode(&bytes);
        let _ = Correction::decode(&bytes);
        let _ = PlantState::decode(&bytes);
        let _ = Command::decode(&bytes);
        let _ = Status::decode(&bytes);
    }

    /// Any payload that starts like a valid message but is cut or extended is refused.
    #[test]
    fn cut_or_extended_messages_are_refused(cut in 0usize..20, extra in proptest::collection::vec(proptest::prelude::any::<u8>(), 1..8)) {
        let bytes = sample().encode();
        let cut = cut.min(bytes.len() - 1);
        proptest::prop_assert!(ForceSample::decode(&bytes[..cut]).is_err());
        let mut longer = bytes.clone();
        longer.extend(extra);
        proptest::prop_assert!(ForceSample::decode(&longer).is_err());
    }
}
