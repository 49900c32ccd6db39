//! Connection addresses: rust-mavlink strings (`udpin:host:port`, `udpout:`, `udpbcast:`,
//! `tcpin:`, `tcpout:`, `serial:/dev/tty:baud`, `file:`) and the MAVSDK-style URLs PX4 users
//! paste (`udp://:14540`, `udpin://host:port`, `udpout://host:port`, `tcp://host:port`,
//! `tcpin://`, `tcpout://`, `serial:///dev/ttyUSB0:57600`), all mapped to rust-mavlink's form.

use super::LinkError;

/// The bridge's default address: listen for PX4 SITL's offboard link on every interface.
pub const DEFAULT_ADDRESS: &str = "udpin:0.0.0.0:14540";

/// MAVSDK's default UDP port when a URL names none.
const DEFAULT_UDP_PORT: u16 = 14540;
/// MAVSDK's default serial baud rate when a URL names none.
const DEFAULT_BAUD: u32 = 57600;

/// Map any accepted address spelling to the rust-mavlink string `mavlink::connect_async` takes.
///
/// MAVSDK semantics: `udp://` (deprecated) and `udpin://` listen, an empty host means every
/// interface; `udpout://` sends to the given remote; `tcp://` connects out (client).
pub fn normalize(address: &str) -> Result<String, LinkError> {
    let a = address.trim();
    let bad = |reason: &'static str| LinkError::Address {
        address: address.to_string(),
        reason,
    };
    if let Some((scheme, rest)) = a.split_once("://") {
        let scheme = scheme.to_ascii_lowercase();
        return match scheme.as_str() {
            "udp" | "udpin" => Ok(format!("udpin:{}", host_port(rest, "0.0.0.0", true)?)),
            "udpout" => Ok(format!("udpout:{}", host_port(rest, "127.0.0.1", false)?)),
            "udpbcast" => Ok(format!("udpbcast:{}", host_port(rest, "", false)?)),
            "tcp" | "tcpout" => Ok(format!("tcpout:{}", host_port(rest, "127.0.0.1", false)?)),
            "tcpin" => Ok(format!("tcpin:{}", host_port(rest, "0.0.0.0", false)?)),
            "serial" => {
                if rest.is_empty() {
                    return Err(bad("missing serial device"));
                }
                match rest.rsplit_once(':') {
                    Some((dev, baud)) if baud.parse::<u32>().is_ok() && !dev.is_empty() => {
                        Ok(format!("serial:{dev}:{baud}"))
                    }
                    _ => Ok(format!("serial:{rest}:{DEFAULT_BAUD}")),
                }
            }
            _ => Err(bad(
                "unknown scheme (udp://, udpin://, udpout://, tcp://, serial://)",
            )),
        };
    }
    let (scheme, rest) = a
        .split_once(':')
        .ok_or(bad("expected SCHEME:HOST:PORT, e.g. udpin:0.0.0.0:14540"))?;
    match scheme {
        "udpin" | "udpout" | "udpbcast" | "tcpin" | "tcpout" => {
            let (host, port) = rest
                .rsplit_once(':')
                .ok_or(bad("expected HOST:PORT after the scheme"))?;
            if host.is_empty() {
                return Err(bad("empty host"));
            }
            port.parse::<u16>()
                .map_err(|_| bad("port is not a number"))?;
            Ok(a.to_string())
        }
        "serial" => {
            let (dev, baud) = rest
                .rsplit_once(':')
                .ok_or(bad("expected serial:DEVICE:BAUD"))?;
            if dev.is_empty() {
                return Err(bad("empty serial device"));
            }
            baud.parse::<u32>()
                .map_err(|_| bad("baud is not a number"))?;
            Ok(a.to_string())
        }
        "file" => {
            if rest.is_empty() {
                return Err(bad("empty file path"));
            }
            Ok(a.to_string())
        }
        _ => Err(bad(
            "unknown scheme (udpin, udpout, udpbcast, tcpin, tcpout, serial, file)",
        )),
    }
}

/// `[host][:port]` → `host:port`, filling an empty host with `default_host` and, when
/// `port_optional`, a missing port with MAVSDK's 14540.
fn host_port(rest: &str, default_host: &str, port_optional: bool) -> Result<String, LinkError> {
    let bad = |reason: &'static str| LinkError::Address {
        address: rest.to_string(),
        reason,
    };
    let rest = rest.trim_end_matches('/');
    let (host, port) = match rest.rsplit_once(':') {
        // IPv6 literals are not supported by rust-mavlink's parser either; keep it simple.
        Some((h, p)) => (
            h,
            p.parse::<u16>().map_err(|_| bad("port is not a number"))?,
        ),
        None if port_optional => (rest, DEFAULT_UDP_PORT),
        None => return Err(bad("missing :PORT")),
    };
    let host = if host.is_empty() { default_host } else { host };
    if host.is_empty() {
        return Err(bad("missing host"));
    }
    Ok(format!("{host}:{port}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rust_mavlink_strings_pass_through() {
        for a in [
            "udpin:0.0.0.0:14540",
            "udpout:127.0.0.1:14580",
            "udpbcast:192.168.1.255:14550",
            "tcpin:0.0.0.0:5760",
            "tcpout:127.0.0.1:5760",
            "serial:/dev/ttyUSB0:57600",
            "file:/tmp/x.tlog",
        ] {
            assert_eq!(normalize(a).unwrap(), a);
        }
    }

    #[test]
    fn mavsdk_urls_map_to_rust_mavlink() {
        let cases = [
            ("udp://:14540", "udpin:0.0.0.0:14540"),
            ("udp://", "udpin:0.0.0.0:14540"),
            ("udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540"),
            ("udpin://127.0.0.1:14541", "udpin:127.0.0.1:14541"),
            ("udpout://10.0.0.2:14580", "udpout:10.0.0.2:14580"),
            ("tcp://127.0.0.1:5760", "tcpout:127.0.0.1:5760"),
            ("tcpout://127.0.0.1:5760", "tcpout:127.0.0.1:5760"),
            ("tcpin://:5760", "tcpin:0.0.0.0:5760"),
            ("serial:///dev/ttyUSB0:57600", "serial:/dev/ttyUSB0:57600"),
            ("serial:///dev/ttyACM0", "serial:/dev/ttyACM0:57600"),
            ("UDP://:14540", "udpin:0.0.0.0:14540"),
        ];
        for (input, want) in cases {
            assert_eq!(normalize(input).unwrap(), want, "{input}");
        }
    }

    #[test]
    fn rejects_garbage() {
        for a in [
            "",
            "14540",
            "udp:14540",
            "udpin:0.0.0.0",
            "udpin::14540",
            "udpin:0.0.0.0:abc",
            "http://x:1",
            "tcp://host",
            "serial://",
            "serial:/dev/ttyUSB0:fast",
        ] {
            assert!(normalize(a).is_err(), "{a} should be rejected");
        }
    }
}
