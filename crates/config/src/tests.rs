//! Tests of loading, overriding and validating the configuration.

use super::*;

fn paper_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch/paper.toml")
}

fn load(overrides: &[&str]) -> Result<Config, ConfigError> {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Config::load(None, &overrides)
}

fn invalid_key(result: Result<Config, ConfigError>) -> String {
    match result {
        Err(ConfigError::Invalid { key, .. }) => key,
        other => panic!("expected an invalid value, got {other:?}"),
    }
}

#[test]
fn launch_file_equals_built_in_defaults() {
    let from_file = Config::load(Some(&paper_file()), &[]).unwrap();
    assert_eq!(from_file, Config::paper());
}

#[test]
fn overrides_reach_the_documented_keys() {
    let c = load(&[
        "plant.object.mass_kg=0.5",
        "plant.object.stiffness_n_per_m=4000",
        "plant.object.damping_n_s_per_m = 30",
        "plant.object.length_m=0.1",
        "plant.actuator.supply_pressure_pa=7e6",
        "plant.actuator.position_gain_v_per_m=300",
        "agent.hidden_units=4",
        "trial.phases=[{start_s = 0.0, mode = \"learning\"}]",
    ])
    .unwrap();
    assert_eq!(c.plant.object.mass_kg, 0.5);
    assert_eq!(c.plant.object.stiffness_n_per_m, 4000.0);
    assert_eq!(c.plant.object.damping_n_s_per_m, 30.0);
    assert_eq!(c.plant.object.length_m, 0.1);
    assert_eq!(c.plant.actuator.supply_pressure_pa, 7e6);
    assert_eq!(c.plant.actuator.position_gain_v_per_m, 300.0);
    assert_eq!(c.agent.hidden_units, 4);
    assert_eq!(c.trial.mode_at(50.0), Mode::Learning);
    // Untouched keys keep the paper's values.
    assert_eq!(c.plant.actuator.stroke_m, 0.6096);
}

#[test]
fn overrides_apply_on_top_of_a_file() {
    let c = Config::load(Some(&paper_file()), &["plant.object.mass_kg=1.5".into()]).unwrap();
    assert_eq!(c.plant.object.mass_kg, 1.5);
}

#[test]
fn unknown_keys_are_refused_with_their_place() {
    let err = load(&["plant.object.massx=1"]).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, ConfigError::Type { .. }), "{text}");
    assert!(
        text.contains("plant.object") && text.contains("massx"),
        "{text}"
    );
    let err = load(&["nonsense.key=1"]).unwrap_err().to_string();
    assert!(err.contains("nonsense"), "{err}");
}

#[test]
fn wrong_types_name_the_key() {
    let err = load(&["agent.hidden_units=ten"]).unwrap_err().to_string();
    assert!(err.contains("agent.hidden_units"), "{err}");
    let err = load(&["plant.object.mass_kg=\"heavy\""])
        .unwrap_err()
        .to_string();
    assert!(err.contains("plant.object.mass_kg"), "{err}");
    let err = load(&["agent.hidden_units=-3"]).unwrap_err().to_string();
    assert!(err.contains("agent.hidden_units"), "{err}");
}

