//! The SocketCAN transport (Linux), behind the `socketcan` cargo feature. Kept thin: frames and
//! error frames are translated to [`CanEvent`]s, everything else lives in the shared code.

use super::CanError;
use super::transport::{CanEvent, CanFrame, CanTransport};
use socketcan::{CanDataFrame, CanSocket, EmbeddedFrame, Socket, SocketOptions, StandardId};
use std::io::ErrorKind;

/// Linux `CAN_ERR_FLAG`: the frame is an error frame.
const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// Linux `CAN_ERR_BUSOFF` class bit.
const CAN_ERR_BUSOFF: u32 = 0x0000_0040;
/// Linux `CAN_ERR_RESTARTED` class bit.
const CAN_ERR_RESTARTED: u32 = 0x0000_0100;
/// Linux `CAN_ERR_MASK`: the class bits of an error frame's id.
const CAN_ERR_MASK: u32 = 0x1FFF_FFFF;
/// Linux `CAN_EFF_FLAG` / `CAN_RTR_FLAG`: extended and remote frames are not MIT-mode replies.
const CAN_EFF_RTR_FLAGS: u32 = 0x8000_0000 | 0x4000_0000;

/// A raw CAN socket on one interface (`can0`), non-blocking, receiving error frames.
pub struct SocketCanTransport {
    socket: CanSocket,
}

impl SocketCanTransport {
    /// Open `interface` (e.g. `can0`, configured for 1 Mbit/s with `ip link`).
    pub fn open(interface: &str) -> Result<Self, CanError> {
        let socket = CanSocket::open(interface)?;
        socket.set_nonblocking(true)?;
        socket.set_error_filter_accept_all()?;
        Ok(Self { socket })
    }
}

impl CanTransport for SocketCanTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        let id = StandardId::new(frame.id).ok_or(CanError::FrameId { id: frame.id })?;
        let data = CanDataFrame::new(id, frame.data()).ok_or(CanError::FrameId { id: frame.id })?;
        match self.socket.write_frame(&data) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == ErrorKind::WouldBlock => Err(CanError::TxQueueFull),
            Err(e) => Err(CanError::Io(e)),
        }
    }

    fn try_receive(&mut self) -> Result<Option<CanEvent>, CanError> {
        loop {
            let raw = match self.socket.read_raw_frame() {
                Ok(raw) => raw,
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
                Err(e) => return Err(CanError::Io(e)),
            };
            let id = raw.can_id;
            if id & CAN_ERR_FLAG != 0 {
                let class = id & CAN_ERR_MASK;
                return Ok(Some(if class & CAN_ERR_BUSOFF != 0 {
                    CanEvent::BusOff
                } else if class & CAN_ERR_RESTARTED != 0 {
                    CanEvent::Restarted
                } else {
                    CanEvent::ErrorFrame { class }
                }));
            }
            if id & CAN_EFF_RTR_FLAGS != 0 {
                // Extended or remote frames are other devices' traffic, never MIT replies.
                continue;
            }
            let len = usize::from(raw.can_dlc.min(8));
            if let Some(frame) = CanFrame::new((id & 0x7FF) as u16, &raw.data[..len]) {
                return Ok(Some(CanEvent::Frame(frame)));
            }
        }
    }
}
