//! One replier of the raw pattern (`hmc bench-net --replier N`): it answers
//! each request inside its subscriber callback, as the agents do.

use super::keys::{publisher_alive_key, replier_alive_key, reply_key, request_key};
use super::raw::{zenoh_settings, STARTUP_TIMEOUT};
use crate::link;
use anyhow::bail;
use hmc_protocol::{AgentId, ForceSample, Wire};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::sample::SampleKind;
use zenoh::Wait;

/// A replier with nothing to answer for this long exits.
const REPLIER_IDLE: Duration = Duration::from_secs(30);

/// One replier of the raw pattern: answers each request inside the subscriber
/// callback, on its own reply key, until the benchmark goes away.
pub(super) fn replier(
    id: AgentId,
    endpoint: &str,
    namespace: &str,
    cfg: &[String],
    wire: Wire,
) -> anyhow::Result<()> {
    let session = zenoh_settings(namespace, None, Some(endpoint), cfg, wire).open(None)?;
    let reply = Arc::new(link::declare_publisher::<ForceSample>(
        &session,
        reply_key(namespace, id),
        wire,
    )?);
    let answered = Arc::new(AtomicU64::new(0));
    let (publisher, count) = (reply.clone(), answered.clone());
    session
        .declare_subscriber(request_key(namespace, id))
        .callback(move |sample| {
            if let Ok(request) = link::decode::<ForceSample>(&sample) {
                if let Err(error) = link::put(&publisher, &request) {
                    tracing::error!("{error:#}");
                }
                count.fetch_add(1, Ordering::Relaxed);
            }
        })
        .background()
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot subscribe to request {id}: {e}"))?;
    let (tx, events) = mpsc::channel();
    session
        .liveliness()
        .declare_subscriber(publisher_alive_key(namespace))
        .history(true)
        .callback(move |sample| {
            tx.send(sample.kind()).ok();
        })
        .background()
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot watch the benchmark's liveliness: {e}"))?;
    link::wait_matching(&reply, STARTUP_TIMEOUT)?;
    let _alive = link::declare_alive(&session, replier_alive_key(namespace, id))?;

    let started = Instant::now();
    let mut seen = false;
    let (mut last_count, mut last_change) = (0, Instant::now());
    loop {
        match events.recv_timeout(Duration::from_millis(200)) {
            Ok(SampleKind::Put) => seen = true,
            Ok(SampleKind::Delete) => return Ok(()),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => bail!("the Zenoh session closed"),
        }
        if !seen && started.elapsed() > STARTUP_TIMEOUT {
            bail!(
                "replier {id}: the benchmark did not appear within {} s",
                STARTUP_TIMEOUT.as_secs()
            );
        }
        let count = answered.load(Ordering::Relaxed);
        if count != last_count {
            (last_count, last_change) = (count, Instant::now());
        } else if last_change.elapsed() > REPLIER_IDLE {
            bail!(
                "replier {id}: no request for {} s, giving up",
                REPLIER_IDLE.as_secs()
            );
        }
    }
}
