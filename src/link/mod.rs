//! MAVLink glue: addresses, the frame conversions (the only place NED/FRD meets ENU/FLU),
//! message builders/decoders, autopilot profiles and vehicle selection. No tokio tasks here;
//! the async shell is `crate::app`.

pub mod address;
pub mod clock;
pub mod frames;
pub mod messages;
pub mod signing;
pub mod udp;

use mavlink::dialects::common::MavMessage;
use mavlink::error::{MessageReadError, ParserError};
use mavlink::{AsyncMavConnection, MavHeader};
use serde::{Deserialize, Serialize};

pub use udp::{Received, Rejection};

/// The bridge's connection: its own UDP transport ([`udp::UdpLink`]: pinned peer, counted
/// rejections) for `udpin:`/`udpout:`, rust-mavlink's connection for everything else (TCP,
/// serial, broadcast, file). One `Arc` feeds the receive task and every sender.
pub enum Conn {
    /// `udpin:` / `udpout:`.
    Udp(udp::UdpLink),
    /// Any other rust-mavlink address.
    Mav(mavlink::AsyncConnection<MavMessage>),
}

impl Conn {
    /// Send `msg` (MAVLink 2; signed if signing is on). `Ok(0)`: no peer to send to yet.
    pub async fn send(&self, header: &MavHeader, msg: &MavMessage) -> std::io::Result<usize> {
        match self {
            Conn::Udp(u) => u.send(header, msg).await,
            Conn::Mav(c) => c.send(header, msg).await.map_err(|e| match e {
                mavlink::error::MessageWriteError::Io(e) => e,
                e => std::io::Error::other(e.to_string()),
            }),
        }
    }

    /// The next message or rejection; `Err` only when the transport fails. rust-mavlink's
    /// reader skips bad-CRC frames and wrongly signed ones without a trace, so on non-UDP
    /// transports only undecodable payloads are seen as rejections.
    pub async fn recv(&self) -> std::io::Result<Received> {
        match self {
            Conn::Udp(u) => u.recv().await,
            Conn::Mav(c) => match c.recv().await {
                Ok((header, msg)) => Ok(Received::Message {
                    header,
                    msg,
                    from: None,
                }),
                Err(MessageReadError::Parse(ParserError::UnknownMessage { id })) => {
                    Ok(Received::Rejected(Rejection::UnknownId(id)))
                }
                Err(MessageReadError::Parse(_)) => Ok(Received::Rejected(Rejection::Malformed)),
                Err(MessageReadError::Io(e)) => Err(e),
            },
        }
    }

    /// Pin replies to `addr` (UDP; see [`udp::UdpLink::pin`]).
    pub fn pin(&self, addr: std::net::SocketAddr) {
        if let Conn::Udp(u) = self {
            u.pin(addr);
        }
    }

    /// Unpin (UDP; see [`udp::UdpLink::unpin`]).
    pub fn unpin(&self) {
        if let Conn::Udp(u) = self {
            u.unpin();
        }
    }

    /// Whether this link has a peer address that can be pinned and is not yet.
    pub fn wants_pin(&self) -> bool {
        matches!(self, Conn::Udp(u) if u.pinned().is_none())
    }

    /// MAVLink 2 signing with `key` (`None`: off); unsigned input dropped if `require`d.
    pub fn setup_signing(&mut self, key: Option<&signing::SigningKey>, require: bool) {
        match self {
            Conn::Udp(u) => u.setup_signing(key.map(|k| *k.bytes()), signing::LINK_ID, require),
            Conn::Mav(c) => c.setup_signing(key.map(|k| signing::config(k, require))),
        }
    }
}

/// Errors of the link layer.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// An address string could not be understood.
    #[error("bad connection address `{address}`: {reason}")]
    Address {
        /// What was given.
        address: String,
        /// Why it was rejected.
        reason: &'static str,
    },
    /// Opening the transport failed.
    #[error("cannot open `{address}`: {source}")]
    Open {
        /// The (normalized) address.
        address: String,
        /// The IO error.
        source: std::io::Error,
    },
}

fn configure(mut conn: mavlink::AsyncConnection<MavMessage>) -> Conn {
    conn.set_protocol_version(mavlink::MavlinkVersion::V2);
    // PX4/pymavlink may talk MAVLink 1 first: accept both.
    conn.set_allow_recv_any_version(true);
    Conn::Mav(conn)
}

