//! The link to the flight controller: a serial port on the vehicle, UDP for tests and SITL.
//!
//! The addresses are mavlink's (`serial:/dev/ttyX:BAUD`, `udpin:IP:PORT`, `udpout:IP:PORT`;
//! [`Address`] is parsed in `voliro-hardware-config`, with the rest of `esc-bridge.toml`), but
//! the bytes are read here rather than through `mavlink::connect`, whose reader drops bad
//! frames without counting them (see `frame.rs`).
//!
//! - `udpin` binds the address and answers the sender of the newest datagram that held a
//!   valid frame from the flight controller: a foreign sender cannot divert the outputs.
//! - `udpout` sends to the address from an ephemeral port connected to it, so the kernel
//!   drops datagrams from anyone else.

use std::io::{self, Read, Write};
use std::net::{SocketAddr, UdpSocket};
use std::sync::{Arc, Mutex};
use std::time::Duration;

pub use voliro_hardware_config::esc_bridge::address::{Address, AddressError};

/// The link could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The socket could not be bound or connected.
    #[error("UDP {address}: {source}")]
    Udp {
        address: SocketAddr,
        source: io::Error,
    },
    /// The serial port could not be opened or configured.
    #[error("serial port {path}: {reason}")]
    Serial { path: String, reason: String },
}

/// What one read produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Chunk {
    /// Nothing within the read timeout.
    Timeout,
    /// `len` bytes of a stream.
    Stream { len: usize },
    /// A whole datagram of `len` bytes from `from`.
    Datagram { len: usize, from: SocketAddr },
}

enum ReaderKind {
    Udp(UdpSocket),
    Serial(Box<dyn serialport::SerialPort>),
}

enum WriterKind {
    Udp(UdpSocket),
    Serial(Box<dyn serialport::SerialPort>),
}

/// The receiving half.
pub struct LinkReader {
    kind: ReaderKind,
    peer: Arc<Mutex<Option<SocketAddr>>>,
    learns_peer: bool,
}

/// The sending half.
pub struct LinkWriter {
    kind: WriterKind,
    peer: Arc<Mutex<Option<SocketAddr>>>,
}

/// Opens the link; reads give up after `read_timeout` so the reader can watch for shutdown.
pub fn open(
    address: &Address,
    read_timeout: Duration,
) -> Result<(LinkReader, LinkWriter), LinkError> {
    match address {
        Address::UdpIn(bind) => {
            let udp = |source| LinkError::Udp {
                address: *bind,
                source,
            };
            let socket = UdpSocket::bind(bind).map_err(udp)?;
            socket.set_read_timeout(Some(read_timeout)).map_err(udp)?;
            let writer = socket.try_clone().map_err(udp)?;
            Ok(halves(
                ReaderKind::Udp(socket),
                WriterKind::Udp(writer),
                None,
                true,
            ))
        }
        Address::UdpOut(peer) => {
            let udp = |source| LinkError::Udp {
                address: *peer,
                source,
            };
            let local: SocketAddr = if peer.is_ipv4() {
                ([0, 0, 0, 0], 0).into()
            } else {
                ([0u16; 8], 0).into()
            };
            let socket = UdpSocket::bind(local).map_err(udp)?;
            socket.connect(peer).map_err(udp)?;
            socket.set_read_timeout(Some(read_timeout)).map_err(udp)?;
            let writer = socket.try_clone().map_err(udp)?;
            Ok(halves(
                ReaderKind::Udp(socket),
                WriterKind::Udp(writer),
                Some(*peer),
                false,
            ))
        }
        Address::Serial { path, baud } => {
            let serial = |e: serialport::Error| LinkError::Serial {
                path: path.clone(),
                reason: e.to_string(),
            };
            // 8N1, no flow control: serialport's defaults, and what PX4's TELEM ports use.
            let port = serialport::new(path, *baud)
                .timeout(read_timeout)
                .open()
                .map_err(serial)?;
            let writer = port.try_clone().map_err(serial)?;
            Ok(halves(
                ReaderKind::Serial(port),
                WriterKind::Serial(writer),
                None,
                false,
            ))
        }
    }
}

fn halves(
    reader: ReaderKind,
    writer: WriterKind,
    peer: Option<SocketAddr>,
    learns_peer: bool,
) -> (LinkReader, LinkWriter) {
    let peer = Arc::new(Mutex::new(peer));
    (
        LinkReader {
            kind: reader,
            peer: peer.clone(),
            learns_peer,
        },
        LinkWriter { kind: writer, peer },
    )
}

