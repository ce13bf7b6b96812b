//! Zenoh wiring shared by every process: the usual Zenoh settings (and the
//! words of their flags, for a child), opening a session, typed publishers and decoding of samples.

use crate::process::children::ToArgs;
use anyhow::{bail, Context};
use hmc_protocol::{AliveKey, Cause, Claim, DecodeError, Keys, Message, Wire, DEFAULT_NAMESPACE};
use std::marker::PhantomData;
use std::path::Path;
use std::time::{Duration, Instant};
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Sample, SampleKind};
use zenoh::{Session, Wait};

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ZenohMode {
    /// Connect to other peers directly.
    Peer,
    /// Connect through a router (`zenohd`).
    Client,
}

impl ZenohMode {
    /// The mode's name, as Zenoh's configuration and `--mode` spell it.
    pub fn name(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
        }
    }
}

/// The links of a Zenoh session, as zenoh's own examples take them: where to
/// connect, where to listen, scouting, and any configuration key. The router
/// takes these alone; every other process takes them within [`ZenohSettings`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Links {
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// Multicast scouting off.
    pub no_multicast_scouting: bool,
    /// Zenoh configuration items, `KEY:VALUE`.
    pub cfg: Vec<String>,
}

/// The Zenoh session of every hmc process but the router: the session mode,
/// its links and the namespace of the system (the configuration file comes
/// with the [`ConfigSources`](crate::node::settings::ConfigSources)). The tools
/// that only read (echo, topics, view) take these alone.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionSettings {
    /// The mode, if not the configuration file's (or Zenoh's default, peer).
    pub mode: Option<ZenohMode>,
    /// The links.
    pub links: Links,
    /// Key-expression namespace of the system.
    pub namespace: String,
}

impl Default for SessionSettings {
    fn default() -> Self {
        Self {
            mode: None,
            links: Links::default(),
            namespace: DEFAULT_NAMESPACE.to_string(),
        }
    }
}

/// [`SessionSettings`] and the wire of a process that publishes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ZenohSettings {
    /// The session.
    pub session: SessionSettings,
    /// The encoding of what the process publishes.
    pub wire: Wire,
}

impl std::ops::Deref for ZenohSettings {
    type Target = SessionSettings;
    fn deref(&self) -> &SessionSettings {
        &self.session
    }
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).expect("strings serialize")
}

/// Zenoh's defaults with the low-latency transport on (it needs QoS off): on
/// loopback it cut a lockstep tick from 231-253 us to 196-223 us (`hmc bench-net`,
/// three rounds). A Zenoh configuration file replaces these defaults entirely;
/// `--cfg` overrides either.
fn low_latency_defaults() -> anyhow::Result<zenoh::Config> {
    let mut config = zenoh::Config::default();
    for (key, value) in [
        ("transport/unicast/lowlatency", "true"),
        ("transport/unicast/qos/enabled", "false"),
    ] {
        config
            .insert_json5(key, value)
            .map_err(|e| anyhow::anyhow!("invalid Zenoh setting {key} = {value}: {e}"))?;
    }
    Ok(config)
}

impl SessionSettings {
    /// The key expressions of this system.
    pub fn keys(&self) -> Keys {
        Keys::new(&self.namespace)
    }

    /// The Zenoh configuration: the file (if any), then the flags on top.
    pub fn zenoh_config(&self, file: Option<&Path>) -> anyhow::Result<zenoh::Config> {
        let mut config = self.links.zenoh_config(file)?;
        if let Some(mode) = self.mode {
            let mode = format!("\"{}\"", mode.name());
            config
                .insert_json5("mode", &mode)
                .map_err(|e| anyhow::anyhow!("invalid Zenoh setting mode = {mode}: {e}"))?;
        }
        Ok(config)
    }

    /// Opens the session.
    pub fn open(&self, file: Option<&Path>) -> anyhow::Result<Session> {
        open_session(self.zenoh_config(file)?)
    }

