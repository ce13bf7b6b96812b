//! Typed publishers and subscribers: each message on its key, in its wire,
//! decoded or refused with its cause, and the liveliness tokens of the roles.

use anyhow::{bail, Context};
use hmc_protocol::{AliveKey, Cause, Claim, DecodeError, Keys, Message, Wire};
use std::marker::PhantomData;
use std::time::{Duration, Instant};
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Sample, SampleKind};
use zenoh::{Session, Wait};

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
