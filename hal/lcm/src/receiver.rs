//! The receive thread shared by every LCM subscriber in this crate: read datagrams, drop those
//! from senders other than the configured peers, reassemble, hand each complete message with
//! its receive time (HAL clock) to a handler, count what is received, dropped, malformed and
//! foreign. Stops and joins when dropped.
//!
//! Datagrams the kernel dropped because the receive queue was full are counted from the
//! socket's `SO_RXQ_OVFL` counter, which arrives with the next datagram received.

use super::LcmError;
use super::reassembly::{Reassembler, ReassemblyConfig};
use dribble_hal::clock::monotonic_ns;
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6, UdpSocket};
use std::os::fd::AsRawFd;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// How often a blocked receive wakes up to check for shutdown.
const SHUTDOWN_POLL: Duration = Duration::from_millis(20);

/// Stack of a receive thread (it holds a 64 KiB datagram buffer on the heap, nothing deep).
pub const RECEIVER_STACK_BYTES: usize = 256 * 1024;

/// Counters of a receive thread.
#[derive(Debug, Default)]
pub struct LinkCounters {
    /// Datagrams received from an accepted sender.
    pub datagrams: AtomicU64,
    /// Datagrams that did not parse and messages the handler rejected.
    pub malformed: AtomicU64,
    /// Datagrams lost: dropped by the kernel (receive queue full), fragments of oversized
    /// messages, and partial messages evicted or discarded as inconsistent.
    pub dropped: AtomicU64,
    /// Datagrams from senders that are not among the configured peers (dropped unread).
    pub foreign: AtomicU64,
    /// Receive errors of the socket.
    pub socket_errors: AtomicU64,
}

/// Which senders a receive thread accepts: any, or the listed addresses (port 0 = any port of
/// that host).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct PeerFilter {
    peers: Vec<SocketAddr>,
}

impl PeerFilter {
    /// Every sender (multicast: the group is open to the subnet by design).
    pub fn any() -> Self {
        Self::default()
    }

    /// Only these senders.
    pub fn only(peers: Vec<SocketAddr>) -> Self {
        Self { peers }
    }

    /// Whether datagrams from `sender` are accepted.
    pub fn accepts(&self, sender: &SocketAddr) -> bool {
        self.peers.is_empty()
            || self
                .peers
                .iter()
                .any(|p| p.ip() == sender.ip() && (p.port() == 0 || p.port() == sender.port()))
    }
}

/// One datagram read with `recvmsg`.
struct Received {
    len: usize,
    sender: Option<SocketAddr>,
    /// The socket's cumulative kernel drop count, when the kernel attached it.
    kernel_drops: Option<u32>,
}

fn sender_address(storage: &libc::sockaddr_storage) -> Option<SocketAddr> {
    match libc::c_int::from(storage.ss_family) {
        libc::AF_INET => {
            // SAFETY: the family says the storage holds a sockaddr_in.
            let sin: &libc::sockaddr_in = unsafe { &*(&raw const *storage).cast() };
            Some(SocketAddr::V4(SocketAddrV4::new(
                Ipv4Addr::from(u32::from_be(sin.sin_addr.s_addr)),
                u16::from_be(sin.sin_port),
            )))
        }
        libc::AF_INET6 => {
            // SAFETY: the family says the storage holds a sockaddr_in6.
            let sin6: &libc::sockaddr_in6 = unsafe { &*(&raw const *storage).cast() };
            Some(SocketAddr::V6(SocketAddrV6::new(
                Ipv6Addr::from(sin6.sin6_addr.s6_addr),
                u16::from_be(sin6.sin6_port),
                sin6.sin6_flowinfo,
                sin6.sin6_scope_id,
            )))
        }
        _ => None,
    }
}

