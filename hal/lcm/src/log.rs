//! LCM log files: the format `lcm-logger`, `lcm-logplayer` and `lcm.EventLog`
//! read and write, so dribble-rt telemetry can be exported to LCM tools.
//!
//! The reader resynchronises on the sync word after garbage and rejects events whose lengths
//! are out of range (channel length 0 or ≥ 1000, data longer than the configured maximum),
//! treating such a header as a false sync word and scanning on from the next byte.

use super::LcmError;
use std::io::{self, Read, Write};

/// The word every event starts with.
pub const LOG_SYNC_WORD: u32 = 0xEDA1_DA01;
/// Bytes of an event header.
pub const LOG_HEADER_LEN: usize = 28;
/// Channel lengths at or above this are rejected, as by the reference reader.
pub const LOG_MAX_CHANNEL_LEN: usize = 1000;
/// The reference's largest message, and the reader's default data limit.
pub const LOG_DEFAULT_MAX_DATA_LEN: usize = 1 << 28;

/// One event of a log.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LogEvent<'a> {
    /// Event number, +1 per event from 0.
    pub event_number: u64,
    /// Receive time, µs since the Unix epoch.
    pub timestamp_us: u64,
    /// Channel name.
    pub channel: &'a str,
    /// The LCM payload (fingerprint + fields).
    pub data: &'a [u8],
}

/// Writes events with consecutive event numbers.
pub struct LogWriter<W: Write> {
    out: W,
    next_event: u64,
}

impl<W: Write> LogWriter<W> {
    /// A writer whose first event is number 0.
    pub fn new(out: W) -> Self {
        Self { out, next_event: 0 }
    }

    /// Append one event; returns its event number.
    pub fn write_event(
        &mut self,
        timestamp_us: u64,
        channel: &str,
        data: &[u8],
    ) -> Result<u64, LcmError> {
        if channel.is_empty() || channel.len() >= LOG_MAX_CHANNEL_LEN {
            return Err(LcmError::Channel { len: channel.len() });
        }
        let data_len = u32::try_from(data.len())
            .ok()
            .filter(|&n| n < 1 << 31)
            .ok_or(LcmError::MessageTooLarge {
                len: data.len(),
                max: (1 << 31) - 1,
            })?;
        let mut header = [0u8; LOG_HEADER_LEN];
        header[0..4].copy_from_slice(&LOG_SYNC_WORD.to_be_bytes());
        header[4..12].copy_from_slice(&self.next_event.to_be_bytes());
        header[12..20].copy_from_slice(&timestamp_us.to_be_bytes());
        header[20..24].copy_from_slice(&(channel.len() as u32).to_be_bytes());
        header[24..28].copy_from_slice(&data_len.to_be_bytes());
        self.out.write_all(&header)?;
        self.out.write_all(channel.as_bytes())?;
        self.out.write_all(data)?;
        self.next_event += 1;
        Ok(self.next_event - 1)
    }

    /// Flush and return the underlying writer.
    pub fn into_inner(mut self) -> Result<W, LcmError> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// What the reader skipped, for diagnostics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LogReadStats {
    /// Bytes skipped while looking for a sync word.
    pub skipped_bytes: u64,
    /// Headers after a sync word rejected for out-of-range lengths or a non-UTF-8 channel.
    pub rejected_headers: u64,
}

/// Reads events from a log, resynchronising after corruption.
pub struct LogReader<R: Read> {
    input: R,
    window: Vec<u8>,
    start: usize,
    window_offset: u64,
    eof: bool,
    max_data_len: usize,
    stats: LogReadStats,
}

impl<R: Read> LogReader<R> {
    /// A reader accepting events up to [`LOG_DEFAULT_MAX_DATA_LEN`] bytes of data.
    pub fn new(input: R) -> Self {
        Self::with_max_data_len(input, LOG_DEFAULT_MAX_DATA_LEN)
    }

