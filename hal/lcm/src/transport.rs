//! LCM over UDP: the provider URL and the sockets.
//!
//! Two forms of URL:
//! * `udpm://GROUP:PORT?ttl=N[&recv_buf_size=N]` — the reference multicast provider (the
//!   deployment default is [`DEFAULT_URL`], which the `lcm_position` bridge uses). Messages go to
//!   the group; the receive socket binds `GROUP:PORT` with `SO_REUSEADDR` and joins the group, as
//!   `lcm_udpm.c` does, so other LCM processes on the host keep working.
//! * `udp://HOST:PORT?bind=HOST:PORT[&peer=HOST:PORT]...` — unicast, for tests and
//!   point-to-point links: messages are sent to `HOST:PORT` from the one socket bound to `bind`
//!   (the configured address only, never `0.0.0.0` unless `bind` says so), received on it, and
//!   accepted only from the peers: `HOST:PORT` itself unless `peer` options name others (port 0
//!   = any port of that host). Datagrams from anyone else are counted as foreign and dropped.
//!   The datagrams are the same as over multicast.
//!
//! Over multicast the send socket is connected to the group, so it accepts no datagram from
//! anyone (it is never a second way in). Sends never block: `MSG_DONTWAIT`, a full send buffer
//! is an error for that message.

use super::LcmError;
use super::datagram::{FragmentPolicy, MAX_DATAGRAM_LEN, publish_datagrams};
use super::receiver::PeerFilter;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::os::fd::AsRawFd;
use std::str::FromStr;

/// The reference implementation's default provider.
pub const DEFAULT_URL: &str = "udpm://239.255.76.67:7667?ttl=0";

/// Where LCM traffic goes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LcmUrl {
    /// The reference multicast provider.
    Multicast {
        /// Multicast group.
        group: Ipv4Addr,
        /// UDP port.
        port: u16,
        /// Multicast TTL: 0 stays on the host, 1 on the subnet.
        ttl: u32,
        /// Requested `SO_RCVBUF`, bytes.
        recv_buf_size: Option<usize>,
    },
    /// Unicast: send to `target` from `bind`, receive on `bind` from `peers` only.
    Unicast {
        /// Where published messages go.
        target: SocketAddr,
        /// The local address messages are sent from and received on.
        bind: SocketAddr,
        /// The senders accepted (empty: `target` only); port 0 accepts any port of the host.
        peers: Vec<SocketAddr>,
    },
}

fn url_error(url: &str, reason: &'static str) -> LcmError {
    LcmError::Url {
        url: url.to_owned(),
        reason,
    }
}

impl FromStr for LcmUrl {
    type Err = LcmError;

    fn from_str(url: &str) -> Result<Self, LcmError> {
        let (scheme, rest) = url
            .split_once("://")
            .ok_or_else(|| url_error(url, "missing `scheme://`"))?;
        let (address, query) = rest.split_once('?').unwrap_or((rest, ""));
        let options = query.split('&').filter(|kv| !kv.is_empty()).map(|kv| {
            let (k, v) = kv.split_once('=').unwrap_or((kv, ""));
            (k, v)
        });
        match scheme {
            "udpm" => {
                let (group, port) = match address {
                    "" => ("239.255.76.67", "7667"),
                    a => a.split_once(':').unwrap_or((a, "7667")),
                };
                let group = if group.is_empty() {
                    Ipv4Addr::new(239, 255, 76, 67)
                } else {
                    group
                        .parse()
                        .map_err(|_| url_error(url, "group is not an IPv4 address"))?
                };
                if !group.is_multicast() {
                    return Err(url_error(url, "group is not a multicast address"));
                }
                let port = port
                    .parse()
                    .map_err(|_| url_error(url, "port is not a number"))?;
                let (mut ttl, mut recv_buf_size) = (0, None);
                for (key, value) in options {
                    match key {
                        "ttl" => {
                            ttl = value
                                .parse()
                                .map_err(|_| url_error(url, "ttl is not a number"))?
                        }
                        "recv_buf_size" => {
                            recv_buf_size = Some(
                                value
                                    .parse()
                                    .map_err(|_| url_error(url, "recv_buf_size is not a number"))?,
                            )
                        }
                        _ => return Err(url_error(url, "unknown option")),
                    }
                }
                Ok(LcmUrl::Multicast {
                    group,
                    port,
                    ttl,
                    recv_buf_size,
                })
            }
            "udp" => {
                let target = address
                    .parse()
                    .map_err(|_| url_error(url, "target is not HOST:PORT"))?;
                let (mut bind, mut peers) = (None, Vec::new());
                for (key, value) in options {
                    match key {
                        "bind" => {
                            bind = Some(
                                value
                                    .parse()
                                    .map_err(|_| url_error(url, "bind is not HOST:PORT"))?,
                            )
                        }
                        "peer" => peers.push(
                            value
                                .parse()
                                .map_err(|_| url_error(url, "peer is not HOST:PORT"))?,
                        ),
                        _ => return Err(url_error(url, "unknown option")),
                    }
                }
                let bind = bind.ok_or_else(|| url_error(url, "missing `bind=HOST:PORT`"))?;
                Ok(LcmUrl::Unicast {
                    target,
                    bind,
                    peers,
                })
            }
            _ => Err(url_error(url, "scheme must be udpm or udp")),
        }
    }
}

