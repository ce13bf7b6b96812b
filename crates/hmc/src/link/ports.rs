//! Ports on loopback for the processes of this host to listen on.

use anyhow::Context;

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
