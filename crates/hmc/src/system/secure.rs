//! The keys, passwords and Zenoh configurations of `hmc launch --secure`, made
//! for one run in its folder (docs/security.md): a throw-away certificate
//! authority whose key is never written, one certificate per role (common name =
//! role), one password per role, and per process a Zenoh configuration of a peer
//! with mutual TLS over QUIC, user/password authentication and the access-control
//! list of `launch/secure/router.json5`, applied by the process itself.

use crate::output::files::write_private;
use anyhow::Context;
use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, DnType, IsCa, KeyPair};
use serde_json::json;
use std::io::Read;
use std::path::{Path, PathBuf};

/// The roles of a secured run: each one's certificate common name and user name,
/// as the access-control list of `launch/secure/router.json5` names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Plant,
    Agent1,
    Agent2,
    Supervisor,
    /// `hmc estop`: may publish the e-stop and its reset, nothing else.
    Operator,
}

impl Role {
    pub const ALL: [Role; 5] = [
        Role::Plant,
        Role::Agent1,
        Role::Agent2,
        Role::Supervisor,
        Role::Operator,
    ];

    /// The agent of actuator `id` (1 or 2).
    pub fn agent(id: &str) -> anyhow::Result<Role> {
        match id {
            "1" => Ok(Role::Agent1),
            "2" => Ok(Role::Agent2),
            _ => anyhow::bail!("no agent {id} (1 or 2)"),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Agent1 => "agent1",
            Role::Agent2 => "agent2",
            Role::Supervisor => "supervisor",
            Role::Operator => "operator",
        }
    }

    /// Whether this role opens the link to `other` in the layout of `hmc launch`:
    /// the agents and the supervisor connect to the plant, the agents to the
    /// supervisor; the agents listen nowhere, so they have no link to each other.
    /// The operator (`hmc estop`) connects to the plant.
    fn dials(self, other: Role) -> bool {
        matches!(
            (self, other),
            (Role::Agent1 | Role::Agent2, Role::Plant | Role::Supervisor)
                | (Role::Supervisor | Role::Operator, Role::Plant)
        )
    }
}

/// The access-control list of the secured router: one list of rules and
/// policies per role, the same for the router layout and the peer layout.
const ROUTER_CONFIG: &str = include_str!("../../../../launch/secure/router.json5");

/// How long a process waits for a link it opens to be set up (ms).
const OPEN_TIMEOUT_MS: u64 = 500;

/// The files of a secured run in its folder.
pub struct SecureRun {
    dir: PathBuf,
}

impl SecureRun {
    /// Makes a new certificate authority (kept in memory only: nobody can issue
    /// another certificate of this run), the certificates, keys and passwords of
    /// every role, and the Zenoh configuration of each process, in `dir`
    /// (created with mode 0700; every file 0600, written whole or not at all).
    pub fn make(dir: &Path) -> anyhow::Result<Self> {
        let dir = std::path::absolute(dir)
            .with_context(|| format!("cannot resolve {}", dir.display()))?;
        create_private_dir(&dir)?;
        let run = SecureRun { dir };
        let ca = authority().context("cannot make the run's certificate authority")?;
        write_private(&run.path("ca.pem"), ca.pem().as_bytes())?;
        let mut passwords = Vec::new();
        for role in Role::ALL {
            let (certificate, key) = issue(&ca, role)
                .with_context(|| format!("cannot make the certificate of {}", role.name()))?;
            write_private(&run.certificate(role), certificate.as_bytes())?;
            write_private(&run.key(role), key.as_bytes())?;
            passwords.push((role, password()?));
        }
        for role in Role::ALL {
            let dialers: String = passwords
                .iter()
                .filter(|(other, _)| other.dials(role))
                .map(|(other, password)| format!("{}:{password}\n", other.name()))
                .collect();
            if !dialers.is_empty() {
                write_private(&run.users(role), dialers.as_bytes())?;
            }
            let (_, password) = passwords
                .iter()
                .find(|(other, _)| *other == role)
                .expect("every role has a password");
            let config = run.zenoh_config(role, password, !dialers.is_empty())?;
            let text = serde_json::to_string_pretty(&config).expect("JSON serializes");
            write_private(&run.zenoh_file(role), text.as_bytes())?;
        }
        Ok(run)
    }