#[test]
fn impossible_values_name_the_key() {
    assert_eq!(
        invalid_key(load(&["plant.object.mass_kg=0"])),
        "plant.object.mass_kg"
    );
    assert_eq!(
        invalid_key(load(&["plant.object.mass_kg=-1"])),
        "plant.object.mass_kg"
    );
    assert_eq!(invalid_key(load(&["plant.dt_s=0"])), "plant.dt_s");
    assert_eq!(invalid_key(load(&["plant.dt_s=-0.001"])), "plant.dt_s");
    assert_eq!(
        invalid_key(load(&["plant.object.stiffness_n_per_m=nan"])),
        "plant.object.stiffness_n_per_m"
    );
    assert_eq!(
        invalid_key(load(&["plant.actuator.bulk_modulus_pa=inf"])),
        "plant.actuator.bulk_modulus_pa"
    );
    assert_eq!(
        invalid_key(load(&["plant.actuator.stroke_m=0.3"])),
        "plant.actuator.stroke_m"
    );
    assert_eq!(
        invalid_key(load(&["plant.control_rate_hz=300"])),
        "plant.control_rate_hz"
    );
    assert_eq!(
        invalid_key(load(&["agent.hidden_units=0"])),
        "agent.hidden_units"
    );
    assert_eq!(
        invalid_key(load(&["trial.metrics_window_s=500"])),
        "trial.metrics_window_s"
    );
    assert_eq!(
        invalid_key(load(&["trial.phases=[{start_s = 5.0, mode = \"off\"}]"])),
        "trial.phases[0].start_s"
    );
}

