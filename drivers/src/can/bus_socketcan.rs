//! Linux SocketCAN backend (feature `socketcan`, off by default so CI needs no CAN stack).
//!
//! Opens a raw CAN socket on an interface (`can0`, or `vcan0` for a virtual bus), non-blocking, with
//! controller error frames enabled so bus-off is reported. Frames convert between our [`CanFrame`] and
//! `socketcan::CanFrame` here and nowhere else. Compiled and documented; exercised only where a CAN
//! interface exists (`ip link add dev vcan0 type vcan && ip link set up vcan0`).

use std::io::ErrorKind;

use socketcan::{
    CanDataFrame, CanRemoteFrame, EmbeddedFrame, ExtendedId, Id, Socket, SocketOptions, StandardId,
};

use super::frame::{BusError, CanBus, CanFrame, ERR_CLASS_BUSOFF};

/// A non-blocking SocketCAN endpoint.
#[derive(Debug)]
pub struct SocketCanBus {
    socket: socketcan::CanSocket,
}

impl SocketCanBus {
    /// Opens `iface` non-blocking with all error frames delivered.
    pub fn open(iface: &str) -> std::io::Result<Self> {
        let socket = socketcan::CanSocket::open(iface)?;
        socket.set_nonblocking(true)?;
        socket.set_error_filter_accept_all()?;
        Ok(Self { socket })
    }
}

/// Converts our frame into socketcan's (`None` for an error frame, which user space cannot send).
pub fn to_socketcan(f: &CanFrame) -> Option<socketcan::CanFrame> {
    if f.is_error() {
        return None;
    }
    let id: Id = if f.is_extended() {
        Id::Extended(ExtendedId::new(f.id())?)
    } else {
        Id::Standard(StandardId::new(u16::try_from(f.id()).ok()?)?)
    };
    if f.is_remote() {
        CanRemoteFrame::new_remote(id, usize::from(f.dlc())).map(socketcan::CanFrame::Remote)
    } else {
        CanDataFrame::new(id, f.data()).map(socketcan::CanFrame::Data)
    }
}

/// Converts socketcan's frame into ours.
pub fn from_socketcan(f: &socketcan::CanFrame) -> Option<CanFrame> {
    match f {
        socketcan::CanFrame::Error(e) => CanFrame::new_error(e.error_bits(), e.data()).ok(),
        socketcan::CanFrame::Remote(r) => match r.id() {
            Id::Standard(s) => CanFrame::new_remote(s.as_raw(), r.dlc() as u8).ok(),
            Id::Extended(_) => None,
        },
        socketcan::CanFrame::Data(d) => match d.id() {
            Id::Standard(s) => CanFrame::new(s.as_raw(), d.data()).ok(),
            Id::Extended(x) => CanFrame::new_extended(x.as_raw(), d.data()).ok(),
        },
    }
}

fn io(e: &std::io::Error) -> BusError {
    match e.kind() {
        ErrorKind::WouldBlock => BusError::TxFull,
        // ENETDOWN: the interface went down, which is what bus-off looks like from user space.
        ErrorKind::NetworkDown => BusError::BusOff,
        k => BusError::Io(k),
    }
}

impl CanBus for SocketCanBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let f = to_socketcan(frame).ok_or(BusError::Io(ErrorKind::InvalidInput))?;
        self.socket.write_frame(&f).map_err(|e| io(&e))
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        match self.socket.read_frame() {
            Ok(socketcan::CanFrame::Error(e)) if e.error_bits() & ERR_CLASS_BUSOFF != 0 => {
                Err(BusError::BusOff)
            }
            Ok(f) => Ok(from_socketcan(&f)),
            Err(e) if e.kind() == ErrorKind::WouldBlock => Ok(None),
            Err(e) => Err(io(&e)),
        }
    }
}

/// What needs no kernel CAN interface: the frame conversions both ways, and opening an interface
/// that is not there (a clear error, whether or not the kernel has SocketCAN at all).
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_convert_to_socketcan_and_back_unchanged() {
        let frames = [
            CanFrame::new(0x201, &[0x0f, 0x00, 0x10, 0x27, 0x00, 0x00]).unwrap(),
            CanFrame::new(0x080, &[]).unwrap(),
            CanFrame::new_extended(0x1234_5678, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
            CanFrame::new_remote(0x701, 1).unwrap(),
        ];
        for f in frames {
            let s = to_socketcan(&f).unwrap();
            assert_eq!(from_socketcan(&s), Some(f), "{f:?}");
        }
        assert_eq!(to_socketcan(&CanFrame::new_error(ERR_CLASS_BUSOFF, &[0; 8]).unwrap()), None);
    }

    #[test]
    fn an_interface_that_is_not_there_is_an_error_not_a_panic() {
        assert!(SocketCanBus::open("sangnosuch0").is_err());
    }
}
