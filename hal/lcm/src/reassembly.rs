//! Reassembly of fragmented LCM messages (the LCM UDP protocol's `LC03`) with bounded memory.
//!
//! Partial messages are keyed by (sender address, sequence number) and kept in a fixed number
//! of slots, each with a buffer of the configured maximum message size, all allocated at
//! construction: memory is `slots × (max_message_len + 8 KiB)` and never grows. Unlike the
//! reference (which counts fragments), every fragment number is recorded in a bitmap, so a
//! duplicated fragment is ignored instead of completing a message early; a message is delivered
//! only when every fragment number has arrived *and* their lengths add up to the payload size
//! with the channel known, so a lost fragment never yields a corrupt message. Reordering is
//! harmless (data goes to its offset). Datagrams of one of the last [`RECENTLY_COMPLETED`]
//! messages delivered (same sender and sequence number, short or fragmented) are duplicates and
//! ignored, so a duplicated datagram never delivers a message twice. When all slots are busy the least recently touched partial message
//! is evicted (counted as stale).

use super::LcmError;
use super::datagram::{Datagram, MAX_CHANNEL_LEN, MAX_FRAGMENTS, parse_datagram};
use std::net::SocketAddr;

/// Reassembly limits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReassemblyConfig {
    /// Partial messages kept at once (the reference allows up to 1000 within 16 MiB).
    pub slots: usize,
    /// Largest message payload accepted, bytes; larger fragmented messages are dropped.
    pub max_message_len: usize,
}

impl Default for ReassemblyConfig {
    /// Four partial messages of up to 1 MiB: enough for the bridge's messages (which are all
    /// short) and camera images, 4 MiB of memory.
    fn default() -> Self {
        Self {
            slots: 4,
            max_message_len: 1 << 20,
        }
    }
}

/// What the reassembler has seen, for diagnostics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReassemblyStats {
    /// Messages delivered (short and reassembled).
    pub delivered: u64,
    /// Datagrams that did not parse.
    pub malformed: u64,
    /// Fragments of messages larger than `max_message_len`.
    pub oversize: u64,
    /// Fragments already received for their message.
    pub duplicates: u64,
    /// Partial messages discarded because a fragment disagreed with them (size, count, offset).
    pub inconsistent: u64,
    /// Partial messages evicted incomplete to make room.
    pub evicted: u64,
}

/// A complete message, borrowing either the datagram (short) or the reassembly buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Message<'a> {
    /// Who sent it.
    pub sender: SocketAddr,
    /// The sender's sequence number.
    pub seq: u32,
    /// Channel name.
    pub channel: &'a str,
    /// Message bytes.
    pub payload: &'a [u8],
}

/// Completed (sender, sequence) keys remembered to drop late duplicate fragments.
pub const RECENTLY_COMPLETED: usize = 16;

const BITMAP_WORDS: usize = MAX_FRAGMENTS.div_ceil(64);

struct Slot {
    in_use: bool,
    sender: SocketAddr,
    seq: u32,
    payload_size: u32,
    count: u16,
    received: u32,
    bytes_received: u64,
    channel: [u8; MAX_CHANNEL_LEN],
    channel_len: usize,
    last_touch: u64,
    seen: Box<[u64]>,
    offsets: Box<[u32]>,
    data: Box<[u8]>,
}

impl Slot {
    fn clear(&mut self) {
        if self.in_use {
            let words = usize::from(self.count).div_ceil(64);
            self.seen[..words].fill(0);
        }
        self.in_use = false;
        self.channel_len = 0;
        self.received = 0;
        self.bytes_received = 0;
    }
}

/// Reassembles LCM datagrams into messages within a fixed memory budget.
pub struct Reassembler {
    config: ReassemblyConfig,
    slots: Box<[Slot]>,
    touch: u64,
    completed: [Option<(SocketAddr, u32)>; RECENTLY_COMPLETED],
    completed_next: usize,
    stats: ReassemblyStats,
}

impl Reassembler {
    /// Allocate every buffer now; nothing is allocated afterwards.
    pub fn new(config: ReassemblyConfig) -> Self {
        let unspecified = SocketAddr::from(([0, 0, 0, 0], 0));
        let slots = (0..config.slots.max(1))
            .map(|_| Slot {
                in_use: false,
                sender: unspecified,
                seq: 0,
                payload_size: 0,
                count: 0,
                received: 0,
                bytes_received: 0,
                channel: [0; MAX_CHANNEL_LEN],
                channel_len: 0,
                last_touch: 0,
                seen: vec![0u64; BITMAP_WORDS].into_boxed_slice(),
                offsets: vec![0u32; MAX_FRAGMENTS].into_boxed_slice(),
                data: vec![0u8; config.max_message_len].into_boxed_slice(),
            })
            .collect();
        Self {
            config,
            slots,
            touch: 0,
            completed: [None; RECENTLY_COMPLETED],
            completed_next: 0,
            stats: ReassemblyStats::default(),
        }
    }

    /// The limits in force.
    pub fn config(&self) -> ReassemblyConfig {
        self.config
    }

