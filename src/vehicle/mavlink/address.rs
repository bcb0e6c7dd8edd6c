//! MAVLink connection strings, in rust-mavlink's syntax (mavlink.md §1, §14), parsed and checked
//! once at the edge so a typo is refused with the forms that are valid, before anything connects.
//!
//! It refuses what the bridge cannot use: `udpbcast:` (a companion computer talks to one
//! autopilot, never to a broadcast domain) and `file:` (a recorded log is not a vehicle).

use std::fmt;
use std::net::{IpAddr, SocketAddr};

/// Where the autopilot is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    /// Listen for UDP on this local address; replies go to whoever sent last (PX4 SITL: 14540).
    UdpIn(SocketAddr),
    /// Send UDP to this host and port.
    UdpOut {
        /// Host name or IP address.
        host: String,
        /// Port.
        port: u16,
    },
    /// Connect over TCP to this host and port (ArduPilot SITL: 127.0.0.1:5760).
    TcpOut {
        /// Host name or IP address.
        host: String,
        /// Port.
        port: u16,
    },
    /// Accept one TCP connection on this local address.
    TcpIn(SocketAddr),
    /// A serial device at a baud rate (a companion port: /dev/ttyAMA0 at 921600).
    Serial {
        /// The device path.
        device: String,
        /// Bits per second.
        baud: u32,
    },
}

/// The forms, for error messages.
pub const FORMS: &str = "udpin:IP:PORT, udpout:HOST:PORT, tcpout:HOST:PORT, tcpin:IP:PORT, \
                         serial:DEVICE:BAUD";

/// Serial speeds a flight controller's UART is set to; anything else is almost surely a typo.
const BAUD_RATES: [u32; 12] = [
    9_600, 19_200, 38_400, 57_600, 115_200, 230_400, 460_800, 500_000, 921_600, 1_000_000,
    1_500_000, 2_000_000,
];

/// Why a connection string was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("MAVLink address \"{input}\": {reason} (valid forms: {FORMS})")]
pub struct AddressError {
    /// What was given.
    pub input: String,
    /// What is wrong with it.
    pub reason: String,
}

impl Address {
    /// Parses a connection string.
    ///
    /// # Errors
    /// An unknown scheme, a missing or bad port, host, device or baud rate, named.
    pub fn parse(input: &str) -> Result<Address, AddressError> {
        let fail = |reason: String| AddressError {
            input: input.to_string(),
            reason,
        };
        let (scheme, rest) = input
            .split_once(':')
            .ok_or_else(|| fail("no scheme".into()))?;
        match scheme {
            "udpin" => Ok(Address::UdpIn(socket(rest).map_err(fail)?)),
            "tcpin" => Ok(Address::TcpIn(socket(rest).map_err(fail)?)),
            "udpout" | "tcpout" => {
                let (host, port) = host_port(rest).map_err(fail)?;
                Ok(if scheme == "udpout" {
                    Address::UdpOut { host, port }
                } else {
                    Address::TcpOut { host, port }
                })
            }
            "serial" => {
                let (device, baud) = rest
                    .rsplit_once(':')
                    .ok_or_else(|| fail("serial needs DEVICE:BAUD".into()))?;
                if device.is_empty() {
                    return Err(fail("the serial device is empty".into()));
                }
                let baud: u32 = baud
                    .parse()
                    .map_err(|_| fail(format!("baud rate \"{baud}\" is not a number")))?;
                if !BAUD_RATES.contains(&baud) {
                    return Err(fail(format!(
                        "baud rate {baud} is not one of {BAUD_RATES:?}"
                    )));
                }
                Ok(Address::Serial {
                    device: device.to_string(),
                    baud,
                })
            }
            "udpbcast" | "file" => Err(fail(format!(
                "{scheme}: is not a vehicle link (one autopilot, live)"
            ))),
            other => Err(fail(format!("unknown scheme \"{other}\""))),
        }
    }

    /// True when nothing can be sent before the autopilot has sent first (udpin learns its
    /// peer from the first packet; mavlink.md §14 pitfall 3).
    pub fn waits_for_peer(&self) -> bool {
        matches!(self, Address::UdpIn(_) | Address::TcpIn(_))
    }
}