    fn path(&self, file: &str) -> PathBuf {
        self.dir.join(file)
    }

    fn certificate(&self, role: Role) -> PathBuf {
        self.path(&format!("{}.pem", role.name()))
    }

    fn key(&self, role: Role) -> PathBuf {
        self.path(&format!("{}-key.pem", role.name()))
    }

    /// The user names and passwords of the roles that connect to `role`.
    fn users(&self, role: Role) -> PathBuf {
        self.path(&format!("{}-users.txt", role.name()))
    }

    /// The Zenoh configuration of `role`'s process (`--config FILE.json5`).
    pub fn zenoh_file(&self, role: Role) -> PathBuf {
        self.path(&format!("{}.json5", role.name()))
    }

    /// A peer that listens nowhere unless told (`-l`), with the low-latency
    /// transport, a short set-up time for the links it opens, mutual TLS with `role`'s certificate both ways (QUIC links),
    /// `role`'s password for the processes it connects to, the dictionary of those
    /// that connect to it, and the access-control list.
    fn zenoh_config(
        &self,
        role: Role,
        password: &str,
        listens: bool,
    ) -> anyhow::Result<serde_json::Value> {
        let file = |path: PathBuf| path.display().to_string();
        let mut usrpwd = json!({ "user": role.name(), "password": password });
        if listens {
            usrpwd["dictionary_file"] = json!(file(self.users(role)));
        }
        Ok(json!({
            "mode": "peer",
            "listen": { "endpoints": [] },
            "scouting": { "multicast": { "enabled": false } },
            "transport": {
                // A QUIC connection to a process gone does not fail fast as TCP
                // does: the supervisor's attempt to reconnect to the plant after the
                // run held up its exit by Zenoh's default 10 s. A handshake on
                // loopback takes milliseconds; a slower one is retried.
                "unicast": {
                    "lowlatency": true,
                    "qos": { "enabled": false },
                    "open_timeout": OPEN_TIMEOUT_MS,
                },
                "link": {
                    "tls": {
                        "root_ca_certificate": file(self.path("ca.pem")),
                        "listen_certificate": file(self.certificate(role)),
                        "listen_private_key": file(self.key(role)),
                        "connect_certificate": file(self.certificate(role)),
                        "connect_private_key": file(self.key(role)),
                        "enable_mtls": true,
                    },
                },
                "auth": { "usrpwd": usrpwd },
            },
            "access_control": access_control(role)?,
        }))
    }
}

/// The router's access-control list as `role`'s process applies it to the
/// sessions linked to it. A rule of the router's list speaks of what a subject
/// may send into the network (ingress) and receive from it (egress); a process
/// applies it to each of its links the same way. A subject is known by its
/// certificate's common name and, where it connected to this process, by its user
/// name too (Zenoh's usrpwd authenticates the connecting side only: the side that
/// connects sees no user name of the other).
fn access_control(role: Role) -> anyhow::Result<serde_json::Value> {
    let router = zenoh::Config::from_json5(ROUTER_CONFIG)
        .map_err(|e| anyhow::anyhow!("launch/secure/router.json5 (built in): {e}"))?;
    let part = |key: &str| -> anyhow::Result<serde_json::Value> {
        let json = router
            .get_json(&format!("access_control/{key}"))
            .map_err(|e| {
                anyhow::anyhow!("launch/secure/router.json5: access_control/{key}: {e}")
            })?;
        Ok(serde_json::from_str(&json)?)
    };
    let subjects: Vec<serde_json::Value> = Role::ALL
        .iter()
        .map(|other| {
            let name = other.name();
            if role.dials(*other) {
                json!({ "id": name, "cert_common_names": [name] })
            } else {
                json!({ "id": name, "cert_common_names": [name], "usernames": [name] })
            }
        })
        .collect();
    Ok(json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": part("rules")?,
        "subjects": subjects,
        "policies": part("policies")?,
    }))
}