fn resolve(addr: &str, norm: &str) -> Result<std::net::SocketAddr, LinkError> {
    use std::net::ToSocketAddrs;
    let open = |source| LinkError::Open {
        address: norm.to_string(),
        source,
    };
    addr.to_socket_addrs()
        .map_err(open)?
        .next()
        .ok_or_else(|| open(std::io::Error::other("the host resolves to no address")))
}

/// Open a connection from any accepted address spelling (see [`address::normalize`]).
pub async fn connect(addr: &str) -> Result<Conn, LinkError> {
    let norm = address::normalize(addr)?;
    let open = |source| LinkError::Open {
        address: norm.clone(),
        source,
    };
    if let Some(hp) = norm.strip_prefix("udpin:") {
        let sock = std::net::UdpSocket::bind(resolve(hp, &norm)?).map_err(open)?;
        return udp::UdpLink::listen(sock).map(Conn::Udp).map_err(open);
    }
    if let Some(hp) = norm.strip_prefix("udpout:") {
        let dest = resolve(hp, &norm)?;
        let any: std::net::SocketAddr = if dest.is_ipv4() {
            (std::net::Ipv4Addr::UNSPECIFIED, 0).into()
        } else {
            (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
        };
        let sock = std::net::UdpSocket::bind(any).map_err(open)?;
        return udp::UdpLink::to(sock, dest).map(Conn::Udp).map_err(open);
    }
    let conn = mavlink::connect_async::<MavMessage>(&norm)
        .await
        .map_err(open)?;
    Ok(configure(conn))
}

/// Open a `udpin` connection on an already bound socket (tests and the demo bind
/// `127.0.0.1:0` first so the port is known before the vehicle starts).
pub async fn connect_udp_socket(socket: std::net::UdpSocket) -> Result<Conn, LinkError> {
    let address = socket
        .local_addr()
        .map(|a| a.to_string())
        .unwrap_or_default();
    udp::UdpLink::listen(socket)
        .map(Conn::Udp)
        .map_err(|source| LinkError::Open { address, source })
}

/// Which autopilot semantics to speak.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// PX4: OFFBOARD (main 6), hold = AUTO_LOITER, normalized thrust 0..1.
    #[default]
    Px4,
    /// ArduPilot Copter: GUIDED_NOGPS (20); thrust as thrust needs GUID_OPTIONS bit 3.
    Ardupilot,
}

/// A flight mode as (DO_SET_MODE param2, param3) and its HEARTBEAT.custom_mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Mode {
    /// DO_SET_MODE param2 (PX4 main mode / ArduPilot mode number).
    pub main: u8,
    /// DO_SET_MODE param3 (PX4 sub mode; 0 for ArduPilot).
    pub sub: u8,
}

impl Mode {
    /// HEARTBEAT.custom_mode for this mode under `profile`.
    pub fn custom_mode(self, profile: Profile) -> u32 {
        match profile {
            Profile::Px4 => (self.main as u32) << 16 | (self.sub as u32) << 24,
            Profile::Ardupilot => self.main as u32,
        }
    }
}

/// PX4 custom modes (protocol.md §1.3).
pub mod px4 {
    use super::Mode;
    /// OFFBOARD.
    pub const OFFBOARD: Mode = Mode { main: 6, sub: 0 };
    /// AUTO_LOITER (MAVSDK "Hold").
    pub const HOLD: Mode = Mode { main: 4, sub: 3 };
    /// AUTO_LAND.
    pub const LAND: Mode = Mode { main: 4, sub: 6 };
    /// POSCTL (PX4's offboard-loss failsafe mode).
    pub const POSCTL: Mode = Mode { main: 3, sub: 0 };
}

/// ArduPilot Copter modes.
pub mod ardupilot {
    use super::Mode;
    /// GUIDED_NOGPS: takes SET_ATTITUDE_TARGET without position estimate.
    pub const GUIDED_NOGPS: Mode = Mode { main: 20, sub: 0 };
    /// LOITER (hold position).
    pub const LOITER: Mode = Mode { main: 5, sub: 0 };
    /// LAND.
    pub const LAND: Mode = Mode { main: 9, sub: 0 };
    /// GUID_OPTIONS bit 3: SetAttitudeTarget thrust is thrust, not climb rate.
    pub const GUID_OPTIONS_THRUST_AS_THRUST: i64 = 8;
}

