//! The byte pipe under a line: a real serial port, or any `Read + Write` (the in-memory fakes of
//! the tests), and the connectors that (re)open them.

use std::io::{self, ErrorKind, Read, Write};
use std::time::{Duration, Instant};

use serialport::{ClearBuffer, FlowControl, SerialPort, TTYPort};

/// A full-duplex byte stream with timed reads.
pub trait Transport: Send {
    fn write_all(&mut self, bytes: &[u8]) -> io::Result<()>;
    /// Reads what arrives within `timeout`; `Ok(0)` when nothing did.
    fn read_some(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize>;
    /// After a timeout: restarts output that an XOFF stopped. A drive sends XON when it has
    /// caught up; an XOFF that line noise made up would otherwise stop the line for good.
    fn resume_output(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// Opens a line's transport; called again after the port was lost.
pub trait Connector: Send {
    fn connect(&mut self) -> io::Result<Box<dyn Transport>>;
    /// The port, for messages.
    fn port(&self) -> &str;
}

/// A serial device opened with `serialport`: 8N1 at the configured rate.
pub struct SerialConnector {
    pub path: String,
    pub baud_rate: u32,
    /// Software flow control: the drive may pause the host's output with XOFF (the kernel
    /// honours it and hides the XON/XOFF bytes from the reader).
    pub xon_xoff: bool,
}

impl Connector for SerialConnector {
    fn connect(&mut self) -> io::Result<Box<dyn Transport>> {
        let flow = if self.xon_xoff {
            FlowControl::Software
        } else {
            FlowControl::None
        };
        let port = serialport::new(&self.path, self.baud_rate)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(flow)
            .timeout(Duration::from_millis(10))
            .open_native()
            .map_err(io::Error::from)?;
        // Bytes from before we opened belong to nobody.
        let _ = port.clear(ClearBuffer::All);
        Ok(Box::new(SerialTransport {
            port,
            xon_xoff: self.xon_xoff,
        }))
    }

    fn port(&self) -> &str {
        &self.path
    }
}

struct SerialTransport {
    port: TTYPort,
    xon_xoff: bool,
}

impl Transport for SerialTransport {
    fn write_all(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.port.set_timeout(Duration::from_millis(500))?;
        match Write::write_all(&mut self.port, bytes) {
            // Held off that long by an XOFF: no drive needs half a second to catch up, so it
            // was line noise. Output goes on, once.
            Err(e) if e.kind() == ErrorKind::TimedOut && self.xon_xoff => {
                self.resume_output()?;
                Write::write_all(&mut self.port, bytes)
            }
            result => result,
        }
    }

    fn read_some(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        self.port.set_timeout(timeout)?;
        match self.port.read(buf) {
            // A readable tty that yields nothing has hung up.
            Ok(0) => Err(io::Error::new(ErrorKind::BrokenPipe, "serial port hung up")),
            Ok(n) => Ok(n),
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::Interrupted => {
                Ok(0)
            }
            Err(e) => Err(e),
        }
    }

    fn resume_output(&mut self) -> io::Result<()> {
        if !self.xon_xoff {
            return Ok(());
        }
        // `tcflow(TCOON)` undoes only its own `TCOOFF`; an XOFF received is undone by an XON
        // or by turning IXON off (Linux restarts the output then), and on again.
        self.port.set_flow_control(FlowControl::None)?;
        self.port.set_flow_control(FlowControl::Software)?;
        Ok(())
    }
}

/// Any `Read + Write` as a transport. A read returning `WouldBlock`, `TimedOut` or 0 bytes
/// means "nothing yet"; the transport polls until the timeout.
pub struct IoTransport<T> {
    pub inner: T,
}

/// How long an [`IoTransport`] sleeps between polls of a stream that has nothing.
const POLL_SLEEP: Duration = Duration::from_micros(100);

impl<T: Read + Write + Send> Transport for IoTransport<T> {
    fn write_all(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.inner.write_all(bytes)?;
        self.inner.flush()
    }

    fn read_some(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        let deadline = Instant::now() + timeout;
        loop {
            match self.inner.read(buf) {
                Ok(n) if n > 0 => return Ok(n),
                Ok(_) => {}
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                Err(e) => return Err(e),
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(0);
            }
            std::thread::sleep(POLL_SLEEP.min(deadline - now));
        }
    }
}

/// A connector that builds an [`IoTransport`] with a closure (tests: an in-memory line).
pub struct IoConnector<F> {
    pub name: String,
    pub open: F,
}

impl<T, F> Connector for IoConnector<F>
where
    T: Read + Write + Send + 'static,
    F: FnMut() -> io::Result<T> + Send,
{
    fn connect(&mut self) -> io::Result<Box<dyn Transport>> {
        let inner = (self.open)()?;
        Ok(Box::new(IoTransport { inner }))
    }

    fn port(&self) -> &str {
        &self.name
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    /// Reads from `port` until `n` bytes came (a generous guard keeps a broken build from
    /// hanging).
    fn read_n(port: &mut dyn FnMut(&mut [u8]) -> usize, n: usize) -> Vec<u8> {
        let guard = Instant::now() + Duration::from_secs(5);
        let mut got = Vec::new();
        let mut buf = [0u8; 64];
        while got.len() < n && Instant::now() < guard {
            let k = port(&mut buf);
            got.extend_from_slice(&buf[..k]);
        }
        got
    }

    #[test]
    fn with_xon_xoff_the_flow_bytes_never_reach_the_reader_and_a_stray_xoff_is_overcome() {
        let (mut drive, host) = TTYPort::pair().unwrap();
        let mut connector = SerialConnector {
            path: host.name().unwrap(),
            baud_rate: 115_200,
            xon_xoff: true,
        };
        let mut transport = connector.connect().unwrap();
        drive.write_all(&[0x13, 0x11, b'7', b'\r', b'\n']).unwrap();
        let got = read_n(
            &mut |b| transport.read_some(b, Duration::from_millis(10)).unwrap(),
            3,
        );
        assert_eq!(got, b"7\r\n", "XOFF and XON are the kernel's, not answers");
        // An XOFF nobody follows with an XON: the output is stopped, then restarted.
        drive.write_all(&[0x13]).unwrap();
        transport.write_all(b"POS\r").unwrap();
        drive.set_timeout(Duration::from_millis(10)).unwrap();
        let got = read_n(&mut |b| drive.read(b).unwrap_or(0), 4);
        assert_eq!(got, b"POS\r");
    }
}
