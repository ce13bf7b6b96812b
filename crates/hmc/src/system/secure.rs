//! The passwords, identities and Zenoh configurations of `hmc launch --secure`,
//! made for one run in its folder (docs/security.md). On one host the kernel
//! keeps other users out: every link is a Unix socket in the run's 0700 folder,
//! and no process listens on TCP or UDP at all. Inside, each role proves itself
//! with its own password (Zenoh's usrpwd) and a Zenoh id fixed for the run, and
//! every process applies the access-control list of `launch/secure/router.json5`
//! to its links. No key is written: a Unix socket needs no TLS.

use crate::output::files::write_private;
use anyhow::Context;
use hmc_protocol::{AgentId, Role};
use serde_json::json;
use std::io::Read;
use std::path::{Path, PathBuf};

/// An identity of a secured run: one of the run's processes (its protocol
/// role), or the operator (`hmc estop`: may publish the e-stop and its reset,
/// nothing else). Each has its certificate common name and user name, as the
/// access-control list of `launch/secure/router.json5` names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Identity {
    Process(Role),
    Operator,
}

impl From<Role> for Identity {
    fn from(role: Role) -> Self {
        Identity::Process(role)
    }
}

impl Identity {
    pub const ALL: [Identity; 5] = [
        Identity::Process(Role::Plant),
        Identity::Process(Role::Agent(AgentId::One)),
        Identity::Process(Role::Agent(AgentId::Two)),
        Identity::Process(Role::Supervisor),
        Identity::Operator,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Identity::Process(Role::Plant) => "plant",
            Identity::Process(Role::Agent(AgentId::One)) => "agent1",
            Identity::Process(Role::Agent(AgentId::Two)) => "agent2",
            Identity::Process(Role::Supervisor) => "supervisor",
            Identity::Operator => "operator",
        }
    }

    /// Whether this identity opens the link to `other` in the layout of `hmc
    /// launch`: the agents and the supervisor connect to the plant, the agents
    /// to the supervisor; the agents listen nowhere, so they have no link to
    /// each other. The operator (`hmc estop`) connects to the plant.
    fn dials(self, other: Identity) -> bool {
        use Identity::{Operator, Process};
        matches!(
            (self, other),
            (
                Process(Role::Agent(_)),
                Process(Role::Plant | Role::Supervisor)
            ) | (Process(Role::Supervisor) | Operator, Process(Role::Plant))
        )
    }
}

/// The access-control list of the secured router: one list of rules and
/// policies per role, the same for the router layout and the peer layout.
const ROUTER_CONFIG: &str = include_str!("../../../../launch/secure/router.json5");

/// How long a process waits for a link it opens to be set up (ms).
const OPEN_TIMEOUT_MS: u64 = 500;

/// The longest path a Unix socket address holds (`sun_path` less its NUL).
const SOCKET_PATH_MAX: usize = 107;

/// The files of a secured run in its folder.
pub struct SecureRun {
    dir: PathBuf,
}

/// An identity's secrets: its password and its Zenoh id, both random for the run.
struct Secrets {
    role: Identity,
    password: String,
    zid: String,
}