/// Creates `dir` (and its parents) and makes it the owner's only.
fn create_private_dir(dir: &Path) -> anyhow::Result<()> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
        .with_context(|| format!("cannot make {} private", dir.display()))
}

/// A self-signed certificate authority.
fn authority() -> anyhow::Result<CertifiedIssuer<'static, KeyPair>> {
    let mut params = CertificateParams::new(Vec::<String>::new())?;
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params
        .distinguished_name
        .push(DnType::CommonName, "hmc launch --secure CA");
    Ok(CertifiedIssuer::self_signed(params, KeyPair::generate()?)?)
}

/// `role`'s certificate (common name = role, valid for loopback) and key, as PEM.
fn issue(ca: &CertifiedIssuer<'static, KeyPair>, role: Role) -> anyhow::Result<(String, String)> {
    let key = KeyPair::generate()?;
    let mut params =
        CertificateParams::new(vec!["localhost".to_string(), "127.0.0.1".to_string()])?;
    params
        .distinguished_name
        .push(DnType::CommonName, role.name());
    let certificate = params.signed_by(&key, ca)?;
    Ok((certificate.pem(), key.serialize_pem()))
}

/// 128 random bits from the kernel, as 32 hex digits.
fn password() -> anyhow::Result<String> {
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut bytes))
        .context("cannot read /dev/urandom for the run's passwords")?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn every_file_is_private_and_every_configuration_loads() {
        let dir = tempfile::tempdir().unwrap();
        let run = SecureRun::make(&dir.path().join("secure")).unwrap();
        let mode = |path: &Path| std::fs::metadata(path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&run.dir), 0o700);
        let files: Vec<PathBuf> = std::fs::read_dir(&run.dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        // ca.pem, and per role a certificate, a key and a configuration;
        // dictionaries beside the plant and the supervisor (they are connected to).
        assert_eq!(files.len(), 1 + 3 * Role::ALL.len() + 2, "{files:?}");
        assert_eq!(
            Role::ALL.len(),
            5,
            "plant, two agents, supervisor, operator"
        );
        for file in &files {
            assert_eq!(mode(file), 0o600, "{}", file.display());
        }
        for role in Role::ALL {
            let config = zenoh::Config::from_file(run.zenoh_file(role)).unwrap();
            assert_eq!(config.get_json("access_control/enabled").unwrap(), "true");
        }
        let plant_users = std::fs::read_to_string(run.users(Role::Plant)).unwrap();
        let users: Vec<&str> = plant_users
            .lines()
            .map(|l| l.split(':').next().unwrap())
            .collect();
        assert_eq!(users, ["agent1", "agent2", "supervisor", "operator"]);
        assert!(!run.users(Role::Agent1).exists());
    }

    #[test]
    fn a_process_knows_the_roles_it_connects_to_by_certificate_alone() {
        let subjects = |role| access_control(role).unwrap()["subjects"].clone();
        let with_user = |role, other: Role| {
            subjects(role)
                .as_array()
                .unwrap()
                .iter()
                .find(|s| s["id"] == other.name())
                .unwrap()
                .get("usernames")
                .is_some()
        };
        for other in Role::ALL {
            assert!(with_user(Role::Plant, other), "{other:?}");
        }
        assert!(!with_user(Role::Supervisor, Role::Plant));
        assert!(with_user(Role::Supervisor, Role::Agent1));
        assert!(!with_user(Role::Agent2, Role::Supervisor));
        assert!(with_user(Role::Agent2, Role::Agent1));
    }
}
