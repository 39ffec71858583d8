//! A minimal MCAP writer (format version 0, <https://mcap.dev/spec>): the header, schema,
//! channel and message records, then a summary section (schemas, channels, statistics) and the
//! footer, so readers list channels and counts without scanning. No chunks, no compression.
//!
//! Own code rather than the `mcap` crate: the crate's `binrw`/`darling` derive macros need
//! `syn` with its `full` and `extra-traits` features, which changes `syn` for the whole
//! workspace and rebuilds every derive macro and everything above them (a cold build here); the
//! records written here are a few dozen lines. The Python `mcap` reader checks the output in
//! `cli/tests/cli_export.rs`.

use std::collections::BTreeMap;
use std::io::{self, Seek, Write};

/// The file's first and last 8 bytes.
pub const MAGIC: [u8; 8] = *b"\x89MCAP0\r\n";

const OP_HEADER: u8 = 0x01;
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_STATISTICS: u8 = 0x0B;
const OP_DATA_END: u8 = 0x0F;

/// Little-endian record body builder.
#[derive(Default)]
struct Body(Vec<u8>);

impl Body {
    fn u16(mut self, v: u16) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u32(mut self, v: u32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u64(mut self, v: u64) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A `uint32` length prefix, then the bytes.
    fn prefixed(self, b: &[u8]) -> Self {
        let mut s = self.u32(b.len() as u32);
        s.0.extend_from_slice(b);
        s
    }
    fn bytes(mut self, b: &[u8]) -> Self {
        self.0.extend_from_slice(b);
        self
    }
}

/// A record: opcode, `uint64` length, body.
fn record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(9 + body.len());
    out.push(op);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
    out
}

struct Channel {
    record: Vec<u8>,
    messages: u64,
}

/// Writes one MCAP file; [`McapWriter::finish`] writes the summary and footer.
pub struct McapWriter<W: Write + Seek> {
    out: W,
    schemas: Vec<Vec<u8>>,
    channels: BTreeMap<u16, Channel>,
    time_range_ns: Option<(u64, u64)>,
}

impl<W: Write + Seek> McapWriter<W> {
    /// Write the magic and the header (`profile` empty: no ROS profile).
    pub fn new(mut out: W, library: &str) -> io::Result<Self> {
        out.write_all(&MAGIC)?;
        let header = Body::default().prefixed(b"").prefixed(library.as_bytes());
        out.write_all(&record(OP_HEADER, &header.0))?;
        Ok(Self {
            out,
            schemas: Vec::new(),
            channels: BTreeMap::new(),
            time_range_ns: None,
        })
    }

    /// Add a schema; returns its id (from 1: 0 means "no schema").
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        let id = self.schemas.len() as u16 + 1;
        let body = Body::default()
            .u16(id)
            .prefixed(name.as_bytes())
            .prefixed(encoding.as_bytes())
            .prefixed(data);
        let rec = record(OP_SCHEMA, &body.0);
        self.out.write_all(&rec)?;
        self.schemas.push(rec);
        Ok(id)
    }

    /// Add a channel without metadata; returns its id.
    pub fn add_channel(&mut self, schema_id: u16, topic: &str, encoding: &str) -> io::Result<u16> {
        let id = self.channels.len() as u16 + 1;
        let body = Body::default()
            .u16(id)
            .u16(schema_id)
            .prefixed(topic.as_bytes())
            .prefixed(encoding.as_bytes())
            .u32(0);
        let rec = record(OP_CHANNEL, &body.0);
        self.out.write_all(&rec)?;
        self.channels.insert(
            id,
            Channel {
                record: rec,
                messages: 0,
            },
        );
        Ok(id)
    }

    /// Write a message on `channel_id` (log and publish time `time_ns`); the sequence number
    /// counts the channel's messages from 0.
    pub fn write(&mut self, channel_id: u16, time_ns: u64, data: &[u8]) -> io::Result<()> {
        let channel = self
            .channels
            .get_mut(&channel_id)
            .ok_or_else(|| io::Error::other(format!("mcap: no channel {channel_id}")))?;
        let body = Body::default()
            .u16(channel_id)
            .u32(channel.messages as u32)
            .u64(time_ns)
            .u64(time_ns)
            .bytes(data);
        channel.messages += 1;
        self.time_range_ns = Some(self.time_range_ns.map_or((time_ns, time_ns), |(a, b)| {
            (a.min(time_ns), b.max(time_ns))
        }));
        self.out.write_all(&record(OP_MESSAGE, &body.0))
    }

    /// Messages written per channel id.
    pub fn counts(&self) -> BTreeMap<u16, u64> {
        self.channels
            .iter()
            .map(|(&id, c)| (id, c.messages))
            .collect()
    }

    fn statistics(&self) -> Vec<u8> {
        let counts = self
            .channels
            .iter()
            .fold(Body::default(), |b, (&id, c)| b.u16(id).u64(c.messages));
        let (start, end) = self.time_range_ns.unwrap_or((0, 0));
        let body = Body::default()
            .u64(self.channels.values().map(|c| c.messages).sum())
            .u16(self.schemas.len() as u16)
            .u32(self.channels.len() as u32)
            .u32(0)
            .u32(0)
            .u32(0)
            .u64(start)
            .u64(end)
            .prefixed(&counts.0);
        record(OP_STATISTICS, &body.0)
    }

    /// Data end, the summary (schemas, channels, statistics), the footer with the summary's
    /// CRC-32, the closing magic; returns the output.
    pub fn finish(mut self) -> io::Result<W> {
        // A data-section CRC of 0 means "not computed".
        self.out
            .write_all(&record(OP_DATA_END, &Body::default().u32(0).0))?;
        let summary_start = self.out.stream_position()?;
        let mut summary = Vec::new();
        for rec in &self.schemas {
            summary.extend_from_slice(rec);
        }
        for c in self.channels.values() {
            summary.extend_from_slice(&c.record);
        }
        summary.extend_from_slice(&self.statistics());
        // The footer's CRC covers the summary and the footer up to its own field.
        let mut footer = vec![OP_FOOTER];
        footer.extend_from_slice(&20u64.to_le_bytes());
        footer.extend_from_slice(&summary_start.to_le_bytes());
        footer.extend_from_slice(&0u64.to_le_bytes());
        let mut crc = crc32fast::Hasher::new();
        crc.update(&summary);
        crc.update(&footer);
        footer.extend_from_slice(&crc.finalize().to_le_bytes());
        self.out.write_all(&summary)?;
        self.out.write_all(&footer)?;
        self.out.write_all(&MAGIC)?;
        self.out.flush()?;
        Ok(self.out)
    }
}