/// `recvmsg` one datagram into `buf`, with its sender and the kernel's drop counter.
fn receive(socket: &UdpSocket, buf: &mut [u8]) -> std::io::Result<Received> {
    // SAFETY: all-zero is a valid sockaddr_storage and msghdr.
    let mut storage: libc::sockaddr_storage = unsafe { core::mem::zeroed() };
    let mut iov = libc::iovec {
        iov_base: buf.as_mut_ptr().cast(),
        iov_len: buf.len(),
    };
    let mut control = [0u64; 8];
    // SAFETY: as above.
    let mut msg: libc::msghdr = unsafe { core::mem::zeroed() };
    msg.msg_name = (&raw mut storage).cast();
    msg.msg_namelen = core::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
    msg.msg_iov = &raw mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr().cast();
    msg.msg_controllen = core::mem::size_of_val(&control) as _;
    // SAFETY: every buffer `msg` points to lives for the call and has the length given.
    let n = unsafe { libc::recvmsg(socket.as_raw_fd(), &raw mut msg, 0) };
    if n < 0 {
        return Err(std::io::Error::last_os_error());
    }
    let mut kernel_drops = None;
    // SAFETY: the CMSG macros walk the control buffer the kernel filled within
    // `msg_controllen`; the counter is read unaligned.
    unsafe {
        let mut cmsg = libc::CMSG_FIRSTHDR(&raw const msg);
        while !cmsg.is_null() {
            if (*cmsg).cmsg_level == libc::SOL_SOCKET && (*cmsg).cmsg_type == libc::SO_RXQ_OVFL {
                kernel_drops = Some(core::ptr::read_unaligned(
                    libc::CMSG_DATA(cmsg).cast::<u32>(),
                ));
            }
            cmsg = libc::CMSG_NXTHDR(&raw const msg, cmsg);
        }
    }
    Ok(Received {
        len: n as usize,
        sender: sender_address(&storage),
        kernel_drops,
    })
}

/// Ask the kernel to report the socket's drop counter with every datagram.
fn enable_drop_counter(socket: &UdpSocket) -> std::io::Result<()> {
    let one: libc::c_int = 1;
    // SAFETY: setsockopt with a valid int option value.
    let rc = unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RXQ_OVFL,
            (&raw const one).cast(),
            core::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// A running receive thread.
pub struct ReceiverThread {
    counters: Arc<LinkCounters>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl ReceiverThread {
    /// Receive on `socket` until dropped, calling `on_message(channel, payload, received_ns)`
    /// for every complete message from a sender `peers` accepts; a handler returning `false`
    /// counts the message as malformed.
    pub fn spawn(
        name: &str,
        socket: UdpSocket,
        peers: PeerFilter,
        reassembly: ReassemblyConfig,
        mut on_message: impl FnMut(&str, &[u8], u64) -> bool + Send + 'static,
    ) -> Result<Self, LcmError> {
        socket.set_read_timeout(Some(SHUTDOWN_POLL))?;
        enable_drop_counter(&socket)?;
        let counters = Arc::new(LinkCounters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let (thread_counters, thread_stop) = (Arc::clone(&counters), Arc::clone(&stop));
        let thread = std::thread::Builder::new()
            .name(name.to_owned())
            .stack_size(RECEIVER_STACK_BYTES)
            .spawn(move || {
                let mut reassembler = Reassembler::new(reassembly);
                let mut buf = vec![0u8; 65_536];
                let c = &thread_counters;
                let mut kernel_drops = 0u64;
                while !thread_stop.load(Ordering::Relaxed) {
                    let received = match receive(&socket, &mut buf) {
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
                    if let Some(total) = received.kernel_drops {
                        kernel_drops = u64::from(total);
                    }
                    match received.sender.filter(|s| peers.accepts(s)) {
                        None => {
                            c.foreign.fetch_add(1, Ordering::Relaxed);
                        }
                        Some(sender) => {
                            c.datagrams.fetch_add(1, Ordering::Relaxed);
                            let received_ns = monotonic_ns();
                            let ok = match reassembler.push(sender, &buf[..received.len]) {
                                Ok(Some(m)) => on_message(m.channel, m.payload, received_ns),
                                Ok(None) => true,
                                Err(_) => false,
                            };
                            if !ok {
                                c.malformed.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                    }
                    let r = reassembler.stats();
                    c.dropped.store(
                        kernel_drops + r.oversize + r.evicted + r.inconsistent,
                        Ordering::Relaxed,
                    );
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