fn is_timeout(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
    )
}

impl LinkReader {
    /// Reads what has arrived into `buf`, waiting at most the read timeout.
    pub fn read(&mut self, buf: &mut [u8]) -> io::Result<Chunk> {
        let result = match &mut self.kind {
            ReaderKind::Udp(socket) => socket
                .recv_from(buf)
                .map(|(len, from)| Chunk::Datagram { len, from }),
            ReaderKind::Serial(port) => port.read(buf).map(|len| Chunk::Stream { len }),
        };
        match result {
            Err(e) if is_timeout(&e) => Ok(Chunk::Timeout),
            other => other,
        }
    }

    /// `from` sent a valid frame of the flight controller: answer it from now on (`udpin`).
    pub fn confirm_peer(&self, from: SocketAddr) {
        if !self.learns_peer {
            return;
        }
        if let Ok(mut peer) = self.peer.lock() {
            if *peer != Some(from) {
                tracing::info!(%from, "flight controller found");
                *peer = Some(from);
            }
        }
    }
}

impl LinkWriter {
    /// Sends one frame. `Ok(false)`: no peer is known yet (`udpin` before the FC spoke).
    pub fn send(&mut self, frame: &[u8]) -> io::Result<bool> {
        match &mut self.kind {
            WriterKind::Serial(port) => port.write_all(frame).map(|()| true),
            WriterKind::Udp(socket) => {
                if socket.peer_addr().is_ok() {
                    return socket.send(frame).map(|_| true);
                }
                let peer = self.peer.lock().ok().and_then(|p| *p);
                match peer {
                    Some(peer) => socket.send_to(frame, peer).map(|_| true),
                    None => Ok(false),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serialport::SerialPort;

    #[test]
    fn udpin_answers_only_a_confirmed_peer() {
        let (mut reader, mut writer) = open(
            &"udpin:127.0.0.1:0".parse().unwrap(),
            Duration::from_secs(5),
        )
        .unwrap();
        let ReaderKind::Udp(socket) = &reader.kind else {
            panic!()
        };
        let bound = socket.local_addr().unwrap();
        assert!(!writer.send(b"x").unwrap(), "nobody to send to yet");

        let fc = UdpSocket::bind("127.0.0.1:0").unwrap();
        fc.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        fc.send_to(b"hello", bound).unwrap();
        let mut buf = [0u8; 64];
        let Chunk::Datagram { len, from } = reader.read(&mut buf).unwrap() else {
            panic!()
        };
        assert_eq!(&buf[..len], b"hello");
        assert!(
            !writer.send(b"x").unwrap(),
            "a datagram alone is not proof of the FC"
        );
        reader.confirm_peer(from);
        assert!(writer.send(b"reply").unwrap());
        let (len, _) = fc.recv_from(&mut buf).unwrap();
        assert_eq!(&buf[..len], b"reply");
    }

    #[test]
    fn a_serial_port_is_a_byte_stream_both_ways() {
        let (mut fc, fc_end) = serialport::TTYPort::pair().unwrap();
        let path = fc_end.name().unwrap();
        let address = Address::Serial {
            path,
            baud: 921_600,
        };
        let (mut reader, mut writer) = open(&address, Duration::from_secs(5)).unwrap();
        fc.write_all(b"frame bytes").unwrap();
        let mut got = Vec::new();
        let mut buf = [0u8; 64];
        while got.len() < 11 {
            match reader.read(&mut buf).unwrap() {
                Chunk::Stream { len } => got.extend_from_slice(&buf[..len]),
                other => panic!("{other:?}"),
            }
        }
        assert_eq!(got, b"frame bytes");
        assert!(writer.send(b"out").unwrap());
        let mut back = [0u8; 3];
        fc.set_timeout(Duration::from_secs(5)).unwrap();
        fc.read_exact(&mut back).unwrap();
        assert_eq!(&back, b"out");
    }

    #[test]
    fn a_quiet_link_times_out_instead_of_blocking() {
        let (mut reader, _writer) = open(
            &"udpin:127.0.0.1:0".parse().unwrap(),
            Duration::from_millis(10),
        )
        .unwrap();
        assert_eq!(reader.read(&mut [0u8; 16]).unwrap(), Chunk::Timeout);
    }
}
