//! LCM over UDP: the provider URL and the sockets.
//!
//! Two forms of URL:
//! * `udpm://GROUP:PORT?ttl=N[&recv_buf_size=N]` — the reference multicast provider (the
//!   deployment default is [`DEFAULT_URL`], which the `lcm_position` bridge uses). Messages go to
//!   the group; the receive socket binds `GROUP:PORT` with `SO_REUSEADDR` and joins the group, as
//!   `lcm_udpm.c` does, so other LCM processes on the host keep working.
//! * `udp://HOST:PORT?bind=HOST:PORT` — unicast, for tests and point-to-point links: messages are
//!   sent to `HOST:PORT`, received on `bind`. The datagrams are the same as over multicast.

use super::LcmError;
use super::datagram::{FragmentPolicy, MAX_DATAGRAM_LEN, publish_datagrams};
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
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
    /// Unicast: send to `target`, receive on `bind`.
    Unicast {
        /// Where published messages go.
        target: SocketAddr,
        /// The local address messages are received on.
        bind: SocketAddr,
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
                let mut bind = None;
                for (key, value) in options {
                    match key {
                        "bind" => {
                            bind = Some(
                                value
                                    .parse()
                                    .map_err(|_| url_error(url, "bind is not HOST:PORT"))?,
                            )
                        }
                        _ => return Err(url_error(url, "unknown option")),
                    }
                }
                let bind = bind.ok_or_else(|| url_error(url, "missing `bind=HOST:PORT`"))?;
                Ok(LcmUrl::Unicast { target, bind })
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

/// A publisher and a receive socket for one LCM URL.
pub struct LcmSocket {
    send: UdpSocket,
    recv: UdpSocket,
    target: SocketAddr,
    seq: u32,
    policy: FragmentPolicy,
    scratch: Box<[u8]>,
}

impl LcmSocket {
    /// Open the sockets for `url`. The send socket is non-blocking: a full send buffer is an
    /// error for that message, never a stall of the caller.
    pub fn open(url: &LcmUrl) -> Result<Self, LcmError> {
        let (send, recv, target) = match *url {
            LcmUrl::Multicast {
                group,
                port,
                ttl,
                recv_buf_size,
            } => {
                let recv = bind_reusable(SocketAddrV4::new(group, port), recv_buf_size)?;
                recv.join_multicast_v4(&group, &Ipv4Addr::UNSPECIFIED)?;
                let send = UdpSocket::bind(SocketAddr::from(([0, 0, 0, 0], 0)))?;
                send.set_multicast_ttl_v4(ttl)?;
                send.set_multicast_loop_v4(true)?;
                (send, recv, SocketAddr::V4(SocketAddrV4::new(group, port)))
            }
            LcmUrl::Unicast { target, bind } => {
                let recv = UdpSocket::bind(bind)?;
                let local = match target {
                    SocketAddr::V4(_) => SocketAddr::from(([0, 0, 0, 0], 0)),
                    SocketAddr::V6(_) => SocketAddr::from(([0u16; 8], 0)),
                };
                (UdpSocket::bind(local)?, recv, target)
            }
        };
        send.set_nonblocking(true)?;
        Ok(Self {
            send,
            recv,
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

    /// Publish `payload` on `channel` with the next sequence number. Allocation-free.
    pub fn publish(&mut self, channel: &str, payload: &[u8]) -> Result<(), LcmError> {
        let (send, target) = (&self.send, self.target);
        publish_datagrams(
            self.policy,
            self.seq,
            channel,
            payload,
            &mut self.scratch,
            |datagram| send.send_to(datagram, target).map(|_| ()),
        )?;
        self.seq = self.seq.wrapping_add(1);
        Ok(())
    }
}