    /// Opens the session of a process of the system (plant, agent, supervisor):
    /// links that take no message longer than a run's, and in client mode the
    /// router watched (see [`check_router`]).
    pub fn open_watched(&self, file: Option<&Path>, listen: Listen) -> anyhow::Result<Session> {
        let mut config = self.zenoh_config(file)?;
        let told = file.is_some()
            || !self.links.listen.is_empty()
            || self.links.cfg.iter().any(|item| item.starts_with("listen"));
        if listen == Listen::NowhereUnlessTold && !told {
            config
                .insert_json5("listen/endpoints", "[]")
                .map_err(|e| anyhow::anyhow!("invalid Zenoh setting listen/endpoints: {e}"))?;
        }
        cap_link_messages(&mut config)?;
        let client = config.get_json("mode").is_ok_and(|m| m == "\"client\"");
        let endpoints = config
            .get_json("connect/endpoints")
            .ok()
            .and_then(|json| serde_json::from_str::<Vec<String>>(&json).ok())
            .map_or_else(|| "its endpoints".to_string(), |e| e.join(", "));
        let session = open_session(config)?;
        if client {
            watch_router(&session, endpoints);
        }
        Ok(session)
    }
}

/// Where a process of the system listens when neither a Zenoh configuration
/// file nor `--listen` says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Listen {
    /// Where Zenoh's defaults listen (a peer: `tcp/[::]:0`, every interface).
    ZenohDefault,
    /// Nowhere: the process only connects (an agent: nothing can link to it,
    /// gossip included, so the two agents never share a link).
    NowhereUnlessTold,
}

/// The key of the largest message a link reassembles from fragments.
const LINK_MAX_MESSAGE: &str = "transport/link/rx/max_message_size";

/// Lowers what a link of a process of the system reassembles to the largest
/// message of a run ([`hmc_protocol::MAX_RUN_MESSAGE_BYTES`]; Zenoh's default is
/// 1 GiB): a larger sample is dropped by Zenoh before it takes memory. A lower
/// value of the configuration stays.
fn cap_link_messages(config: &mut zenoh::Config) -> anyhow::Result<()> {
    let cap = hmc_protocol::MAX_RUN_MESSAGE_BYTES;
    let current = config
        .get_json(LINK_MAX_MESSAGE)
        .ok()
        .and_then(|v| v.parse::<usize>().ok());
    if current.is_none_or(|c| c > cap) {
        config
            .insert_json5(LINK_MAX_MESSAGE, &cap.to_string())
            .map_err(|e| anyhow::anyhow!("invalid Zenoh setting {LINK_MAX_MESSAGE}: {e}"))?;
    }
    Ok(())
}

fn open_session(config: zenoh::Config) -> anyhow::Result<Session> {
    check_runtime()?;
    zenoh::open(config)
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))
}

/// Refuses a `ZENOH_RUNTIME` that runs Zenoh's receive tasks (`rx`) on the
/// runtime that drives its sockets (`net` connects them, `acc` accepts them).
/// Zenoh 1.10.2 then deadlocks: a receive task that holds the routing
/// tables' lock writes to a link (gossip, declarations) and waits for the
/// socket, while the runtime's one worker, which would poll the socket, waits
/// for that lock in another receive task (docs/realtime.md, "Zenoh's runtimes").
pub fn check_runtime() -> anyhow::Result<()> {
    use std::borrow::Borrow;
    use zenoh_runtime::{RuntimeParam, ZRuntime};
    if std::env::var_os(zenoh_runtime::ZENOH_RUNTIME_ENV).is_none() {
        return Ok(());
    }
    let runs_on = |runtime: ZRuntime| {
        let param: &RuntimeParam = runtime.borrow();
        param.handover.unwrap_or(runtime)
    };
    let rx = runs_on(ZRuntime::RX);
    for (sockets, name) in [(ZRuntime::Net, "net"), (ZRuntime::Acceptor, "acc")] {
        if runs_on(sockets) == rx {
            bail!(
                "ZENOH_RUNTIME runs Zenoh's receive tasks (rx) on the runtime that drives its sockets ({name}): Zenoh 1.10.2 can deadlock there (docs/realtime.md); hand rx over to neither net nor acc, or leave ZENOH_RUNTIME unset"
            );
        }
    }
    Ok(())
}