impl Profile {
    /// The external-control mode.
    pub fn offboard(self) -> Mode {
        match self {
            Profile::Px4 => px4::OFFBOARD,
            Profile::Ardupilot => ardupilot::GUIDED_NOGPS,
        }
    }
    /// The position-hold mode.
    pub fn hold(self) -> Mode {
        match self {
            Profile::Px4 => px4::HOLD,
            Profile::Ardupilot => ardupilot::LOITER,
        }
    }
    /// The landing mode (PX4 lands on NAV_LAND; the mode is what HEARTBEAT shows).
    pub fn land(self) -> Mode {
        match self {
            Profile::Px4 => px4::LAND,
            Profile::Ardupilot => ardupilot::LAND,
        }
    }
    /// The command that lands: PX4 NAV_LAND (AUTO_LAND at the current position); ArduPilot
    /// the LAND mode (as its GCSs do).
    pub fn land_command(self) -> messages::Command {
        match self {
            Profile::Px4 => messages::Command::Land,
            Profile::Ardupilot => messages::Command::SetMode(ardupilot::LAND),
        }
    }
}

/// Picks the vehicle to talk to and filters everyone else out: a configured sysid, else the
/// first autopilot HEARTBEAT (compid 1, autopilot ≠ INVALID (8)). Once locked, other systems
/// (a second autopilot, a GCS, another companion) are ignored.
#[derive(Clone, Copy, Debug, Default)]
pub struct VehicleFilter {
    configured: Option<u8>,
    locked: Option<u8>,
}

impl VehicleFilter {
    /// `target_sysid`: `Some(id)` to talk only to that system.
    pub fn new(target_sysid: Option<u8>) -> Self {
        VehicleFilter {
            configured: target_sysid,
            locked: None,
        }
    }

    /// The locked vehicle's sysid.
    pub fn target(&self) -> Option<u8> {
        self.locked
    }

    /// Should a message from (`sysid`, `compid`) be processed? Locks onto the vehicle on its
    /// first autopilot HEARTBEAT.
    pub fn accept(&mut self, sysid: u8, compid: u8, msg: &MavMessage) -> bool {
        if let Some(t) = self.locked {
            return sysid == t && compid == messages::AUTOPILOT_COMPID;
        }
        if compid != messages::AUTOPILOT_COMPID {
            return false;
        }
        if let Some(c) = self.configured
            && c != sysid
        {
            return false;
        }
        if let MavMessage::HEARTBEAT(h) = msg
            && h.autopilot as u8 != 8
        {
            self.locked = Some(sysid);
            return true;
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn custom_mode_encoding() {
        assert_eq!(px4::OFFBOARD.custom_mode(Profile::Px4), 393216);
        assert_eq!(px4::HOLD.custom_mode(Profile::Px4), 50593792);
        assert_eq!(px4::LAND.custom_mode(Profile::Px4), 100925440);
        assert_eq!(px4::POSCTL.custom_mode(Profile::Px4), 196608);
        assert_eq!(ardupilot::GUIDED_NOGPS.custom_mode(Profile::Ardupilot), 20);
    }

    fn hb(autopilot: mavlink::dialects::common::MavAutopilot) -> MavMessage {
        use mavlink::dialects::common as m;
        MavMessage::HEARTBEAT(m::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: m::MavType::MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode: m::MavModeFlag::empty(),
            system_status: m::MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    #[test]
    fn filter_locks_onto_first_autopilot() {
        use mavlink::dialects::common::MavAutopilot as A;
        let mut f = VehicleFilter::new(None);
        // a GCS / companion heartbeat does not lock
        assert!(!f.accept(255, 190, &hb(A::MAV_AUTOPILOT_INVALID)));
        assert!(!f.accept(7, 1, &hb(A::MAV_AUTOPILOT_INVALID)));
        assert!(f.accept(1, 1, &hb(A::MAV_AUTOPILOT_PX4)));
        assert_eq!(f.target(), Some(1));
        // a second autopilot is ignored afterwards
        assert!(!f.accept(2, 1, &hb(A::MAV_AUTOPILOT_PX4)));
        assert!(f.accept(1, 1, &hb(A::MAV_AUTOPILOT_PX4)));
    }

    #[test]
    fn filter_honours_configured_sysid() {
        use mavlink::dialects::common::MavAutopilot as A;
        let mut f = VehicleFilter::new(Some(2));
        assert!(!f.accept(1, 1, &hb(A::MAV_AUTOPILOT_PX4)));
        assert!(f.accept(2, 1, &hb(A::MAV_AUTOPILOT_PX4)));
        assert_eq!(f.target(), Some(2));
    }
}
