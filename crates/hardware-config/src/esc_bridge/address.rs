//! `esc-bridge.toml`'s `address`: where the flight controller is. Parsed here, so that the
//! config's validation and the bridge's `transport` read it the same way; the bridge opens it.
//!
//! The addresses are mavlink's: `serial:/dev/ttyX:BAUD`, `udpin:IP:PORT`, `udpout:IP:PORT`.

use std::net::{SocketAddr, ToSocketAddrs};
use std::str::FromStr;

/// Where the flight controller is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    UdpIn(SocketAddr),
    UdpOut(SocketAddr),
    Serial { path: String, baud: u32 },
}

/// An address that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AddressError {
    /// Not one of the three schemes.
    #[error("`{0}`: expected serial:PATH:BAUD, udpin:IP:PORT or udpout:IP:PORT")]
    Scheme(String),
    /// The host and port do not resolve.
    #[error("`{address}`: {reason}")]
    Socket { address: String, reason: String },
    /// The baud rate is not a positive integer.
    #[error("`{0}`: the baud rate must be a positive integer")]
    Baud(String),
}

impl FromStr for Address {
    type Err = AddressError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (scheme, rest) = s
            .split_once(':')
            .ok_or_else(|| AddressError::Scheme(s.into()))?;
        let socket = |rest: &str| {
            rest.to_socket_addrs()
                .map_err(|e| e.to_string())
                .and_then(|mut a| a.next().ok_or_else(|| "resolves to nothing".to_string()))
                .map_err(|reason| AddressError::Socket {
                    address: s.into(),
                    reason,
                })
        };
        match scheme {
            "udpin" => Ok(Self::UdpIn(socket(rest)?)),
            "udpout" => Ok(Self::UdpOut(socket(rest)?)),
            "serial" => {
                let (path, baud) = rest
                    .rsplit_once(':')
                    .ok_or_else(|| AddressError::Baud(s.into()))?;
                let baud: u32 = baud.parse().map_err(|_| AddressError::Baud(s.into()))?;
                if baud == 0 || path.is_empty() {
                    return Err(AddressError::Baud(s.into()));
                }
                Ok(Self::Serial {
                    path: path.into(),
                    baud,
                })
            }
            _ => Err(AddressError::Scheme(s.into())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse() {
        assert_eq!(
            "serial:/dev/ttyACM0:921600".parse(),
            Ok(Address::Serial {
                path: "/dev/ttyACM0".into(),
                baud: 921_600
            })
        );
        assert_eq!(
            "udpin:127.0.0.1:14540".parse(),
            Ok(Address::UdpIn(([127, 0, 0, 1], 14540).into()))
        );
        assert_eq!(
            "udpout:127.0.0.1:14550".parse(),
            Ok(Address::UdpOut(([127, 0, 0, 1], 14550).into()))
        );
        for bad in [
            "tcpout:1.2.3.4:5",
            "serial:/dev/ttyS0",
            "serial:/dev/ttyS0:fast",
            "udpin:nowhere",
            "udpin",
        ] {
            assert!(bad.parse::<Address>().is_err(), "{bad}");
        }
    }
}
