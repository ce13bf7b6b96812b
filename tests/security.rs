//! The secured configuration of `launch/secure/`: a router with mutual TLS,
//! user/password authentication and an access-control list that enforces the
//! paper's decentralization on the network. Real processes, all clients of the
//! router; the keys are made when the tests run.

mod common;

use common::{scratch, snoop_run_id, Children, AGENT, HMC, PLANT};
use hmc_protocol::{AgentId, Correction, ForceSample, Header, Keys, Message};
use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, DnType, IsCa, KeyPair};
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Process, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

const ROLES: [(&str, &str); 4] = [
    ("plant", "plant-secret"),
    ("agent1", "agent1-secret"),
    ("agent2", "agent2-secret"),
    ("supervisor", "supervisor-secret"),
];

fn secure(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../launch/secure")
        .join(file)
}

/// The run's keys, made for this test in `dir` (none is committed): a CA, the
/// router's certificate for `localhost`, and one client certificate per role whose
/// common name is the role.
struct Certificates {
    dir: PathBuf,
}

impl Certificates {
    fn new(dir: &Path) -> Self {
        let ca = Self::authority("hmc test CA");
        let certificates = Certificates {
            dir: dir.to_path_buf(),
        };
        std::fs::write(certificates.path("ca.pem"), ca.pem()).unwrap();
        certificates.issue(&ca, "router");
        for (role, _) in ROLES {
            certificates.issue(&ca, role);
        }
        certificates
    }

    /// A self-signed certificate authority.
    fn authority(name: &str) -> CertifiedIssuer<'static, KeyPair> {
        let mut params = CertificateParams::new(Vec::<String>::new()).unwrap();
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params.distinguished_name.push(DnType::CommonName, name);
        CertifiedIssuer::self_signed(params, KeyPair::generate().unwrap()).unwrap()
    }

    /// Writes NAME.pem and NAME-key.pem, signed by `ca`, for host `localhost`.
    fn issue(&self, ca: &CertifiedIssuer<'static, KeyPair>, name: &str) {
        let key = KeyPair::generate().unwrap();
        let mut params = CertificateParams::new(vec!["localhost".to_string()]).unwrap();
        params.distinguished_name.push(DnType::CommonName, name);
        let certificate = params.signed_by(&key, ca).unwrap();
        std::fs::write(self.path(&format!("{name}.pem")), certificate.pem()).unwrap();
        std::fs::write(self.path(&format!("{name}-key.pem")), key.serialize_pem()).unwrap();
    }

    fn path(&self, file: &str) -> String {
        self.dir.join(file).display().to_string()
    }

    /// `--cfg` words that point a client of `role` at its keys here.
    fn client_args(&self, role: &str) -> Vec<String> {
        let tls = "transport/link/tls";
        vec![
            format!(
                "--cfg={tls}/root_ca_certificate:\"{}\"",
                self.path("ca.pem")
            ),
            format!(
                "--cfg={tls}/connect_certificate:\"{}\"",
                self.path(&format!("{role}.pem"))
            ),
            format!(
                "--cfg={tls}/connect_private_key:\"{}\"",
                self.path(&format!("{role}-key.pem"))
            ),
        ]
    }
}

fn credentials(user: &str, password: &str) -> [String; 2] {
    [
        format!("--cfg=transport/auth/usrpwd/user:\"{user}\""),
        format!("--cfg=transport/auth/usrpwd/password:\"{password}\""),
    ]
}

/// A router of the shipped configuration, with keys and a dictionary of its own.
fn start_router(dir: &Path) -> (Child, String, Certificates) {
    let certificates = Certificates::new(dir);
    let (router, endpoint) = start_router_with(dir, &certificates);
    (router, endpoint, certificates)
}

