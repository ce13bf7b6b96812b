//! Bad input on the wire during a real lockstep run: malformed payloads,
//! another protocol version, another run id, stale and future ticks, NaN and
//! out-of-envelope corrections, NaN forces — sent by a rogue Zenoh session to the
//! plant and to agent 1. None may reach the integrator or the learner: the run
//! must give exactly the numbers of the same trial in process.

mod common;

use common::{agent_session, free_port, Children, AGENT, HMC, PLANT};
use hmc_protocol::{
    AgentId, Correction, ForceSample, Header, Keys, Message, SessionId, PROTOCOL_VERSION,
};
use std::process::{Command as Process, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The bad samples a rogue sends, knowing the run id (snooped from the
/// supervisor's start command) and the plant's current tick (snooped from its
/// state). A rogue that forges the *next* tick of the right run is not bad
/// input but an impostor: only the network's access control can refuse it.
fn bad_corrections(
    run_id: u64,
    tick: u64,
    holder: SessionId,
    rogue: SessionId,
) -> Vec<(&'static str, Vec<u8>)> {
    let from = |sender, run_id, tick, dx_mm: f64| {
        Correction {
            header: Header::new(sender, run_id, tick),
            dx_mm,
            mu_mm: 0.0,
            sigma_mm: 0.0,
            reward: 0.0,
            reward_estimate: 0.0,
            clipped: false,
        }
        .encode()
    };
    let correction = |run_id, tick, dx_mm| from(holder, run_id, tick, dx_mm);
    let stale = tick.saturating_sub(5);
    let mut other_version = correction(run_id, tick, 1.0);
    other_version[0] = (PROTOCOL_VERSION + 1) as u8;
    vec![
        ("malformed", vec![0xde, 0xad, 0xbe, 0xef]),
        ("empty", Vec::new()),
        ("other version", other_version),
        ("other run", correction(run_id ^ 1, tick, 1.0)),
        ("stale tick", correction(run_id, stale, 1.0)),
        ("future tick", correction(run_id, tick + 1000, 1.0)),
        ("NaN", correction(run_id, tick, f64::NAN)),
        ("infinite", correction(run_id, tick, f64::INFINITY)),
        ("outside the envelope", correction(run_id, tick, 50.0)),
        ("not the holder", from(rogue, run_id, tick, 1.0)),
        (
            "not the holder, next tick",
            from(rogue, run_id, tick + 1, 1.0),
        ),
    ]
}

fn bad_forces(run_id: u64, tick: u64, plant: SessionId) -> Vec<(&'static str, Vec<u8>)> {
    let force = |run_id, tick, force_n| {
        ForceSample {
            header: Header::new(plant, run_id, tick),
            time_s: 0.0,
            force_n,
        }
        .encode()
    };
    vec![
        ("malformed", vec![1, 2, 3]),
        ("other run", force(run_id ^ 1, tick + 1, 1.0)),
        ("stale tick", force(run_id, tick.saturating_sub(5), 1.0)),
        ("future tick", force(run_id, tick + 1000, 1.0)),
        ("NaN force", force(run_id, tick + 1, f64::NAN)),
        (
            "not the plant",
            ForceSample {
                header: Header::new(SessionId(0xbad), run_id, tick + 1),
                time_s: 0.0,
                force_n: 1.0,
            }
            .encode(),
        ),
    ]
}

#[test]
fn no_bad_sample_reaches_the_integrator_or_the_learner() {
    let namespace = format!("hmc-bad-input-{}", std::process::id());
    let keys = Keys::new(&namespace);
    let plant = format!("tcp/127.0.0.1:{}", free_port());
    let supervisor = format!("tcp/127.0.0.1:{}", free_port());
    let common = [
        "--mode",
        "peer",
        "--no-multicast-scouting",
        "--namespace",
        namespace.as_str(),
    ];
    let spawn = |program: &str, head: &[&str], args: &[&str], out: Stdio| {
        // Agents log at info: the rogue learns their sessions from "agent up".
        let level = if program == AGENT { "info" } else { "warn" };
        Process::new(program)
            .args(head)
            .args(common)
            .args(args)
            .env("RUST_LOG", level)
            .stdout(out)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let mut children = Children(vec![spawn(PLANT, &[], &["-l", &plant], Stdio::null())]);
    let mut agents = Vec::new();
    let mut logs = Vec::new();
    for id in ["--id=1", "--id=2"] {
        let mut agent = spawn(
            AGENT,
            &[],
            &[id, "-e", &plant, "-e", &supervisor],
            Stdio::null(),
        );
        let (session, log) = agent_session(&mut agent);
        agents.push(session);
        logs.push(log);
        children.0.push(agent);
    }

    // The rogue: connects to the plant, learns the run id and the plant's
    // session from its state messages, the agents' from their logs.
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"").unwrap();
    config
        .insert_json5("connect/endpoints", &format!("[\"{plant}\"]"))
        .unwrap();
    config.insert_json5("listen/endpoints", "[]").unwrap();
    config
        .insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    let session = zenoh::open(config).wait().unwrap();
    let current_tick = Arc::new(AtomicU64::new(0));
    let heard = Arc::new(std::sync::Mutex::new(None));
    let (seen, plant_header) = (current_tick.clone(), heard.clone());
    let _state = session
        .declare_subscriber(keys.plant_state())
        .callback(move |sample| {
            if let Ok(state) = hmc_protocol::PlantState::decode(&sample.payload().to_bytes()) {
                seen.store(state.header.tick, Ordering::SeqCst);
                *plant_header.lock().unwrap() = Some(state.header);
            }
        })
        .wait()
        .unwrap();

    let args = [
        "-l",
        supervisor.as_str(),
        "-e",
        plant.as_str(),
        "--json",
        "--duration=60",
        "--learning=on",
    ];
    let out_dir = std::env::temp_dir().join(format!("hmc-bad-input-{}", std::process::id()));
    let out_arg = format!("--out={}", out_dir.display());
    let mut args = args.to_vec();
    args.push(&out_arg);
    children
        .0
        .push(spawn(HMC, &["supervise"], &args, Stdio::piped()));

    let started = Instant::now();
    let mut sent = 0u64;
    while children.0[3].try_wait().unwrap().is_none() {
        assert!(started.elapsed() < Duration::from_secs(60), "the run hangs");
        let tick = current_tick.load(Ordering::SeqCst);
        let Some(Header {
            run_id: id,
            sender: plant,
            ..
        }) = *heard.lock().unwrap()
        else {
            std::thread::sleep(Duration::from_millis(1));
            continue;
        };
        if tick < 10 {
            // Until the run is under way, a stale tick cannot be told from the next one.
            std::thread::sleep(Duration::from_millis(1));
            continue;
        }
        for agent in AgentId::BOTH {
            let holder = agents[agent.index()];
            let rogue = agents[agent.other().index()];
            for (_, payload) in bad_corrections(id, tick, holder, rogue) {
                session.put(keys.correction(agent), payload).wait().unwrap();
                sent += 1;
            }
        }
        for (_, payload) in bad_forces(id, tick, plant) {
            session
                .put(keys.force(AgentId::One), payload)
                .wait()
                .unwrap();
            sent += 1;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let output = children.0.remove(3).wait_with_output().unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let distributed: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let in_process = Process::new(HMC)
        .args(["simulate", "--json", "--duration=60", "--learning=on"])
        .output()
        .unwrap();
    let in_process: serde_json::Value = serde_json::from_slice(&in_process.stdout).unwrap();
    println!("{sent} bad samples sent during the run");
    assert!(sent > 500, "only {sent} bad samples were sent");
    assert_eq!(distributed, in_process, "a bad sample changed the run");

    // Each cause is logged once by the process that refused it, then counted.
    drop(session);
    let mut plant_log = String::new();
    std::thread::sleep(Duration::from_millis(500));
    for child in &mut children.0 {
        child.kill().ok();
    }
    use std::io::Read;
    children.0[0]
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut plant_log)
        .unwrap();
    for cause in [
        "malformed",
        "other run",
        "future tick",
        "outside the envelope",
        "not the holder of agent 1",
    ] {
        let lines = plant_log
            .lines()
            .filter(|l| l.contains("refused a sample") && l.contains(cause))
            .count();
        assert!(lines <= 2, "{cause}: logged {lines} times\n{plant_log}");
    }
    std::fs::remove_dir_all(out_dir).ok();
}
