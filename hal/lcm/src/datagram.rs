//! The LCM UDP datagram formats, as the LCM UDP multicast protocol defines them: short messages
//! (`LC02`) and fragments (`LC03`), built into and parsed from caller buffers without allocation.

use super::LcmError;

/// Magic of a short (single-datagram) message, ASCII "LC02".
pub const MAGIC_SHORT: u32 = 0x4C43_3032;
/// Magic of a fragment of a long message, ASCII "LC03".
pub const MAGIC_FRAGMENT: u32 = 0x4C43_3033;
/// Bytes before the channel of a short message.
pub const SHORT_HEADER_LEN: usize = 8;
/// Bytes before the data of a fragment.
pub const FRAGMENT_HEADER_LEN: usize = 20;
/// Largest datagram the reference implementation sends on Linux (the largest IPv4 UDP payload).
pub const MAX_DATAGRAM_LEN: usize = 65_507;
/// Longest channel name, bytes (without the NUL).
pub const MAX_CHANNEL_LEN: usize = 63;
/// Most fragments one message may have (the field is a u16).
pub const MAX_FRAGMENTS: usize = 65_535;

/// One parsed datagram, borrowing from the received bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Datagram<'a> {
    /// A whole message in one datagram.
    Short {
        /// The sender's sequence number.
        seq: u32,
        /// Channel name.
        channel: &'a str,
        /// Message bytes.
        payload: &'a [u8],
    },
    /// One fragment of a long message.
    Fragment(Fragment<'a>),
}

/// One fragment of a long message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fragment<'a> {
    /// The sender's sequence number, the same for every fragment of a message.
    pub seq: u32,
    /// Total payload length of the message (channel not counted), bytes.
    pub payload_size: u32,
    /// Where this fragment's data goes in the payload, bytes.
    pub offset: u32,
    /// Fragment index, 0 first.
    pub number: u16,
    /// Number of fragments of the message.
    pub count: u16,
    /// The channel name (fragment 0 only).
    pub channel: Option<&'a str>,
    /// This fragment's payload bytes.
    pub data: &'a [u8],
}

fn be_u32(b: &[u8], at: usize) -> u32 {
    u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn be_u16(b: &[u8], at: usize) -> u16 {
    u16::from_be_bytes([b[at], b[at + 1]])
}

/// The NUL-terminated channel name starting at `start`; returns it and the offset after the NUL.
fn channel_at(bytes: &[u8], start: usize) -> Result<(&str, usize), LcmError> {
    let window_end = bytes.len().min(start + MAX_CHANNEL_LEN + 1);
    let nul = bytes[start..window_end]
        .iter()
        .position(|&b| b == 0)
        .ok_or(LcmError::Datagram {
            offset: start,
            reason: "channel name not NUL-terminated within 63 bytes",
        })?;
    let channel =
        core::str::from_utf8(&bytes[start..start + nul]).map_err(|e| LcmError::Datagram {
            offset: start + e.valid_up_to(),
            reason: "channel name is not UTF-8",
        })?;
    if channel.is_empty() {
        return Err(LcmError::Datagram {
            offset: start,
            reason: "empty channel name",
        });
    }
    Ok((channel, start + nul + 1))
}

/// Parse one received datagram. Anything that is not a well-formed `LC02`/`LC03` datagram is
/// an error naming the byte offset; the caller counts and drops it.
pub fn parse_datagram(bytes: &[u8]) -> Result<Datagram<'_>, LcmError> {
    if bytes.len() < SHORT_HEADER_LEN {
        return Err(LcmError::Datagram {
            offset: bytes.len(),
            reason: "shorter than the 8-byte header",
        });
    }
    let seq = be_u32(bytes, 4);
    match be_u32(bytes, 0) {
        MAGIC_SHORT => {
            let (channel, payload_start) = channel_at(bytes, SHORT_HEADER_LEN)?;
            Ok(Datagram::Short {
                seq,
                channel,
                payload: &bytes[payload_start..],
            })
        }
        MAGIC_FRAGMENT => {
            if bytes.len() < FRAGMENT_HEADER_LEN {
                return Err(LcmError::Datagram {
                    offset: bytes.len(),
                    reason: "shorter than the 20-byte fragment header",
                });
            }
            let payload_size = be_u32(bytes, 8);
            let offset = be_u32(bytes, 12);
            let number = be_u16(bytes, 16);
            let count = be_u16(bytes, 18);
            if count == 0 || number >= count {
                return Err(LcmError::Datagram {
                    offset: 16,
                    reason: "fragment number not below the fragment count",
                });
            }
            let (channel, data_start) = if number == 0 {
                let (channel, after) = channel_at(bytes, FRAGMENT_HEADER_LEN)?;
                (Some(channel), after)
            } else {
                (None, FRAGMENT_HEADER_LEN)
            };
            let data = &bytes[data_start..];
            if u64::from(offset) + data.len() as u64 > u64::from(payload_size) {
                return Err(LcmError::Datagram {
                    offset: 12,
                    reason: "fragment extends past the payload size",
                });
            }
            Ok(Datagram::Fragment(Fragment {
                seq,
                payload_size,
                offset,
                number,
                count,
                channel,
                data,
            }))
        }
        _ => Err(LcmError::Datagram {
            offset: 0,
            reason: "unknown magic",
        }),
    }
}