/// A router of the shipped configuration with the given keys.
fn start_router_with(dir: &Path, certificates: &Certificates) -> (Child, String) {
    let users: String = ROLES.iter().map(|(u, p)| format!("{u}:{p}\n")).collect();
    std::fs::write(dir.join("users.txt"), users).unwrap();
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("quic/localhost:{port}");
    let tls = "transport/link/tls";
    let mut router = Process::new(HMC)
        .arg("router")
        .arg(format!("--config={}", secure("router.json5").display()))
        .args(["-l", &endpoint])
        .arg(format!(
            "--cfg=transport/auth/usrpwd/dictionary_file:\"{}\"",
            dir.join("users.txt").display()
        ))
        .arg(format!(
            "--cfg={tls}/root_ca_certificate:\"{}\"",
            certificates.path("ca.pem")
        ))
        .arg(format!(
            "--cfg={tls}/listen_certificate:\"{}\"",
            certificates.path("router.pem")
        ))
        .arg(format!(
            "--cfg={tls}/listen_private_key:\"{}\"",
            certificates.path("router-key.pem")
        ))
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(dir.join("router.log")).unwrap())
        .spawn()
        .unwrap();
    // Wait until it listens: it says so on its first line.
    let mut stdout = std::io::BufReader::new(router.stdout.take().unwrap());
    let (said, heard) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        stdout.read_line(&mut line).ok();
        said.send(line).ok();
    });
    let line = heard
        .recv_timeout(Duration::from_secs(10))
        .unwrap_or_default();
    assert!(
        line.contains("listening on"),
        "the router does not listen: {line:?}"
    );
    (router, endpoint)
}

/// A client session of the shipped configuration with the given `--cfg` words
/// (keys, credentials) applied.
fn client(endpoint: &str, settings: &[String]) -> zenoh::Result<zenoh::Session> {
    let mut config = zenoh::Config::from_file(secure("agent2.json5")).unwrap();
    config
        .insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]"))
        .unwrap();
    for setting in settings {
        let (key, value) = setting
            .strip_prefix("--cfg=")
            .and_then(|s| s.split_once(':'))
            .unwrap();
        config.insert_json5(key, value).unwrap();
    }
    zenoh::open(config).wait()
}

/// The last lines of every process's log in `dir`.
fn logs(dir: &Path) -> String {
    let mut text = String::new();
    for role in ROLES.iter().map(|(role, _)| *role).chain(["router"]) {
        let log = std::fs::read_to_string(dir.join(format!("{role}.log"))).unwrap_or_default();
        let lines: Vec<&str> = log.lines().collect();
        text += &format!(
            "--- {role}\n{}\n",
            lines[lines.len().saturating_sub(15)..].join("\n")
        );
    }
    text
}