impl SecureRun {
    /// Makes the password and Zenoh id of every role, and the Zenoh configuration
    /// of each process, in `dir` (created with mode 0700; every file 0600,
    /// written whole or not at all).
    pub fn make(dir: &Path) -> anyhow::Result<Self> {
        let dir = std::path::absolute(dir)
            .with_context(|| format!("cannot resolve {}", dir.display()))?;
        let run = SecureRun { dir };
        for role in Identity::ALL {
            let socket = run.socket(role);
            let length = socket.as_os_str().len();
            if length > SOCKET_PATH_MAX {
                anyhow::bail!(
                    "--secure: the run's socket {} is {length} bytes long, more than a Unix socket's address holds ({SOCKET_PATH_MAX}): choose a shorter --out",
                    socket.display()
                );
            }
        }
        create_private_dir(&run.dir)?;
        let identities = Identity::ALL
            .iter()
            .map(|&role| {
                Ok(Secrets {
                    role,
                    password: random_hex()?,
                    zid: random_hex()?,
                })
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        for me in &identities {
            let dialers: String = identities
                .iter()
                .filter(|other| other.role.dials(me.role))
                .map(|other| format!("{}:{}\n", other.role.name(), other.password))
                .collect();
            if !dialers.is_empty() {
                write_private(&run.users(me.role), dialers.as_bytes())?;
            }
            let config = run.zenoh_config(me, &identities, !dialers.is_empty())?;
            let text = serde_json::to_string_pretty(&config).expect("JSON serializes");
            write_private(&run.zenoh_file(me.role), text.as_bytes())?;
        }
        Ok(run)
    }

    fn path(&self, file: &str) -> PathBuf {
        self.dir.join(file)
    }

    /// The Unix socket `role`'s process listens on (only the plant and the
    /// supervisor are dialled; the others' stay unbound).
    fn socket(&self, role: Identity) -> PathBuf {
        self.path(&format!("{}.sock", role.name()))
    }

    /// Whether `role`'s process listens on its socket (the socket exists).
    pub fn listens(&self, role: impl Into<Identity>) -> bool {
        let role = role.into();
        use std::os::unix::fs::FileTypeExt;
        std::fs::metadata(self.socket(role)).is_ok_and(|m| m.file_type().is_socket())
    }

    /// The endpoint of `role`'s socket.
    pub fn endpoint(&self, role: impl Into<Identity>) -> String {
        let role = role.into();
        format!("unixsock-stream/{}", self.socket(role).display())
    }

    /// The user names and passwords of the roles that connect to `role`.
    fn users(&self, role: Identity) -> PathBuf {
        self.path(&format!("{}-users.txt", role.name()))
    }

    /// The Zenoh configuration of `role`'s process (`--config FILE.json5`).
    pub fn zenoh_file(&self, role: impl Into<Identity>) -> PathBuf {
        let role = role.into();
        self.path(&format!("{}.json5", role.name()))
    }

    /// A peer with `me`'s Zenoh id that listens nowhere unless told (`-l`) and
    /// connects to the sockets of the roles it dials, with the low-latency
    /// transport, a short set-up time for the links it opens, `me`'s password for
    /// the processes it connects to, the dictionary of those that connect to it,
    /// and the access-control list.
    fn zenoh_config(
        &self,
        me: &Secrets,
        identities: &[Secrets],
        listens: bool,
    ) -> anyhow::Result<serde_json::Value> {
        let mut usrpwd = json!({ "user": me.role.name(), "password": me.password });
        if listens {
            usrpwd["dictionary_file"] = json!(self.users(me.role).display().to_string());
        }
        let connect: Vec<String> = Identity::ALL
            .iter()
            .filter(|&&other| me.role.dials(other))
            .map(|&other| self.endpoint(other))
            .collect();
        Ok(json!({
            "id": me.zid,
            "mode": "peer",
            "connect": { "endpoints": connect },
            "listen": { "endpoints": [] },
            "scouting": { "multicast": { "enabled": false } },
            "transport": {
                "unicast": {
                    "lowlatency": true,
                    "qos": { "enabled": false },
                    "open_timeout": OPEN_TIMEOUT_MS,
                },
                "auth": { "usrpwd": usrpwd },
            },
            "access_control": access_control(me.role, identities)?,
        }))
    }
}

/// The router's access-control list as `role`'s process applies it to the
/// sessions linked to it. A rule of the router's list speaks of what a subject
/// may send into the network (ingress) and receive from it (egress); a process
/// applies it to each of its links the same way. A subject is known by its
/// Zenoh id and, where it connected to this process, by its user name too
/// (Zenoh's usrpwd authenticates the connecting side only: the side that
/// connects sees no user name of the other; it knows the other by the socket
/// it dialled, in a folder only this user can write).
fn access_control(role: Identity, identities: &[Secrets]) -> anyhow::Result<serde_json::Value> {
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
    let subjects: Vec<serde_json::Value> = identities
        .iter()
        .map(|other| {
            let name = other.role.name();
            if role.dials(other.role) {
                json!({ "id": name, "zids": [other.zid] })
            } else {
                json!({ "id": name, "zids": [other.zid], "usernames": [name] })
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

/// 128 random bits from the kernel, as 32 hex digits (a password, or a Zenoh
/// id: the top bit set keeps it 32 digits long and never zero).
fn random_hex() -> anyhow::Result<String> {
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut bytes))
        .context("cannot read /dev/urandom for the run's secrets")?;
    bytes[0] |= 0x80;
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
        // Per role a configuration; dictionaries beside the plant and the
        // supervisor (they are connected to). No key: a Unix socket needs none.
        assert_eq!(files.len(), Identity::ALL.len() + 2, "{files:?}");
        assert_eq!(
            Identity::ALL.len(),
            5,
            "plant, two agents, supervisor, operator"
        );
        for file in &files {
            assert_eq!(mode(file), 0o600, "{}", file.display());
        }
        let mut zids = Vec::new();
        for role in Identity::ALL {
            let config = zenoh::Config::from_file(run.zenoh_file(role)).unwrap();
            assert_eq!(config.get_json("access_control/enabled").unwrap(), "true");
            zids.push(config.get_json("id").unwrap());
            let connect = config.get_json("connect/endpoints").unwrap();
            let dials: Vec<String> = Identity::ALL
                .iter()
                .filter(|&&other| role.dials(other))
                .map(|&other| run.endpoint(other))
                .collect();
            assert_eq!(connect, serde_json::to_string(&dials).unwrap(), "{role:?}");
        }
        zids.sort();
        zids.dedup();
        assert_eq!(zids.len(), Identity::ALL.len(), "a Zenoh id is shared");
        let plant_users = std::fs::read_to_string(run.users(Role::Plant.into())).unwrap();
        let users: Vec<&str> = plant_users
            .lines()
            .map(|l| l.split(':').next().unwrap())
            .collect();
        assert_eq!(users, ["agent1", "agent2", "supervisor", "operator"]);
        assert!(!run.users(Role::Agent(AgentId::One).into()).exists());
    }

    #[test]
    fn a_process_knows_the_roles_it_connects_to_by_their_zenoh_id_alone() {
        let dir = tempfile::tempdir().unwrap();
        let run = SecureRun::make(&dir.path().join("secure")).unwrap();
        let subject = |role: Identity, other: Identity| {
            let config = zenoh::Config::from_file(run.zenoh_file(role)).unwrap();
            let subjects: serde_json::Value =
                serde_json::from_str(&config.get_json("access_control/subjects").unwrap()).unwrap();
            let found = subjects
                .as_array()
                .unwrap()
                .iter()
                .find(|s| s["id"] == other.name())
                .unwrap()
                .clone();
            let other_zid = zenoh::Config::from_file(run.zenoh_file(other))
                .unwrap()
                .get_json("id")
                .unwrap();
            assert_eq!(
                found["zids"][0].to_string(),
                other_zid,
                "{role:?} {other:?}"
            );
            !found["usernames"].is_null()
        };
        for other in Identity::ALL {
            assert!(subject(Role::Plant.into(), other), "{other:?}");
        }
        assert!(!subject(Role::Supervisor.into(), Role::Plant.into()));
        assert!(subject(
            Role::Supervisor.into(),
            Role::Agent(AgentId::One).into()
        ));
        assert!(!subject(
            Role::Agent(AgentId::Two).into(),
            Role::Supervisor.into()
        ));
        assert!(subject(
            Role::Agent(AgentId::Two).into(),
            Role::Agent(AgentId::One).into()
        ));
    }

    #[test]
    fn a_folder_too_deep_for_a_socket_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let deep = dir.path().join("d".repeat(120));
        let error = SecureRun::make(&deep).err().expect("refused");
        let message = format!("{error:#}");
        assert!(message.contains("choose a shorter --out"), "{message}");
        assert!(!deep.exists(), "the folder was made before the refusal");
    }
}