fn check_channel(channel: &str) -> Result<(), LcmError> {
    if channel.is_empty() || channel.len() > MAX_CHANNEL_LEN || channel.as_bytes().contains(&0) {
        return Err(LcmError::Channel { len: channel.len() });
    }
    Ok(())
}

/// How a sender splits messages into datagrams.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FragmentPolicy {
    /// Largest datagram sent, bytes; at most [`MAX_DATAGRAM_LEN`], and more than the fragment
    /// header plus the channel name and its NUL. A message whose short form
    /// fits goes in one datagram; otherwise each fragment carries up to
    /// `max_datagram_len − 20` bytes (channel included in fragment 0), as the reference does.
    pub max_datagram_len: usize,
}

impl Default for FragmentPolicy {
    /// The reference implementation's Linux limits: short messages up to 65 499 bytes of
    /// channel + NUL + payload, fragments of 65 487 bytes.
    fn default() -> Self {
        Self {
            max_datagram_len: MAX_DATAGRAM_LEN,
        }
    }
}

/// Split `payload` on `channel` into datagrams, each written into `scratch` and handed to
/// `send`. One function for every sender (sockets, tests, fuzzing), so fragmentation cannot
/// differ between them. Returns the number of datagrams sent.
pub fn publish_datagrams<E>(
    policy: FragmentPolicy,
    seq: u32,
    channel: &str,
    payload: &[u8],
    scratch: &mut [u8],
    mut send: impl FnMut(&[u8]) -> Result<(), E>,
) -> Result<usize, LcmError>
where
    LcmError: From<E>,
{
    check_channel(channel)?;
    let max_datagram = policy.max_datagram_len.min(MAX_DATAGRAM_LEN);
    if max_datagram <= FRAGMENT_HEADER_LEN + channel.len() + 1 {
        return Err(LcmError::Policy {
            max_datagram_len: policy.max_datagram_len,
        });
    }
    if scratch.len() < max_datagram {
        return Err(LcmError::BufferTooSmall {
            type_name: "datagram",
            needed: max_datagram,
            available: scratch.len(),
        });
    }
    let name = channel.as_bytes();
    let total = name.len() + 1 + payload.len();
    if SHORT_HEADER_LEN + total <= max_datagram {
        scratch[0..4].copy_from_slice(&MAGIC_SHORT.to_be_bytes());
        scratch[4..8].copy_from_slice(&seq.to_be_bytes());
        scratch[8..8 + name.len()].copy_from_slice(name);
        scratch[8 + name.len()] = 0;
        scratch[9 + name.len()..SHORT_HEADER_LEN + total].copy_from_slice(payload);
        send(&scratch[..SHORT_HEADER_LEN + total])?;
        return Ok(1);
    }
    let per_fragment = max_datagram - FRAGMENT_HEADER_LEN;
    let count = total.div_ceil(per_fragment);
    let payload_size = u32::try_from(payload.len()).ok();
    let (Some(payload_size), true) = (payload_size, count <= MAX_FRAGMENTS) else {
        return Err(LcmError::MessageTooLarge {
            len: payload.len(),
            max: (MAX_FRAGMENTS * per_fragment - (name.len() + 1)).min(u32::MAX as usize),
        });
    };
    let mut offset = 0usize;
    for number in 0..count {
        scratch[0..4].copy_from_slice(&MAGIC_FRAGMENT.to_be_bytes());
        scratch[4..8].copy_from_slice(&seq.to_be_bytes());
        scratch[8..12].copy_from_slice(&payload_size.to_be_bytes());
        scratch[12..16].copy_from_slice(&(offset as u32).to_be_bytes());
        scratch[16..18].copy_from_slice(&(number as u16).to_be_bytes());
        scratch[18..20].copy_from_slice(&(count as u16).to_be_bytes());
        let mut at = FRAGMENT_HEADER_LEN;
        let mut room = per_fragment;
        if number == 0 {
            scratch[at..at + name.len()].copy_from_slice(name);
            scratch[at + name.len()] = 0;
            at += name.len() + 1;
            room -= name.len() + 1;
        }
        let chunk = room.min(payload.len() - offset);
        scratch[at..at + chunk].copy_from_slice(&payload[offset..offset + chunk]);
        offset += chunk;
        send(&scratch[..at + chunk])?;
    }
    Ok(count)
}