/// How often a client looks at its link to the router.
const ROUTER_POLL: Duration = Duration::from_millis(50);

/// How long a process that failed waits to learn whether the router's loss
/// was the cause: the loss drops every token learnt through it at once, which
/// can reach a node's loop before [`ROUTER_POLL`] sees the link gone.
const ROUTER_GRACE: Duration = Duration::from_millis(300);

/// Whether a router is watched, and what was lost once it was.
static ROUTER: std::sync::OnceLock<std::sync::OnceLock<String>> = std::sync::OnceLock::new();

/// Starts a thread that looks every [`ROUTER_POLL`] at the routers `session`
/// (a client) is connected to, and notes their loss (once it had one) as "lost the router at
/// `endpoints`" for [`check_router`].
fn watch_router(session: &Session, endpoints: String) {
    let info = session.info();
    let lost = ROUTER.get_or_init(std::sync::OnceLock::new);
    let watch = move || {
        let mut seen = false;
        loop {
            let connected = info.routers_zid().wait().next().is_some();
            if seen && !connected {
                tracing::warn!("lost the router at {endpoints}");
                lost.get_or_init(|| format!("lost the router at {endpoints}"));
                return;
            }
            seen |= connected;
            std::thread::sleep(ROUTER_POLL);
        }
    };
    if let Err(error) = std::thread::Builder::new()
        .name("hmc-router-watch".to_string())
        .spawn(watch)
    {
        tracing::warn!("cannot watch the link to the router: {error}");
    }
}

/// `Err("lost the router at ...")` once a watched client lost its router.
pub fn check_router() -> anyhow::Result<()> {
    match ROUTER.get().and_then(|lost| lost.get()) {
        Some(lost) => bail!("{lost}"),
        None => Ok(()),
    }
}

/// `error`, led by the router's loss if a watched client lost it by now or
/// within [`ROUTER_GRACE`] (what the process saw first was its consequence).
pub fn blame_router(error: anyhow::Error) -> anyhow::Error {
    let Some(lost) = ROUTER.get() else {
        return error;
    };
    let until = Instant::now() + ROUTER_GRACE;
    while lost.get().is_none() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(10));
    }
    match lost.get() {
        Some(lost) if !format!("{error:#}").contains(lost.as_str()) => error.context(lost.clone()),
        _ => error,
    }
}

impl ToArgs for SessionSettings {
    fn to_args(&self) -> Vec<String> {
        let mut words = Vec::new();
        if let Some(mode) = self.mode {
            words.push(format!("--mode={}", mode.name()));
        }
        words.extend(self.links.to_args());
        words.push(format!("--namespace={}", self.namespace));
        words
    }
}

impl ToArgs for ZenohSettings {
    fn to_args(&self) -> Vec<String> {
        let mut words = self.session.to_args();
        words.push(format!("--wire={}", self.wire));
        words
    }
}

impl ToArgs for Links {
    fn to_args(&self) -> Vec<String> {
        let mut words = Vec::new();
        words.extend(self.connect.iter().map(|e| format!("--connect={e}")));
        words.extend(self.listen.iter().map(|e| format!("--listen={e}")));
        if self.no_multicast_scouting {
            words.push("--no-multicast-scouting".to_string());
        }
        words.extend(self.cfg.iter().map(|item| format!("--cfg={item}")));
        words
    }
}