    /// A reader rejecting events with more than `max_data_len` bytes of data (bounds memory).
    pub fn with_max_data_len(input: R, max_data_len: usize) -> Self {
        Self {
            input,
            window: Vec::with_capacity(64 * 1024),
            start: 0,
            window_offset: 0,
            eof: false,
            max_data_len,
            stats: LogReadStats::default(),
        }
    }

    /// What was skipped so far.
    pub fn stats(&self) -> LogReadStats {
        self.stats
    }

    /// Make at least `n` unread bytes available; false at end of input.
    fn ensure(&mut self, n: usize) -> io::Result<bool> {
        if self.window.len() - self.start >= n {
            return Ok(true);
        }
        if self.start > 0 {
            self.window.drain(..self.start);
            self.window_offset += self.start as u64;
            self.start = 0;
        }
        while self.window.len() < n && !self.eof {
            let have = self.window.len();
            let want = (n - have).max(64 * 1024);
            self.window.resize(have + want, 0);
            let got = loop {
                match self.input.read(&mut self.window[have..]) {
                    Ok(got) => break got,
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                    Err(e) => {
                        self.window.truncate(have);
                        return Err(e);
                    }
                }
            };
            self.window.truncate(have + got);
            if got == 0 {
                self.eof = true;
            }
        }
        Ok(self.window.len() >= n)
    }

    fn be_u32(&self, at: usize) -> u32 {
        let b = &self.window[self.start + at..self.start + at + 4];
        u32::from_be_bytes([b[0], b[1], b[2], b[3]])
    }

    fn be_u64(&self, at: usize) -> u64 {
        (u64::from(self.be_u32(at)) << 32) | u64::from(self.be_u32(at + 4))
    }

    /// The next event, `None` at the end of the log. A log that ends inside an event is an
    /// error naming the file offset of that event.
    pub fn next_event(&mut self) -> Result<Option<LogEvent<'_>>, LcmError> {
        loop {
            if !self.ensure(4)? {
                self.stats.skipped_bytes += (self.window.len() - self.start) as u64;
                self.start = self.window.len();
                return Ok(None);
            }
            if self.be_u32(0) != LOG_SYNC_WORD {
                self.start += 1;
                self.stats.skipped_bytes += 1;
                continue;
            }
            let event_offset = self.window_offset + self.start as u64;
            if !self.ensure(LOG_HEADER_LEN)? {
                return Err(LcmError::Log {
                    offset: event_offset,
                    reason: "log ends inside an event header",
                });
            }
            let channel_len = self.be_u32(20) as usize;
            let data_len = self.be_u32(24) as usize;
            if channel_len == 0
                || channel_len >= LOG_MAX_CHANNEL_LEN
                || data_len >= 1 << 31
                || data_len > self.max_data_len
            {
                self.stats.rejected_headers += 1;
                self.start += 1;
                continue;
            }
            let total = LOG_HEADER_LEN + channel_len + data_len;
            if !self.ensure(total)? {
                return Err(LcmError::Log {
                    offset: event_offset,
                    reason: "log ends inside an event",
                });
            }
            let base = self.start + LOG_HEADER_LEN;
            if core::str::from_utf8(&self.window[base..base + channel_len]).is_err() {
                self.stats.rejected_headers += 1;
                self.start += 1;
                continue;
            }
            let event_number = self.be_u64(4);
            let timestamp_us = self.be_u64(12);
            self.start += total;
            let channel =
                core::str::from_utf8(&self.window[base..base + channel_len]).map_err(|_| {
                    LcmError::Log {
                        offset: event_offset + LOG_HEADER_LEN as u64,
                        reason: "channel is not UTF-8",
                    }
                })?;
            return Ok(Some(LogEvent {
                event_number,
                timestamp_us,
                channel,
                data: &self.window[base + channel_len..base + channel_len + data_len],
            }));
        }
    }
}