fn port(text: &str) -> Result<u16, String> {
    match text.parse::<u16>() {
        Ok(0) => Err("port 0 is not a port to talk to".into()),
        Ok(p) => Ok(p),
        Err(_) => Err(format!("port \"{text}\" is not a number from 1 to 65535")),
    }
}

/// `IP:PORT`, with IPv6 in brackets.
fn socket(text: &str) -> Result<SocketAddr, String> {
    let (host, p) = text
        .rsplit_once(':')
        .ok_or_else(|| "needs IP:PORT".to_string())?;
    let bare = host.trim_start_matches('[').trim_end_matches(']');
    let ip: IpAddr = bare
        .parse()
        .map_err(|_| format!("\"{host}\" is not an IP address"))?;
    Ok(SocketAddr::new(ip, port(p)?))
}

/// `HOST:PORT`; a host name is kept as it is, resolved when connecting.
fn host_port(text: &str) -> Result<(String, u16), String> {
    let (host, p) = text
        .rsplit_once(':')
        .ok_or_else(|| "needs HOST:PORT".to_string())?;
    let valid = !host.is_empty()
        && host
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-._[]:".contains(c));
    if !valid {
        return Err(format!("\"{host}\" is not a host name or IP address"));
    }
    Ok((host.to_string(), port(p)?))
}

impl fmt::Display for Address {
    /// The string rust-mavlink connects with.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Address::UdpIn(a) => write!(f, "udpin:{a}"),
            Address::TcpIn(a) => write!(f, "tcpin:{a}"),
            Address::UdpOut { host, port } => write!(f, "udpout:{host}:{port}"),
            Address::TcpOut { host, port } => write!(f, "tcpout:{host}:{port}"),
            Address::Serial { device, baud } => write!(f, "serial:{device}:{baud}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn the_usual_forms_parse_and_print_back() {
        for s in [
            "udpin:0.0.0.0:14540",
            "udpout:127.0.0.1:14550",
            "tcpout:127.0.0.1:5760",
            "tcpout:sitl.local:5762",
            "tcpin:0.0.0.0:5760",
            "serial:/dev/ttyAMA0:921600",
            "serial:COM3:57600",
            "udpin:[::1]:14540",
        ] {
            let a = Address::parse(s).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(a.to_string(), s);
        }
        assert!(Address::parse("udpin:0.0.0.0:14540")
            .expect("valid")
            .waits_for_peer());
        assert!(!Address::parse("tcpout:127.0.0.1:5760")
            .expect("valid")
            .waits_for_peer());
    }

    #[test]
    fn refusals_name_what_is_wrong() {
        let cases = [
            ("127.0.0.1:5760", "unknown scheme"),
            ("tcp:127.0.0.1:5760", "unknown scheme \"tcp\""),
            ("udpin:localhost:14540", "not an IP address"),
            ("udpin:0.0.0.0:0", "port 0"),
            ("tcpout:127.0.0.1:65536", "not a number from 1 to 65535"),
            ("tcpout::5760", "not a host name"),
            ("serial:/dev/ttyAMA0", "DEVICE:BAUD"),
            ("serial:/dev/ttyAMA0:fast", "is not a number"),
            ("serial:/dev/ttyAMA0:92160", "not one of"),
            ("serial::921600", "device is empty"),
            ("udpbcast:255.255.255.255:14550", "not a vehicle link"),
            ("file:/tmp/flight.tlog", "not a vehicle link"),
            ("nonsense", "no scheme"),
        ];
        for (input, says) in cases {
            let e = Address::parse(input).expect_err(input).to_string();
            assert!(e.contains(says), "{input}: {e}");
            assert!(e.contains("valid forms"), "{input}: {e}");
        }
    }

    proptest! {
        #[test]
        fn arbitrary_text_never_panics_and_what_parses_prints_back(s in "\\PC{0,40}") {
            if let Ok(a) = Address::parse(&s) {
                prop_assert_eq!(Address::parse(&a.to_string()), Ok(a));
            }
        }
    }
}