impl Links {
    /// The Zenoh configuration: the file (if any), then the flags on top.
    pub fn zenoh_config(&self, file: Option<&Path>) -> anyhow::Result<zenoh::Config> {
        let mut config = match file {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| {
                anyhow::anyhow!("invalid Zenoh configuration {}: {e}", path.display())
            })?,
            None => low_latency_defaults()?,
        };
        let mut insert = |key: &str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| anyhow::anyhow!("invalid Zenoh setting {key} = {value}: {e}"))
        };
        if !self.connect.is_empty() {
            insert("connect/endpoints", json_list(&self.connect))?;
        }
        if !self.listen.is_empty() {
            insert("listen/endpoints", json_list(&self.listen))?;
        }
        if self.no_multicast_scouting {
            insert("scouting/multicast/enabled", "false".to_string())?;
        }
        for item in &self.cfg {
            let Some((key, value)) = item.split_once(':') else {
                bail!("--cfg {item}: expected KEY:VALUE, e.g. scouting/multicast/enabled:false");
            };
            insert(key, value.to_string())?;
        }
        Ok(config)
    }
}

/// A publisher of message type `M` on one key, in one [`Wire`].
pub struct Out<M> {
    publisher: Publisher<'static>,
    wire: Wire,
    message: PhantomData<fn(&M)>,
}

/// A publisher of message type `M` on `key`: reliable delivery (blocking on
/// congestion, so that no sample is dropped), express (no batching), real-time
/// priority, and an encoding that names the wire and the message type.
pub fn declare_publisher<M: Message>(
    session: &Session,
    key: String,
    wire: Wire,
) -> anyhow::Result<Out<M>> {
    let publisher = session
        .declare_publisher(key.clone())
        .encoding(M::encoding_on(wire))
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot declare publisher on {key}: {e}"))?;
    Ok(Out {
        publisher,
        wire,
        message: PhantomData,
    })
}

/// Publishes `message`.
pub fn put<M: Message>(out: &Out<M>, message: &M) -> anyhow::Result<()> {
    out.publisher
        .put(message.encode_on(out.wire))
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot publish on {}: {e}", out.publisher.key_expr()))
}

/// Decodes a sample's payload as `M`, by the wire its encoding names; one
/// longer than `M` can be is refused before it is copied.
pub fn decode<M: Message>(sample: &Sample) -> Result<M, DecodeError> {
    hmc_protocol::check_size::<M>(sample.payload().len())?;
    M::decode_as(&sample.encoding().to_string(), &sample.payload().to_bytes())
}