/// A UDP socket bound to `addr` with `SO_REUSEADDR` set before the bind (std cannot do that),
/// so several LCM processes on one host can share the multicast port.
fn bind_reusable(addr: SocketAddrV4, recv_buf_size: Option<usize>) -> std::io::Result<UdpSocket> {
    use std::os::fd::FromRawFd;
    // SAFETY: plain socket syscalls on a descriptor this function owns; it is wrapped in a
    // `UdpSocket` (which closes it) right after creation.
    unsafe {
        let fd = libc::socket(libc::AF_INET, libc::SOCK_DGRAM | libc::SOCK_CLOEXEC, 0);
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let socket = UdpSocket::from_raw_fd(fd);
        let one: libc::c_int = 1;
        let set = |name, value: libc::c_int| {
            if libc::setsockopt(
                fd,
                libc::SOL_SOCKET,
                name,
                (&value as *const libc::c_int).cast(),
                core::mem::size_of::<libc::c_int>() as libc::socklen_t,
            ) < 0
            {
                Err(std::io::Error::last_os_error())
            } else {
                Ok(())
            }
        };
        set(libc::SO_REUSEADDR, one)?;
        if let Some(size) = recv_buf_size {
            set(
                libc::SO_RCVBUF,
                libc::c_int::try_from(size).unwrap_or(libc::c_int::MAX),
            )?;
        }
        let sin = libc::sockaddr_in {
            sin_family: libc::AF_INET as libc::sa_family_t,
            sin_port: addr.port().to_be(),
            sin_addr: libc::in_addr {
                s_addr: u32::from(*addr.ip()).to_be(),
            },
            sin_zero: [0; 8],
        };
        if libc::bind(
            fd,
            (&sin as *const libc::sockaddr_in).cast(),
            core::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t,
        ) < 0
        {
            return Err(std::io::Error::last_os_error());
        }
        Ok(socket)
    }
}

/// `sendto` without blocking (`MSG_DONTWAIT`), whatever the descriptor's blocking mode: a
/// unicast socket is shared with a receive thread that blocks with a timeout.
fn send_dontwait(socket: &UdpSocket, datagram: &[u8], target: SocketAddr) -> std::io::Result<()> {
    // SAFETY: all-zero is a valid sockaddr_storage; it is filled for the target's family.
    let mut storage: libc::sockaddr_storage = unsafe { core::mem::zeroed() };
    let len = match target {
        SocketAddr::V4(a) => {
            // SAFETY: sockaddr_storage is large and aligned enough for a sockaddr_in.
            let sin: &mut libc::sockaddr_in = unsafe { &mut *(&raw mut storage).cast() };
            sin.sin_family = libc::AF_INET as libc::sa_family_t;
            sin.sin_port = a.port().to_be();
            sin.sin_addr.s_addr = u32::from(*a.ip()).to_be();
            core::mem::size_of::<libc::sockaddr_in>()
        }
        SocketAddr::V6(a) => {
            // SAFETY: sockaddr_storage is large and aligned enough for a sockaddr_in6.
            let sin6: &mut libc::sockaddr_in6 = unsafe { &mut *(&raw mut storage).cast() };
            sin6.sin6_family = libc::AF_INET6 as libc::sa_family_t;
            sin6.sin6_port = a.port().to_be();
            sin6.sin6_addr.s6_addr = a.ip().octets();
            sin6.sin6_flowinfo = a.flowinfo();
            sin6.sin6_scope_id = a.scope_id();
            core::mem::size_of::<libc::sockaddr_in6>()
        }
    };
    // SAFETY: `datagram` and `storage` are valid for the lengths given.
    let n = unsafe {
        libc::sendto(
            socket.as_raw_fd(),
            datagram.as_ptr().cast(),
            datagram.len(),
            libc::MSG_DONTWAIT | libc::MSG_NOSIGNAL,
            (&raw const storage).cast(),
            len as libc::socklen_t,
        )
    };
    if n < 0 {
        Err(std::io::Error::last_os_error())
    } else {
        Ok(())
    }
}

