//! The LCM backend's traffic, recorded during a run into an LCM log file (`lcm-logplayer`,
//! `lcm.EventLog`): every message the backend publishes and every complete message it receives
//! from its peers, with its channel and time.
//!
//! Neither the real-time loop nor the receive thread waits or allocates for it: each pushes a
//! fixed-size copy of the message into its own bounded queue, made before the start, and a
//! writer thread merges the two queues by time into the file. A message longer than
//! [`TRAFFIC_MAX_PAYLOAD`], on a channel longer than [`TRAFFIC_MAX_CHANNEL`], or pushed while
//! its queue is full is counted as dropped instead.

use super::LcmError;
use super::log::LogWriter;
use dribble_hal::clock::monotonic_ns;
use dribble_hal::handoff::{QueueConsumer, QueueProducer, queue};
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Longest payload recorded, bytes (the longest walk-these-ways message, `pd_tau_targets_lcmt`,
/// is 544).
pub const TRAFFIC_MAX_PAYLOAD: usize = 1024;
/// Longest channel name recorded, bytes.
pub const TRAFFIC_MAX_CHANNEL: usize = 64;
/// Messages each queue holds: 2 s of one 500 Hz stream, while the writer is held up.
const QUEUE_LEN: usize = 1024;
/// The writer keeps messages this young back, so that one side's queue cannot be written
/// ahead of an older message the other side is still pushing: the file is in time order.
const HOLD_BACK_NS: u64 = 20_000_000;
/// How often the writer looks at the queues.
const WRITER_POLL: Duration = Duration::from_millis(5);

/// One message, as copied into a queue.
#[derive(Clone, Copy)]
struct Event {
    at_ns: u64,
    channel_len: u8,
    channel: [u8; TRAFFIC_MAX_CHANNEL],
    len: u16,
    payload: [u8; TRAFFIC_MAX_PAYLOAD],
}

const EMPTY: Event = Event {
    at_ns: 0,
    channel_len: 0,
    channel: [0; TRAFFIC_MAX_CHANNEL],
    len: 0,
    payload: [0; TRAFFIC_MAX_PAYLOAD],
};

/// Counts of a traffic log.
#[derive(Default)]
struct Counts {
    written: AtomicU64,
    dropped: AtomicU64,
}

/// One side's way into the log (the publishing side's, or the receive thread's).
pub struct TrafficTap {
    queue: QueueProducer<Event, QUEUE_LEN>,
    counts: Arc<Counts>,
}

impl TrafficTap {
    /// Record `payload` on `channel`, seen at `at_ns` (monotonic clock). Never waits.
    pub fn record(&mut self, channel: &str, payload: &[u8], at_ns: u64) {
        if channel.len() > TRAFFIC_MAX_CHANNEL || payload.len() > TRAFFIC_MAX_PAYLOAD {
            self.counts.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let mut event = EMPTY;
        event.at_ns = at_ns;
        event.channel_len = channel.len() as u8;
        event.channel[..channel.len()].copy_from_slice(channel.as_bytes());
        event.len = payload.len() as u16;
        event.payload[..payload.len()].copy_from_slice(payload);
        if !self.queue.push(event) {
            self.counts.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// What a traffic log holds so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TrafficCounts {
    /// Messages written to the file.
    pub written: u64,
    /// Messages not recorded (too long, a full queue, or after a write error).
    pub dropped: u64,
}

/// The file and its writer thread; dropping it writes what is queued and closes the file.
pub struct TrafficLog {
    counts: Arc<Counts>,
    stop: Arc<AtomicBool>,
    writer: Option<JoinHandle<()>>,
}

impl TrafficLog {
    /// Create `path` (replacing it) and start the writer; returns the log and the taps of the
    /// publishing side and of the receive thread. The taps' times are on the backend's
    /// monotonic clock; the file gets microseconds since the Unix epoch, as LCM logs have.
    pub fn create(path: &Path) -> Result<(Self, TrafficTap, TrafficTap), LcmError> {
        let file = std::fs::File::create(path).map_err(|e| LcmError::TrafficLog {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let counts = Arc::new(Counts::default());
        let (sent_tx, sent_rx) = queue::<Event, QUEUE_LEN>(EMPTY);
        let (received_tx, received_rx) = queue::<Event, QUEUE_LEN>(EMPTY);
        let stop = Arc::new(AtomicBool::new(false));
        let epoch_us = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        let writer = Writer {
            path: path.display().to_string(),
            log: LogWriter::new(BufWriter::new(file)),
            queues: [sent_rx, received_rx],
            pending: Vec::with_capacity(2 * QUEUE_LEN),
            epoch_offset_us: epoch_us as i64 - (monotonic_ns() / 1000) as i64,
            counts: Arc::clone(&counts),
            failed: false,
        };
        let thread_stop = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("lcm-traffic".into())
            .spawn(move || writer.run(&thread_stop))?;
        let tap = |queue| TrafficTap {
            queue,
            counts: Arc::clone(&counts),
        };
        let (sent, received) = (tap(sent_tx), tap(received_tx));
        Ok((
            Self {
                counts,
                stop,
                writer: Some(thread),
            },
            sent,
            received,
        ))
    }

    /// Messages written and dropped so far.
    pub fn counts(&self) -> TrafficCounts {
        TrafficCounts {
            written: self.counts.written.load(Ordering::Relaxed),
            dropped: self.counts.dropped.load(Ordering::Relaxed),
        }
    }
}

impl Drop for TrafficLog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(writer) = self.writer.take() {
            let _ = writer.join();
        }
    }
}

/// The writer thread's state.
struct Writer {
    path: String,
    log: LogWriter<BufWriter<std::fs::File>>,
    queues: [QueueConsumer<Event, QUEUE_LEN>; 2],
    pending: Vec<Event>,
    epoch_offset_us: i64,
    counts: Arc<Counts>,
    failed: bool,
}

impl Writer {
    fn run(mut self, stop: &AtomicBool) {
        loop {
            let last = stop.load(Ordering::Relaxed);
            for q in &mut self.queues {
                while let Some(event) = q.pop() {
                    self.pending.push(event);
                }
            }
            // Unstable: no merge buffer; each queue is already in time order.
            self.pending.sort_unstable_by_key(|e| e.at_ns);
            let horizon_ns = if last {
                u64::MAX
            } else {
                monotonic_ns().saturating_sub(HOLD_BACK_NS)
            };
            let due = self.pending.partition_point(|e| e.at_ns < horizon_ns);
            for k in 0..due {
                let event = self.pending[k];
                self.write(&event);
            }
            self.pending.drain(..due);
            if last {
                break;
            }
            std::thread::sleep(WRITER_POLL);
        }
        if !self.failed
            && let Err(e) = self.log.into_inner()
        {
            eprintln!("dribble-rt: warning: LCM traffic log {}: {e}", self.path);
        }
    }

    fn write(&mut self, event: &Event) {
        if self.failed {
            self.counts.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let channel = std::str::from_utf8(&event.channel[..usize::from(event.channel_len)]);
        let timestamp_us = (self.epoch_offset_us + (event.at_ns / 1000) as i64).max(0) as u64;
        let payload = &event.payload[..usize::from(event.len)];
        match channel.map(|c| self.log.write_event(timestamp_us, c, payload)) {
            Ok(Ok(_)) => {
                self.counts.written.fetch_add(1, Ordering::Relaxed);
            }
            Ok(Err(e)) => {
                eprintln!(
                    "dribble-rt: warning: LCM traffic log {}: {e}; recording stopped",
                    self.path
                );
                self.failed = true;
                self.counts.dropped.fetch_add(1, Ordering::Relaxed);
            }
            Err(_) => {
                self.counts.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}