/// Waits until `publisher` has at least one matching subscriber, so that the
/// first publications are not lost before routes exist.
pub fn wait_matching<M>(out: &Out<M>, timeout: Duration) -> anyhow::Result<()> {
    let publisher = &out.publisher;
    let deadline = Instant::now() + timeout;
    loop {
        if is_matched(out)? {
            return Ok(());
        }
        if Instant::now() >= deadline {
            bail!(
                "no subscriber for {} after {:.1} s: is the process that reads it running and connected?",
                publisher.key_expr(),
                timeout.as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Whether `out` has a matching subscriber now.
pub fn is_matched<M>(out: &Out<M>) -> anyhow::Result<bool> {
    let publisher = &out.publisher;
    Ok(publisher
        .matching_status()
        .wait()
        .map_err(|e| anyhow::anyhow!("matching status of {}: {e}", publisher.key_expr()))?
        .matching())
}

/// Declares the liveliness token of a process.
pub fn declare_alive(
    session: &Session,
    key: String,
) -> anyhow::Result<zenoh::liveliness::LivelinessToken> {
    session
        .liveliness()
        .declare_token(key.clone())
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot declare liveliness token {key}: {e}"))
        .context("liveliness")
}

/// Subscribes to `key` in the background: every sample goes to `deliver`,
/// decoded as `M` or with the reason it does not decode.
pub fn subscribe_decoded<M: Message>(
    session: &Session,
    key: String,
    deliver: impl Fn(Result<M, DecodeError>) + Send + Sync + 'static,
) -> anyhow::Result<()> {
    session
        .declare_subscriber(key.clone())
        .callback(move |sample| deliver(decode::<M>(&sample)))
        .background()
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot subscribe to {key}: {e}"))
}

/// What a node's loop receives: its inputs, and a sample that did not decode
/// (cause, detail), which the protocol's machines count and log once.
pub trait Inbox: Send + 'static {
    /// A sample that did not decode.
    fn malformed(cause: Cause, detail: String) -> Self;
}

impl Inbox for hmc_protocol::machine::PlantInput {
    fn malformed(cause: Cause, detail: String) -> Self {
        Self::Malformed(cause, detail)
    }
}

impl Inbox for hmc_protocol::machine::SupervisorInput {
    fn malformed(cause: Cause, detail: String) -> Self {
        Self::Malformed(cause, detail)
    }
}

/// Subscribes to `key` in the background and sends each sample to `tx`: as
/// `input(message)` when it decodes as `M`, else as `malformed(cause, detail)`.
pub fn forward<M: Message, I: Inbox>(
    session: &Session,
    key: String,
    tx: &std::sync::mpsc::Sender<I>,
    input: impl Fn(M) -> I + Send + Sync + 'static,
) -> anyhow::Result<()> {
    let tx = tx.clone();
    subscribe_decoded(session, key, move |decoded: Result<M, _>| {
        let event = match decoded {
            Ok(message) => input(message),
            Err(error) => I::malformed(error.cause(), error.to_string()),
        };
        drop(tx.send(event));
    })
}

/// Watches the liveliness tokens matching `key_expr` in the background (those
/// alive already first, if `history`): each claim of a role goes to `deliver`
/// with `true` when it appears and `false` when it goes, a foreign key with
/// the reason it is one.
pub fn watch_claims(
    session: &Session,
    keys: &Keys,
    key_expr: String,
    history: bool,
    deliver: impl Fn(Result<(Claim, bool), String>) + Send + Sync + 'static,
) -> anyhow::Result<()> {
    let keys = keys.clone();
    session
        .liveliness()
        .declare_subscriber(key_expr.clone())
        .history(history)
        .callback(move |sample| {
            let appeared = sample.kind() == SampleKind::Put;
            match keys.classify_alive(sample.key_expr().as_str()) {
                AliveKey::Claim(claim) => deliver(Ok((claim, appeared))),
                AliveKey::Foreign(why) => deliver(Err(why)),
            }
        })
        .background()
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot watch the liveliness tokens {key_expr}: {e}"))
}

/// `tcp/127.0.0.1:PORT` with a port that was free a moment ago: an endpoint for
/// a process on this host to listen on.
pub fn loopback_endpoint() -> anyhow::Result<String> {
    Ok(format!("tcp/127.0.0.1:{}", free_loopback_port()?))
}

/// A loopback port free for TCP and UDP a moment ago, from outside the
/// kernel's ephemeral range: a port the kernel picked for `bind(0)` and
/// released again can go to any other socket's `connect` (or the next
/// `bind(0)`) before the process it is meant for binds it. Processes start
/// at different places of the range, and one hands out each port once.
pub fn free_loopback_port() -> anyhow::Result<u16> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static HANDED_OUT: AtomicU64 = AtomicU64::new(0);
    let (first, count) = ports_outside_the_ephemeral_range();
    let start = u64::from(std::process::id()) * 977;
    (0..count)
        .find_map(|_| {
            let n = HANDED_OUT.fetch_add(1, Ordering::Relaxed);
            let port = u16::try_from(first + (start + n) % count).ok()?;
            std::net::TcpListener::bind(("127.0.0.1", port)).ok()?;
            std::net::UdpSocket::bind(("127.0.0.1", port)).ok()?;
            Some(port)
        })
        .context("no free port on loopback outside the ephemeral range")
}

/// The first port and the number of ports of the larger stretch of
/// 1024..=65535 that lies outside `/proc/sys/net/ipv4/ip_local_port_range`.
fn ports_outside_the_ephemeral_range() -> (u64, u64) {
    let (low, high) = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|range| {
            let mut bounds = range.split_whitespace().map(str::parse::<u64>);
            Some((bounds.next()?.ok()?, bounds.next()?.ok()?))
        })
        .unwrap_or((32768, 60999));
    let below = low.saturating_sub(1024);
    let above = 65535u64.saturating_sub(high);
    if below >= above {
        (1024, below.max(1))
    } else {
        (high + 1, above)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// The Zenoh configuration files of `launch/zenoh/` (see docs/multi-host.md).
    fn launch_files() -> Vec<PathBuf> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch/zenoh");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|entry| entry.unwrap().path())
            .filter(|path| path.extension().is_some_and(|e| e == "json5"))
            .collect();
        files.sort();
        files
    }

    fn get(config: &zenoh::Config, key: &str) -> String {
        config
            .get_json(key)
            .unwrap_or_else(|e| panic!("{key}: {e}"))
    }

    #[test]
    fn every_launch_file_loads_with_the_intended_settings() {
        let files = launch_files();
        let names: Vec<String> = files
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "agent-peer.json5",
                "client.json5",
                "plant-peer.json5",
                "router.json5",
                "supervisor-peer.json5"
            ]
        );
        for (path, name) in files.iter().zip(&names) {
            let config = ZenohSettings::default()
                .zenoh_config(Some(path))
                .unwrap_or_else(|e| panic!("{name}: {e:#}"));
            assert_eq!(
                get(&config, "scouting/multicast/enabled"),
                "false",
                "{name}"
            );
            let (mode, listen) = match name.as_str() {
                "plant-peer.json5" => ("peer", Some(r#"["tcp/0.0.0.0:7447"]"#)),
                "supervisor-peer.json5" => ("peer", Some(r#"["tcp/0.0.0.0:7448"]"#)),
                "agent-peer.json5" => ("peer", Some("[]")),
                "router.json5" => ("router", Some(r#"["tcp/0.0.0.0:7447"]"#)),
                // A client listens nowhere unless told to.
                "client.json5" => ("client", None),
                other => panic!("unexpected file {other}"),
            };
            assert_eq!(get(&config, "mode"), format!("\"{mode}\""), "{name}");
            // No file names a host: connect endpoints come with -e.
            assert_eq!(get(&config, "connect/endpoints"), "[]", "{name}");
            if let Some(listen) = listen {
                assert_eq!(get(&config, "listen/endpoints"), listen, "{name}");
            }
        }
    }

    #[test]
    fn flags_win_over_a_launch_file() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch/zenoh");
        let flags = Links {
            connect: vec![
                "tcp/198.51.100.1:7447".to_string(),
                "tcp/198.51.100.4:7448".to_string(),
            ],
            listen: vec!["tcp/198.51.100.2:7449".to_string()],
            ..Links::default()
        };
        let config = flags
            .zenoh_config(Some(&dir.join("agent-peer.json5")))
            .unwrap();
        assert_eq!(
            get(&config, "connect/endpoints"),
            r#"["tcp/198.51.100.1:7447","tcp/198.51.100.4:7448"]"#
        );
        assert_eq!(
            get(&config, "listen/endpoints"),
            r#"["tcp/198.51.100.2:7449"]"#
        );

        let client = Links {
            connect: vec!["tcp/198.51.100.10:7447".to_string()],
            ..Links::default()
        }
        .zenoh_config(Some(&dir.join("client.json5")))
        .unwrap();
        assert_eq!(get(&client, "mode"), "\"client\"");
        assert_eq!(get(&client, "connect/timeout_ms"), "30000");
        assert_eq!(
            get(&client, "connect/endpoints"),
            r#"["tcp/198.51.100.10:7447"]"#
        );
    }

    #[test]
    fn a_per_mode_endpoint_object_parses_too() {
        let path = std::env::temp_dir().join(format!("hmc-per-mode-{}.json5", std::process::id()));
        std::fs::write(
            &path,
            r#"{ mode: "peer", listen: { endpoints: { peer: ["tcp/127.0.0.1:0"], router: ["tcp/127.0.0.1:7447"] } } }"#,
        )
        .unwrap();
        let config = ZenohSettings::default().zenoh_config(Some(&path));
        std::fs::remove_file(&path).ok();
        let listen = get(&config.unwrap(), "listen/endpoints");
        assert!(
            listen.contains("\"peer\":[\"tcp/127.0.0.1:0\"]"),
            "{listen}"
        );
    }
}
