//! CAN frames and the transport seam: SocketCAN on the robot, an in-memory link in tests.

use super::CanError;
use dribble_hal::handoff::{QueueConsumer, QueueProducer, queue};

/// A classic CAN data frame with an 11-bit identifier.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CanFrame {
    /// Standard identifier (0..=0x7FF).
    pub id: u16,
    /// Data length, 0..=8.
    pub len: u8,
    /// Data; bytes past `len` are zero.
    pub bytes: [u8; 8],
}

impl CanFrame {
    /// A frame with `data` (at most 8 bytes) to standard id `id`; `None` if either is out of
    /// range.
    pub fn new(id: u16, data: &[u8]) -> Option<Self> {
        if id > 0x7FF || data.len() > 8 {
            return None;
        }
        let mut bytes = [0u8; 8];
        bytes[..data.len()].copy_from_slice(data);
        Some(Self {
            id,
            len: data.len() as u8,
            bytes,
        })
    }

    /// The data bytes.
    pub fn data(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len.min(8))]
    }
}

/// What a CAN interface can deliver.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CanEvent {
    /// A received data frame.
    Frame(CanFrame),
    /// An error frame from the controller (Linux `CAN_ERR_*` class bits in `class`).
    ErrorFrame {
        /// The error class bits.
        class: u32,
    },
    /// The controller went bus-off: nothing is sent or received until it restarts.
    BusOff,
    /// The controller restarted after bus-off.
    Restarted,
}

/// One CAN interface. Both calls are non-blocking.
pub trait CanTransport {
    /// Queue `frame` for transmission; an error when the interface cannot take it now.
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError>;
    /// The next received event, or `None` when there is none now.
    fn try_receive(&mut self) -> Result<Option<CanEvent>, CanError>;
}

/// Frames and events buffered per direction of a [`memory_link`].
pub const MEMORY_LINK_DEPTH: usize = 256;

/// One end of an in-memory CAN link: what one end sends the other receives. Lock-free and
/// allocation-free after construction, like a real interface's queues.
pub struct MemoryCanPort {
    tx: QueueProducer<CanEvent, MEMORY_LINK_DEPTH>,
    rx: QueueConsumer<CanEvent, MEMORY_LINK_DEPTH>,
}

/// A pair of connected in-memory ports: (host end, device end).
pub fn memory_link() -> (MemoryCanPort, MemoryCanPort) {
    let (a_tx, b_rx) = queue(CanEvent::Restarted);
    let (b_tx, a_rx) = queue(CanEvent::Restarted);
    (
        MemoryCanPort { tx: a_tx, rx: a_rx },
        MemoryCanPort { tx: b_tx, rx: b_rx },
    )
}

impl MemoryCanPort {
    /// Deliver an event (error frame, bus-off) to the other end, as a controller would.
    pub fn inject(&mut self, event: CanEvent) -> Result<(), CanError> {
        if self.tx.push(event) {
            Ok(())
        } else {
            Err(CanError::TxQueueFull)
        }
    }
}

impl CanTransport for MemoryCanPort {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        self.inject(CanEvent::Frame(*frame))
    }

    fn try_receive(&mut self) -> Result<Option<CanEvent>, CanError> {
        Ok(self.rx.pop())
    }
}