/// Without a certificate of the run's CA, or without the right password, no
/// session is opened (the router's log tells the certificate was the reason);
/// the certificate and the password of one role open one.
#[test]
fn a_session_without_credentials_cannot_connect() {
    let dir = scratch("security", "credentials");
    let (router, endpoint, certificates) = start_router(&dir);
    let _router = Children(vec![router]);
    let (agent1, password) = ROLES[1];
    let certificate = certificates.client_args(agent1);
    let password_of = |user, password| credentials(user, password).to_vec();
    let refused = |settings: Vec<String>, why: &str, what: &str| {
        assert!(client(&endpoint, &settings).is_err(), "connected {what}");
        if !why.is_empty() {
            // The router may log the reason a moment after the client gave up.
            let started = Instant::now();
            while !std::fs::read_to_string(dir.join("router.log"))
                .unwrap()
                .contains(why)
            {
                assert!(
                    started.elapsed() < Duration::from_secs(10),
                    "refused {what}, but not for {why:?}"
                );
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    };
    // It trusts the router but presents no certificate of its own.
    let no_certificate = vec![
        certificate[0].clone(),
        "--cfg=transport/link/tls/enable_mtls:false".to_string(),
        "--cfg=transport/link/tls/connect_certificate:null".to_string(),
        "--cfg=transport/link/tls/connect_private_key:null".to_string(),
    ];
    refused(
        [no_certificate, password_of(agent1, password)].concat(),
        "peer sent no certificates",
        "without a certificate",
    );
    // A certificate of another authority, with the right password.
    let foreign = scratch("security", "credentials-foreign");
    let mut foreign_certificate = Certificates::new(&foreign).client_args(agent1);
    foreign_certificate[0] = certificate[0].clone(); // it trusts the router's CA
    refused(
        [foreign_certificate, password_of(agent1, password)].concat(),
        "invalid peer certificate",
        "with a certificate of another authority",
    );
    // The right certificate, but no or the wrong password (usrpwd refuses quietly).
    refused(certificate.clone(), "", "without a password");
    refused(
        [certificate.clone(), password_of(agent1, "wrong")].concat(),
        "",
        "with a wrong password",
    );
    refused(
        [certificate.clone(), password_of("nobody", password)].concat(),
        "",
        "as an unknown user",
    );
    assert!(
        client(
            &endpoint,
            &[certificate, password_of(agent1, password)].concat()
        )
        .is_ok(),
        "the right certificate and password must connect"
    );
    std::fs::remove_dir_all(dir).ok();
    std::fs::remove_dir_all(foreign).ok();
}

/// The keys that `scripts/make-certs.sh` makes with openssl (the way docs/security.md
/// tells users to make theirs) open a session of a role.
#[test]
fn the_shipped_certificate_script_makes_keys_that_connect() {
    if Process::new("openssl").arg("version").output().is_err() {
        println!("skipped: no openssl on this machine");
        return;
    }
    let dir = scratch("security", "script");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/make-certs.sh");
    let made = Process::new("bash")
        .arg(script)
        .args(["localhost", &dir.display().to_string()])
        .output()
        .unwrap();
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let certificates = Certificates {
        dir: dir.to_path_buf(),
    };
    let (router, endpoint) = start_router_with(&dir, &certificates);
    let _router = Children(vec![router]);
    let (plant, password) = ROLES[0];
    let settings = [
        certificates.client_args(plant),
        credentials(plant, password).to_vec(),
    ];
    assert!(
        client(&endpoint, &settings.concat()).is_ok(),
        "the script's keys do not connect"
    );
    std::fs::remove_dir_all(dir).ok();
}

/// A full run through the secured router equals the run in process; meanwhile a
/// session authenticated as agent 2 tries to be agent 1: it forges agent 1's
/// corrections for the very tick the plant waits for, and listens to force 1.
/// The router drops both: the run is unchanged, and not one force-1 sample
/// reaches it (while its own force 2 does). A session with agent 1's
/// certificate but agent 2's password does the same and receives nothing.
#[test]
fn a_session_of_the_wrong_role_can_neither_act_as_agent_1_nor_read_its_force() {
    let dir = scratch("security", "roles");
    let (router, endpoint, certificates) = start_router(&dir);
    let mut children = Children(vec![router]);
    let spawn =
        |program: &str, head: &[&str], role: usize, config: &str, tail: &[&str], out: Stdio| {
            let (user, password) = ROLES[role];
            let log = std::fs::File::create(dir.join(format!("{user}.log"))).unwrap();
            Process::new(program)
                .args(head)
                .arg(format!("--config={}", secure(config).display()))
                .args(["-e", &endpoint])
                .args(credentials(user, password))
                .args(certificates.client_args(user))
                .args(tail)
                .env("RUST_LOG", "info")
                .stdout(out)
                .stderr(log)
                .spawn()
                .unwrap()
        };
    children
        .0
        .push(spawn(PLANT, &[], 0, "plant.json5", &[], Stdio::null()));
    children.0.push(spawn(
        AGENT,
        &["--id=1"],
        1,
        "agent1.json5",
        &[],
        Stdio::null(),
    ));
    children.0.push(spawn(
        AGENT,
        &["--id=2"],
        2,
        "agent2.json5",
        &[],
        Stdio::null(),
    ));

    // The impostor: authenticated as agent 2.
    let keys = Keys::default();
    let (agent2, password) = ROLES[2];
    let session = client(
        &endpoint,
        &[
            certificates.client_args(agent2),
            credentials(agent2, password).to_vec(),
        ]
        .concat(),
    )
    .unwrap();
    let (_commands, run_id) = snoop_run_id(&session, &keys);
    let tick = Arc::new(AtomicU64::new(0));
    let own_forces = Arc::new(AtomicU64::new(0));
    let stolen_forces = Arc::new(AtomicU64::new(0));
    let (seen_tick, own, stolen) = (tick.clone(), own_forces.clone(), stolen_forces.clone());
    let _force2 = session
        .declare_subscriber(keys.force(AgentId::Two))
        .callback(move |s| {
            if let Ok(force) = ForceSample::decode(&s.payload().to_bytes()) {
                seen_tick.store(force.header.tick, Ordering::SeqCst);
                own.fetch_add(1, Ordering::SeqCst);
            }
        })
        .wait()
        .unwrap();
    let _force1 = session
        .declare_subscriber(keys.force(AgentId::One))
        .callback(move |_| {
            stolen.fetch_add(1, Ordering::SeqCst);
        })
        .wait()
        .unwrap();

    // A second impostor mixes identities: agent 1's certificate, agent 2's
    // password. It matches no role, so it may neither read nor publish anything.
    let mixed = client(
        &endpoint,
        &[
            certificates.client_args(ROLES[1].0),
            credentials(agent2, password).to_vec(),
        ]
        .concat(),
    )
    .unwrap();
    let mixed_forces = Arc::new(AtomicU64::new(0));
    let mut mixed_subscribers = Vec::new();
    for actuator in AgentId::BOTH {
        let heard = mixed_forces.clone();
        mixed_subscribers.push(
            mixed
                .declare_subscriber(keys.force(actuator))
                .callback(move |_| {
                    heard.fetch_add(1, Ordering::SeqCst);
                })
                .wait()
                .unwrap(),
        );
    }

    let out_dir = dir.join("out");
    let out_arg = format!("--out={}", out_dir.display());
    let mut supervisor = spawn(
        HMC,
        &["supervise"],
        3,
        "supervisor.json5",
        &[
            "--duration=30",
            "--learning=on",
            "--json",
            "--wait-timeout=20",
            &out_arg,
        ],
        Stdio::piped(),
    );
    let started = Instant::now();
    let mut forged = 0u64;
    while supervisor.try_wait().unwrap().is_none() {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the secured run hangs"
        );
        let (run, now) = (run_id.load(Ordering::SeqCst), tick.load(Ordering::SeqCst));
        if run != 0 {
            let forgery = Correction {
                header: Header::new(run, now),
                dx_mm: 5.0,
                mu_mm: 5.0,
                sigma_mm: 0.0,
                reward: 1.0,
                reward_estimate: 1.0,
                clipped: false,
            };
            for impostor in [&session, &mixed] {
                impostor
                    .put(keys.correction(AgentId::One), forgery.encode())
                    .wait()
                    .unwrap();
            }
            forged += 1;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    let output = supervisor.wait_with_output().unwrap();
    assert!(
        output.status.success(),
        "the secured run failed; logs of every process:\n{}",
        logs(&dir)
    );
    let secured: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let in_process = Process::new(HMC)
        .args(["simulate", "--json", "--duration=30", "--learning=on"])
        .output()
        .unwrap();
    let in_process: serde_json::Value = serde_json::from_slice(&in_process.stdout).unwrap();
    println!(
        "forged {forged} corrections each; impostor received {} own forces, {} of agent 1's; \
         mixed identity received {} forces",
        own_forces.load(Ordering::SeqCst),
        stolen_forces.load(Ordering::SeqCst),
        mixed_forces.load(Ordering::SeqCst)
    );
    assert!(forged > 1000, "only {forged} forgeries were sent");
    assert!(
        own_forces.load(Ordering::SeqCst) > 1000,
        "the impostor's session did not work"
    );
    assert_eq!(
        stolen_forces.load(Ordering::SeqCst),
        0,
        "agent 2's session read force 1"
    );
    assert_eq!(
        mixed_forces.load(Ordering::SeqCst),
        0,
        "a session of mixed identity read forces"
    );
    assert_eq!(secured, in_process, "a forged correction reached the plant");
    std::fs::remove_dir_all(dir).ok();
}
