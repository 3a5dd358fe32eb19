//! A MAVLink connection address, parsed once into a typed value.

use std::net::{SocketAddr, ToSocketAddrs};
use std::str::FromStr;

use crate::error::InputError;

/// The transports a connection string can name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AddressKind {
    /// Listen for datagrams on a local address; reply to the latest sender.
    UdpIn(SocketAddr),
    /// Send datagrams to a remote address (and receive on the same socket).
    UdpOut(SocketAddr),
    /// Listen for one TCP client.
    TcpIn(SocketAddr),
    /// Connect to a TCP server.
    TcpOut(SocketAddr),
    /// A serial port at a baud rate.
    Serial {
        /// Device path, e.g. /dev/ttyAMA0.
        port: String,
        /// Baud rate.
        baud: u32,
    },
}

/// A parsed connection string such as `udpin:0.0.0.0:14540`,
/// `udpout:127.0.0.1:14550`, `tcpout:10.0.0.2:5760` or
/// `serial:/dev/ttyAMA0:921600`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Address {
    /// What the string names.
    pub kind: AddressKind,
}

fn socket(s: &str, full: &str) -> Result<SocketAddr, InputError> {
    let bad = |why: &str| InputError::invalid("connection address", format!("{full:?}: {why}"));
    let (host, port) = s
        .rsplit_once(':')
        .ok_or_else(|| bad("expected HOST:PORT"))?;
    if host.is_empty() {
        return Err(bad("empty host"));
    }
    port.parse::<u16>()
        .map_err(|_| bad("the port is not a number in 0..65535"))?;
    s.to_socket_addrs()
        .map_err(|e| bad(&format!("cannot resolve host: {e}")))?
        .next()
        .ok_or_else(|| bad("host resolves to nothing"))
}

impl FromStr for Address {
    type Err = InputError;

    fn from_str(s: &str) -> Result<Self, InputError> {
        let bad = |why: &str| InputError::invalid("connection address", format!("{s:?}: {why}"));
        let (proto, rest) = s.split_once(':').ok_or_else(|| {
            bad("expected udpin:|udpout:|tcpin:|tcpout:HOST:PORT or serial:DEVICE:BAUD")
        })?;
        let kind = match proto {
            "udpin" => AddressKind::UdpIn(socket(rest, s)?),
            "udpout" => AddressKind::UdpOut(socket(rest, s)?),
            "tcpin" => AddressKind::TcpIn(socket(rest, s)?),
            "tcpout" => AddressKind::TcpOut(socket(rest, s)?),
            "serial" => {
                let (port, baud) = rest
                    .rsplit_once(':')
                    .ok_or_else(|| bad("expected serial:DEVICE:BAUD"))?;
                let baud: u32 = baud
                    .parse()
                    .map_err(|_| bad("the baud rate is not a number"))?;
                if port.is_empty() || baud == 0 {
                    return Err(bad("empty device or zero baud rate"));
                }
                AddressKind::Serial {
                    port: port.to_string(),
                    baud,
                }
            }
            other => return Err(bad(&format!("unknown transport {other:?}"))),
        };
        Ok(Address { kind })
    }
}

impl std::fmt::Display for Address {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.kind {
            AddressKind::UdpIn(a) => write!(f, "udpin:{a}"),
            AddressKind::UdpOut(a) => write!(f, "udpout:{a}"),
            AddressKind::TcpIn(a) => write!(f, "tcpin:{a}"),
            AddressKind::TcpOut(a) => write!(f, "tcpout:{a}"),
            AddressKind::Serial { port, baud } => write!(f, "serial:{port}:{baud}"),
        }
    }
}

impl Address {
    /// The address in the form the `mavlink` crate's `connect_async` takes.
    pub fn to_mavlink_string(&self) -> String {
        self.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_transports() {
        let a: Address = "udpin:0.0.0.0:14540".parse().unwrap();
        assert_eq!(a.kind, AddressKind::UdpIn("0.0.0.0:14540".parse().unwrap()));
        assert_eq!(a.to_string(), "udpin:0.0.0.0:14540");
        let a: Address = "serial:/dev/ttyAMA0:921600".parse().unwrap();
        assert_eq!(
            a.kind,
            AddressKind::Serial {
                port: "/dev/ttyAMA0".into(),
                baud: 921600
            }
        );
        assert!(matches!(
            "tcpout:127.0.0.1:5760".parse::<Address>().unwrap().kind,
            AddressKind::TcpOut(_)
        ));
    }

    #[test]
    fn refuses_bad_strings() {
        for s in [
            "",
            "udp:1.2.3.4:5",
            "udpin:0.0.0.0",
            "udpin:0.0.0.0:99999",
            "udpout::14550",
            "serial:/dev/x:fast",
            "tcpin:1.2.3.4:x",
        ] {
            assert!(s.parse::<Address>().is_err(), "{s}");
        }
    }
}
