//! The four processes of one system (plant, agents 1 and 2, supervisor),
//! started by a builder and handed back as named guards.

use super::{free_port, namespace, Proc, AGENT, HMC, PLANT};
use hmc_protocol::AgentId;
use std::process::{Command, Output};
use std::time::Duration;

/// One process of the system: the protocol's own role.
pub use hmc_protocol::Role;

/// How a test starts the process of a [`Role`].
pub trait RoleProcess: Copy {
    /// 0 to 3: plant, agent 1, agent 2, supervisor.
    fn index(self) -> usize;

    /// Its binary, with the subcommand or `--id` it takes: `hmc-plant`,
    /// `hmc-agent --id=N`, `hmc supervise`.
    fn command(self) -> Command {
        let mut command = Command::new(self.program());
        command.args(self.subcommand());
        command
    }

    /// Its binary.
    fn program(self) -> &'static str;

    /// The words before its flags: none, `--id=N`, `supervise`.
    fn subcommand(self) -> Vec<String>;

    /// Its name in messages: plant, agent 1, agent 2, supervisor.
    fn name(self) -> String;
}

impl RoleProcess for Role {
    fn index(self) -> usize {
        match self {
            Role::Plant => 0,
            Role::Agent(id) => 1 + id.index(),
            Role::Supervisor => 3,
        }
    }

    fn program(self) -> &'static str {
        match self {
            Role::Plant => PLANT,
            Role::Agent(_) => AGENT,
            Role::Supervisor => HMC,
        }
    }

    fn subcommand(self) -> Vec<String> {
        match self {
            Role::Plant => Vec::new(),
            Role::Agent(id) => vec![format!("--id={id}")],
            Role::Supervisor => vec!["supervise".to_string()],
        }
    }

    fn name(self) -> String {
        self.to_string()
    }
}

/// How the processes find each other.
enum Links {
    /// Peers on loopback: the plant and the supervisor listen, the agents
    /// connect to both, the supervisor to the plant.
    Peers,
    /// Clients of the router at this endpoint.
    ClientsOf(String),
    /// The test gives every `-l` and `-e` itself.
    Given,
}

/// Builds the commands of a system in a Zenoh namespace of its own.
pub struct Builder {
    namespace: String,
    plant: String,
    supervisor: String,
    links: Links,
    args: [Vec<String>; 4],
    log: [String; 4],
}

/// The running system; every process is killed and reaped when it is dropped.
pub struct System {
    pub plant: Proc,
    pub agent1: Proc,
    pub agent2: Proc,
    pub supervisor: Proc,
}

impl System {
    /// A builder of peers on loopback in namespace `hmc-NAME-PID`, logging warnings.
    pub fn builder(name: &str) -> Builder {
        let endpoint = || format!("tcp/127.0.0.1:{}", free_port());
        Builder {
            namespace: namespace(name),
            plant: endpoint(),
            supervisor: endpoint(),
            links: Links::Peers,
            args: Default::default(),
            log: std::array::from_fn(|_| "warn".to_string()),
        }
    }

    /// The guard of `role`.
    pub fn get(&mut self, role: Role) -> &mut Proc {
        match role {
            Role::Plant => &mut self.plant,
            Role::Agent(AgentId::One) => &mut self.agent1,
            Role::Agent(AgentId::Two) => &mut self.agent2,
            Role::Supervisor => &mut self.supervisor,
        }
    }

    /// The stderr of every process so far, for a failure message.
    pub fn logs(&mut self) -> String {
        let mut text = String::new();
        for role in [
            Role::Plant,
            Role::Agent(AgentId::One),
            Role::Agent(AgentId::Two),
            Role::Supervisor,
        ] {
            let process = self.get(role);
            let log = process.stderr();
            text += &format!("--- {} stderr:\n{log}", process.name());
        }
        text
    }