#[test]
fn malformed_overrides_and_files_are_refused() {
    assert!(matches!(
        load(&["plant.dt_s"]),
        Err(ConfigError::Override { .. })
    ));
    assert!(matches!(
        load(&["plant..dt_s=1"]),
        Err(ConfigError::Override { .. })
    ));
    let dir = std::env::temp_dir().join(format!("hmc-config-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[plant\nmass = 1").unwrap();
    let err = Config::load(Some(&bad), &[]).unwrap_err();
    assert!(matches!(err, ConfigError::Syntax { .. }), "{err}");
    assert!(err.to_string().contains("bad.toml"));
    let missing = dir.join("missing.toml");
    assert!(matches!(
        Config::load(Some(&missing), &[]),
        Err(ConfigError::Read { .. })
    ));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn toml_round_trip_is_exact() {
    let c = load(&["plant.object.mass_kg=0.123456789012345", "trial.seed=77"]).unwrap();
    assert_eq!(Config::from_toml(&c.to_toml()).unwrap(), c);
}

#[test]
fn typical_schedule() {
    let t = TrialConfig::default();
    assert_eq!(t.mode_at(0.0), Mode::Off);
    assert_eq!(t.mode_at(9.999), Mode::Off);
    assert_eq!(t.mode_at(10.0), Mode::Learning);
    assert_eq!(t.mode_at(109.99), Mode::Learning);
    assert_eq!(t.mode_at(110.0), Mode::Frozen);
    assert_eq!(t.mode_at_tick(999, 100.0), Mode::Off);
    assert_eq!(t.mode_at_tick(1000, 100.0), Mode::Learning);
    assert_eq!(t.mode_at_tick(10_999, 100.0), Mode::Learning);
    assert_eq!(t.mode_at_tick(11_000, 100.0), Mode::Frozen);
    assert_eq!(t.ticks(100.0), 12_000);
    assert_eq!(t.window_s(), [110.0, 120.0]);
}

#[test]
fn object_change_is_off_by_default_and_read_from_a_table() {
    assert_eq!(Config::paper().scheduled_object_change(), None);
    let c =
        load(&["trial.object_change={ at_s = 60.004, mass_kg = 1.184, damping_n_s_per_m = 0 }"])
            .unwrap();
    let change = c.scheduled_object_change().unwrap();
    assert_eq!(change.tick, 6000, "the tick nearest 60.004 s");
    assert_eq!(change.object.mass_kg, 1.184);
    assert_eq!(change.object.damping_n_s_per_m, 0.0);
    // Unchanged parameters, and the length, stay those of plant.object.
    assert_eq!(change.object.stiffness_n_per_m, 3002.0);
    assert_eq!(change.object.length_m, 0.12);
    let c = load(&[
        "trial.object_change.at_s=30",
        "trial.object_change.stiffness_n_per_m=6004",
    ])
    .unwrap();
    assert_eq!(c.scheduled_object_change().unwrap().tick, 3000);
    assert_eq!(Config::from_toml(&c.to_toml()).unwrap(), c);
}

#[test]
fn a_switched_off_agent_is_off_in_every_phase() {
    let c = load(&["trial.switched_off=[2]"]).unwrap();
    assert_eq!(c.trial.switched_off, [AgentId::Two]);
    assert_eq!(c.trial.modes_at_tick(0, 100.0), [Mode::Off, Mode::Off]);
    assert_eq!(
        c.trial.modes_at_tick(1000, 100.0),
        [Mode::Learning, Mode::Off]
    );
    assert_eq!(
        c.trial.modes_at_tick(11_000, 100.0),
        [Mode::Frozen, Mode::Off]
    );
    assert_eq!(Config::from_toml(&c.to_toml()).unwrap(), c);
    assert!(
        c.to_toml().contains("switched_off = [2]"),
        "{}",
        c.to_toml()
    );
    // None by default, and not written then (earlier files read the same).
    assert!(!Config::paper().to_toml().contains("switched_off"));
    assert_eq!(
        Config::paper().trial.modes_at_tick(1000, 100.0),
        [Mode::Learning; 2]
    );
    let error = load(&["trial.switched_off=[3]"]).unwrap_err().to_string();
    assert!(error.contains("trial.switched_off"), "{error}");
}

#[test]
fn impossible_object_changes_name_the_key() {
    for (overrides, key) in [
        (
            &["trial.object_change={ at_s = 120.0, mass_kg = 1.0 }"][..],
            "trial.object_change.at_s",
        ),
        (
            &["trial.object_change={ at_s = 119.996, mass_kg = 1.0 }"],
            "trial.object_change.at_s",
        ),
        (
            &["trial.object_change={ at_s = -1.0, mass_kg = 1.0 }"],
            "trial.object_change.at_s",
        ),
        (
            &["trial.object_change={ at_s = nan, mass_kg = 1.0 }"],
            "trial.object_change.at_s",
        ),
        (
            &[
                "trial.duration_s=30",
                "trial.object_change={ at_s = 60.0, mass_kg = 1.0 }",
            ],
            "trial.object_change.at_s",
        ),
        (
            &["trial.object_change={ at_s = 60.0, mass_kg = 0.0 }"],
            "trial.object_change.mass_kg",
        ),
        (
            &["trial.object_change={ at_s = 60.0, stiffness_n_per_m = inf }"],
            "trial.object_change.stiffness_n_per_m",
        ),
        (
            &["trial.object_change={ at_s = 60.0, damping_n_s_per_m = -1.0 }"],
            "trial.object_change.damping_n_s_per_m",
        ),
        (
            &["trial.object_change={ at_s = 60.0 }"],
            "trial.object_change",
        ),
    ] {
        assert_eq!(invalid_key(load(overrides)), key, "{overrides:?}");
    }
    let err = load(&["trial.object_change={ at_s = 60.0, length_m = 0.1 }"])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("trial.object_change") && err.contains("length_m"),
        "{err}"
    );
    let err = load(&["trial.object_change={ mass_kg = 1.0 }"])
        .unwrap_err()
        .to_string();
    assert!(err.contains("at_s"), "{err}");
}

proptest::proptest! {
    /// Fuzzing the configuration parser: any text is a config or an error.
    #[test]
    fn config_parser_never_panics(text in "\\PC{0,400}") {
        let _ = Config::from_toml(&text);
    }

    /// Any override is applied or refused with an error, never a panic.
    #[test]
    fn overrides_never_panic(key in "[a-z_.\\[\\]0-9]{0,40}", value in "\\PC{0,30}") {
        let _ = Config::load(None, &[format!("{key}={value}")]);
        let _ = Config::load(None, std::slice::from_ref(&key));
    }
}

#[test]
fn one_key_of_a_tagged_table_merges_into_the_defaults() {
    let c = load(&["trajectory.amplitude_m=0.1"]).unwrap();
    let Trajectory::Sinusoid {
        amplitude_m,
        offset_m,
        ..
    } = c.trajectory
    else {
        panic!("expected the paper's sinusoid, got {:?}", c.trajectory);
    };
    assert_eq!((amplitude_m, offset_m), (0.1, 0.3));

    let path = std::env::temp_dir().join(format!("hmc-config-merge-{}.toml", std::process::id()));
    std::fs::write(
        &path,
        "[trajectory]\namplitude_m = 0.15\n[plant.object]\nmass_kg = 0.7\n",
    )
    .unwrap();
    let c = Config::load(Some(&path), &[]);
    std::fs::remove_file(&path).ok();
    let c = c.unwrap();
    assert!(
        matches!(c.trajectory, Trajectory::Sinusoid { amplitude_m, .. } if amplitude_m == 0.15)
    );
    assert_eq!(c.plant.object.mass_kg, 0.7);
    assert_eq!(
        c.plant.object.length_m,
        Config::paper().plant.object.length_m
    );
}

#[test]
fn switching_a_kind_starts_from_that_variants_defaults() {
    let c = load(&["trajectory.kind=start-stop", "trajectory.rest_s=3"]).unwrap();
    let Trajectory::StartStop { rest_s, low_m, .. } = c.trajectory else {
        panic!("expected start-stop, got {:?}", c.trajectory);
    };
    let Trajectory::StartStop {
        low_m: paper_low, ..
    } = Trajectory::paper_start_stop()
    else {
        unreachable!()
    };
    assert_eq!((rest_s, low_m), (3.0, paper_low));
    // A key of the other variant is refused, naming the table.
    let err = load(&["trajectory.kind=start-stop", "trajectory.amplitude_m=0.1"]).unwrap_err();
    assert!(err.to_string().contains("trajectory"), "{err}");
}

#[test]
fn the_first_difference_names_the_dotted_key_and_both_values() {
    let old: toml::Value = toml::from_str("[a]\nx = 1\ny = 2\n[b]\nz = \"s\"\n").unwrap();
    let same = old.clone();
    assert_eq!(first_difference(&old, &same), None);
    let new: toml::Value = toml::from_str("[a]\nx = 1\ny = 3\n[b]\nz = \"s\"\n").unwrap();
    assert_eq!(
        first_difference(&old, &new),
        Some(("a.y".to_string(), "2".to_string(), "3".to_string()))
    );
    let missing: toml::Value = toml::from_str("[a]\nx = 1\ny = 2\n").unwrap();
    assert_eq!(
        first_difference(&old, &missing),
        Some((
            "b".to_string(),
            "{ z = \"s\" }".to_string(),
            "(not set)".to_string()
        ))
    );
}

#[test]
fn a_trial_of_no_tick_is_refused() {
    let err = load(&["trial.duration_s=1e-300", "trial.metrics_window_s=1e-300"]).unwrap_err();
    assert!(err.to_string().contains("trial.duration_s"), "{err}");
    let err = load(&["trial.metrics_window_s=0.001"]).unwrap_err();
    assert!(err.to_string().contains("trial.metrics_window_s"), "{err}");
    load(&["trial.duration_s=0.01", "trial.metrics_window_s=0.01"]).unwrap();
}

#[test]
fn a_contact_the_rk4_step_cannot_integrate_is_refused() {
    // The paper's object is far inside RK4's region at 1 ms.
    load(&[]).unwrap();
    let mass = Config::paper().plant.object.mass_kg;
    // 2d/M of 3 per ms: beyond RK4's 2.79 on the negative axis.
    let damping = 3.0 * mass / 2.0 / 1e-3;
    let err = load(&[&format!("plant.object.damping_n_s_per_m={damping}")]).unwrap_err();
    let message = err.to_string();
    assert!(
        message.contains("plant.object.damping_n_s_per_m") && message.contains("RK4"),
        "{message}"
    );
    // The same contact with a step of a tenth is fine.
    load(&[
        &format!("plant.object.damping_n_s_per_m={damping}"),
        "plant.dt_s=0.0001",
    ])
    .unwrap();
}