/// A publisher and a receive socket for one LCM URL.
pub struct LcmSocket {
    send: UdpSocket,
    recv: UdpSocket,
    peers: PeerFilter,
    target: SocketAddr,
    seq: u32,
    policy: FragmentPolicy,
    scratch: Box<[u8]>,
}

impl LcmSocket {
    /// Open the sockets for `url` (see the module docs). Sending never blocks: a full send
    /// buffer is an error for that message, never a stall of the caller.
    pub fn open(url: &LcmUrl) -> Result<Self, LcmError> {
        let (send, recv, target, peers) = match url {
            &LcmUrl::Multicast {
                group,
                port,
                ttl,
                recv_buf_size,
            } => {
                let target = SocketAddr::V4(SocketAddrV4::new(group, port));
                let recv = bind_reusable(SocketAddrV4::new(group, port), recv_buf_size)?;
                recv.join_multicast_v4(&group, &Ipv4Addr::UNSPECIFIED)?;
                let send = UdpSocket::bind(SocketAddr::from(([0, 0, 0, 0], 0)))?;
                send.set_multicast_ttl_v4(ttl)?;
                send.set_multicast_loop_v4(true)?;
                // Connected to the group: no unicast datagram from anyone is ever queued on it.
                send.connect(target)?;
                (send, recv, target, PeerFilter::any())
            }
            LcmUrl::Unicast {
                target,
                bind,
                peers,
            } => {
                let recv = UdpSocket::bind(bind)?;
                let send = recv.try_clone()?;
                let peers = if peers.is_empty() {
                    vec![*target]
                } else {
                    peers.clone()
                };
                (send, recv, *target, PeerFilter::only(peers))
            }
        };
        Ok(Self {
            send,
            recv,
            peers,
            target,
            seq: 0,
            policy: FragmentPolicy::default(),
            scratch: vec![0u8; MAX_DATAGRAM_LEN].into_boxed_slice(),
        })
    }

    /// Split messages into datagrams of at most `policy.max_datagram_len` bytes.
    pub fn set_fragment_policy(&mut self, policy: FragmentPolicy) {
        self.policy = policy;
    }

    /// The local address messages are received on.
    pub fn local_addr(&self) -> Result<SocketAddr, LcmError> {
        Ok(self.recv.local_addr()?)
    }

    /// The receive socket, for a receive thread (a duplicate of the descriptor).
    pub fn receiver(&self) -> Result<UdpSocket, LcmError> {
        Ok(self.recv.try_clone()?)
    }

    /// The senders this socket's URL accepts (for the receive thread).
    pub fn peers(&self) -> &PeerFilter {
        &self.peers
    }

    /// Publish `payload` on `channel` with the next sequence number. Allocation-free.
    pub fn publish(&mut self, channel: &str, payload: &[u8]) -> Result<(), LcmError> {
        let (send, target) = (&self.send, self.target);
        publish_datagrams(
            self.policy,
            self.seq,
            channel,
            payload,
            &mut self.scratch,
            |datagram| send_dontwait(send, datagram, target),
        )?;
        self.seq = self.seq.wrapping_add(1);
        Ok(())
    }
}