    /// Waits up to `limit` for `role` to exit and asserts that it succeeded
    /// (with the stderr of every process if not); its output.
    pub fn expect_success(&mut self, role: Role, limit: Duration) -> Output {
        let output = self.get(role).output(limit);
        let name = role.name();
        let Some(output) = output else {
            panic!("{name} still running after {limit:?}\n{}", self.logs());
        };
        assert!(
            output.status.success(),
            "{name}: {}\n{}",
            output.status,
            self.logs()
        );
        output
    }
}

impl Builder {
    /// Every process a client of the router at `endpoint`.
    pub fn clients_of(mut self, endpoint: &str) -> Self {
        self.links = Links::ClientsOf(endpoint.to_string());
        self
    }

    /// No `-l` or `-e` from the builder: the test gives them.
    pub fn given_links(mut self) -> Self {
        self.links = Links::Given;
        self
    }

    /// More arguments of `role`'s command.
    pub fn args<I>(mut self, role: Role, args: I) -> Self
    where
        I: IntoIterator,
        I::Item: Into<String>,
    {
        self.args[role.index()].extend(args.into_iter().map(Into::into));
        self
    }

    pub fn plant_args<I: IntoIterator<Item: Into<String>>>(self, args: I) -> Self {
        self.args(Role::Plant, args)
    }

    /// More arguments of agent `id`.
    pub fn agent_args<I: IntoIterator<Item: Into<String>>>(self, id: AgentId, args: I) -> Self {
        self.args(Role::Agent(id), args)
    }

    /// More arguments of both agents.
    pub fn agents_args<I>(self, args: I) -> Self
    where
        I: IntoIterator<Item: Into<String>>,
    {
        let args: Vec<String> = args.into_iter().map(Into::into).collect();
        self.agent_args(AgentId::One, args.clone())
            .agent_args(AgentId::Two, args)
    }

    pub fn supervisor_args<I: IntoIterator<Item: Into<String>>>(self, args: I) -> Self {
        self.args(Role::Supervisor, args)
    }

    /// `RUST_LOG` of `role` (`warn` unless told).
    pub fn log(mut self, role: Role, filter: &str) -> Self {
        self.log[role.index()] = filter.to_string();
        self
    }

    /// `RUST_LOG` of every process.
    pub fn log_all(mut self, filter: &str) -> Self {
        self.log = std::array::from_fn(|_| filter.to_string());
        self
    }

    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// The plant's endpoint (the peers' plant listens on it).
    pub fn plant_endpoint(&self) -> &str {
        &self.plant
    }

    /// The supervisor's endpoint (the peers' supervisor listens on it).
    pub fn supervisor_endpoint(&self) -> &str {
        &self.supervisor
    }

    /// The command of `role`: its binary, the links, the namespace and its arguments.
    pub fn command(&self, role: Role) -> Command {
        let mut command = role.command();
        let (plant, supervisor) = (self.plant.as_str(), self.supervisor.as_str());
        match &self.links {
            Links::Peers => {
                command.args(["--mode", "peer"]).args(match role {
                    Role::Plant => vec!["-l", plant],
                    Role::Agent(_) => vec!["-e", plant, "-e", supervisor],
                    Role::Supervisor => vec!["-l", supervisor, "-e", plant],
                });
            }
            Links::ClientsOf(router) => {
                command.args(["--mode", "client", "-e", router]);
            }
            Links::Given => {
                command.args(["--mode", "peer"]);
            }
        }
        command
            .args(["--no-multicast-scouting", "--namespace", &self.namespace])
            .args(&self.args[role.index()])
            .env("RUST_LOG", &self.log[role.index()]);
        command
    }

    /// Starts the process of `role`.
    pub fn start_role(&self, role: Role) -> Proc {
        Proc::start(&role.name(), &mut self.command(role))
    }

    /// Starts the plant, the agents and the supervisor, in that order.
    pub fn start(&self) -> System {
        System {
            plant: self.start_role(Role::Plant),
            agent1: self.start_role(Role::Agent(AgentId::One)),
            agent2: self.start_role(Role::Agent(AgentId::Two)),
            supervisor: self.start_role(Role::Supervisor),
        }
    }
}
