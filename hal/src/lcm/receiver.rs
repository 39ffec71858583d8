//! The receive thread shared by every LCM subscriber in this crate: read datagrams, reassemble,
//! hand each complete message with its receive time (HAL clock) to a handler, count what is
//! dropped. Stops and joins when dropped.

use super::LcmError;
use super::convert::monotonic_ns;
use super::reassembly::{Reassembler, ReassemblyConfig};
use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// How often a blocked receive wakes up to check for shutdown.
const SHUTDOWN_POLL: Duration = Duration::from_millis(20);

/// Counters of a receive thread.
#[derive(Debug, Default)]
pub struct LinkCounters {
    /// Datagrams received.
    pub datagrams: AtomicU64,
    /// Datagrams that did not parse and messages the handler rejected.
    pub malformed: AtomicU64,
    /// Receive errors of the socket.
    pub socket_errors: AtomicU64,
}

/// A running receive thread.
pub struct ReceiverThread {
    counters: Arc<LinkCounters>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl ReceiverThread {
    /// Receive on `socket` until dropped, calling `on_message(channel, payload, received_ns)`
    /// for every complete message; a handler returning `false` counts the message as
    /// malformed.
    pub fn spawn(
        name: &str,
        socket: UdpSocket,
        reassembly: ReassemblyConfig,
        mut on_message: impl FnMut(&str, &[u8], u64) -> bool + Send + 'static,
    ) -> Result<Self, LcmError> {
        socket.set_read_timeout(Some(SHUTDOWN_POLL))?;
        let counters = Arc::new(LinkCounters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let (thread_counters, thread_stop) = (Arc::clone(&counters), Arc::clone(&stop));
        let thread = std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || {
                let mut reassembler = Reassembler::new(reassembly);
                let mut buf = vec![0u8; 65_536];
                let c = &thread_counters;
                while !thread_stop.load(Ordering::Relaxed) {
                    let (len, sender) = match socket.recv_from(&mut buf) {
                        Ok(r) => r,
                        Err(e)
                            if matches!(
                                e.kind(),
                                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                            ) =>
                        {
                            continue;
                        }
                        Err(_) => {
                            c.socket_errors.fetch_add(1, Ordering::Relaxed);
                            std::thread::sleep(Duration::from_millis(5));
                            continue;
                        }
                    };
                    c.datagrams.fetch_add(1, Ordering::Relaxed);
                    let received_ns = monotonic_ns();
                    let ok = match reassembler.push(sender, &buf[..len]) {
                        Ok(Some(m)) => on_message(m.channel, m.payload, received_ns),
                        Ok(None) => true,
                        Err(_) => false,
                    };
                    if !ok {
                        c.malformed.fetch_add(1, Ordering::Relaxed);
                    }
                }
            })?;
        Ok(Self {
            counters,
            stop,
            thread: Some(thread),
        })
    }

    /// The thread's counters.
    pub fn counters(&self) -> &LinkCounters {
        &self.counters
    }
}

impl Drop for ReceiverThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