    /// Bytes held by the reassembly buffers (fixed at construction).
    pub fn memory_bytes(&self) -> usize {
        self.slots.len()
            * (self.config.max_message_len
                + BITMAP_WORDS * 8
                + MAX_FRAGMENTS * 4
                + core::mem::size_of::<Slot>())
    }

    /// Counters since construction.
    pub fn stats(&self) -> ReassemblyStats {
        self.stats
    }

    /// Partial messages currently held.
    pub fn pending(&self) -> usize {
        self.slots.iter().filter(|s| s.in_use).count()
    }

    /// Feed one received datagram. Returns the message it completes, if any. A malformed
    /// datagram is counted and returned as the error; the caller drops it.
    pub fn push<'a>(
        &'a mut self,
        sender: SocketAddr,
        datagram: &'a [u8],
    ) -> Result<Option<Message<'a>>, LcmError> {
        let parsed = match parse_datagram(datagram) {
            Ok(p) => p,
            Err(e) => {
                self.stats.malformed += 1;
                return Err(e);
            }
        };
        let fragment = match parsed {
            Datagram::Short {
                seq,
                channel,
                payload,
            } => {
                if self.completed.contains(&Some((sender, seq))) {
                    self.stats.duplicates += 1;
                    return Ok(None);
                }
                self.remember(sender, seq);
                self.stats.delivered += 1;
                return Ok(Some(Message {
                    sender,
                    seq,
                    channel,
                    payload,
                }));
            }
            Datagram::Fragment(f) => f,
        };
        if fragment.payload_size as usize > self.config.max_message_len {
            self.stats.oversize += 1;
            return Ok(None);
        }
        if self.completed.contains(&Some((sender, fragment.seq))) {
            self.stats.duplicates += 1;
            return Ok(None);
        }
        self.touch += 1;
        let index = match self
            .slots
            .iter()
            .position(|s| s.in_use && s.sender == sender && s.seq == fragment.seq)
        {
            Some(i) => i,
            None => {
                let i = self.free_or_oldest();
                let slot = &mut self.slots[i];
                if slot.in_use {
                    self.stats.evicted += 1;
                }
                slot.clear();
                slot.in_use = true;
                slot.sender = sender;
                slot.seq = fragment.seq;
                slot.payload_size = fragment.payload_size;
                slot.count = fragment.count;
                i
            }
        };
        let slot = &mut self.slots[index];
        slot.last_touch = self.touch;
        if slot.payload_size != fragment.payload_size || slot.count != fragment.count {
            // A stale buffer under the same key (the sender restarted its sequence numbers):
            // discard it and start over with this fragment's message.
            self.stats.inconsistent += 1;
            slot.clear();
            slot.in_use = true;
            slot.payload_size = fragment.payload_size;
            slot.count = fragment.count;
        }
        let number = usize::from(fragment.number);
        let (word, bit) = (number / 64, 1u64 << (number % 64));
        if slot.seen[word] & bit != 0 {
            if slot.offsets[number] != fragment.offset {
                self.stats.inconsistent += 1;
                slot.clear();
            } else {
                self.stats.duplicates += 1;
            }
            return Ok(None);
        }
        slot.seen[word] |= bit;
        slot.offsets[number] = fragment.offset;
        slot.received += 1;
        slot.bytes_received += fragment.data.len() as u64;
        let start = fragment.offset as usize;
        slot.data[start..start + fragment.data.len()].copy_from_slice(fragment.data);
        if let Some(channel) = fragment.channel {
            slot.channel[..channel.len()].copy_from_slice(channel.as_bytes());
            slot.channel_len = channel.len();
        }
        if slot.received < u32::from(slot.count) {
            return Ok(None);
        }
        if slot.bytes_received != u64::from(slot.payload_size) || slot.channel_len == 0 {
            self.stats.inconsistent += 1;
            slot.clear();
            return Ok(None);
        }
        // Complete: release the slot but keep its bytes until the caller's borrow ends.
        let words = usize::from(slot.count).div_ceil(64);
        slot.seen[..words].fill(0);
        slot.in_use = false;
        let seq = slot.seq;
        self.remember(sender, seq);
        self.stats.delivered += 1;
        let slot = &self.slots[index];
        let channel = core::str::from_utf8(&slot.channel[..slot.channel_len]).map_err(|_| {
            LcmError::Datagram {
                offset: 20,
                reason: "channel name is not UTF-8",
            }
        })?;
        Ok(Some(Message {
            sender,
            seq: slot.seq,
            channel,
            payload: &slot.data[..slot.payload_size as usize],
        }))
    }

    fn remember(&mut self, sender: SocketAddr, seq: u32) {
        self.completed[self.completed_next] = Some((sender, seq));
        self.completed_next = (self.completed_next + 1) % RECENTLY_COMPLETED;
    }

    fn free_or_oldest(&self) -> usize {
        if let Some(i) = self.slots.iter().position(|s| !s.in_use) {
            return i;
        }
        let mut oldest = 0;
        for (i, s) in self.slots.iter().enumerate() {
            if s.last_touch < self.slots[oldest].last_touch {
                oldest = i;
            }
        }
        oldest
    }
}
