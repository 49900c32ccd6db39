//! The MAVLink mission protocol as PX4 speaks it (<https://mavlink.io/en/services/mission.html>,
//! checked against the PX4 v1.17 SITL in `../shared/px4-sih`): upload (MISSION_COUNT →
//! MISSION_REQUEST_INT … → MISSION_ACK), download (MISSION_REQUEST_LIST → MISSION_COUNT,
//! MISSION_REQUEST_INT → MISSION_ITEM_INT, the client's MISSION_ACK), MISSION_CLEAR_ALL, for the
//! three plan types (mission, geofence, rally points), and the geofence geometry.
//!
//! What PX4 does and this follows: a zero-count upload clears the plan and is ACKed at once;
//! items are requested one by one and a request is repeated (250 ms, 5 times) when the item
//! does not come; an item with an unsupported command or frame aborts the upload with the
//! matching MISSION_ACK error; a new plan replaces the old one only when the upload
//! completes; MISSION_REQUEST(_INT) is answered only inside a download (after
//! MISSION_REQUEST_LIST); MISSION_ITEM (float) requests get MISSION_ITEM answers.

use super::{Outgoing, Vehicle, text};
use crate::config::Home;
use crate::geo::east_north_of;
use mavlink::MavHeader;
use mavlink::dialects::common::*;

/// How long PX4 waits for an item before asking again, s.
const RETRY_S: f64 = 0.25;
/// How often it asks before giving up.
const RETRIES: u8 = 5;
/// A download (nobody asking for the next item) ends after this long, s.
const DOWNLOAD_TIMEOUT_S: f64 = 5.0;
/// The most items per plan (PX4's dataman holds 500 missions items by default).
pub(super) const MAX_ITEMS: u16 = 500;

/// One stored plan item, as MISSION_ITEM_INT carries it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Item {
    pub frame: MavFrame,
    pub command: MavCmd,
    pub autocontinue: u8,
    pub params: [f32; 4],
    /// Latitude × 1e7 in a global frame, else param5 as an integer.
    pub x: i32,
    /// Longitude × 1e7 in a global frame, else param6 as an integer.
    pub y: i32,
    pub z: f32,
}

/// A global frame (x/y are latitude/longitude).
fn is_global(frame: MavFrame) -> bool {
    use MavFrame::*;
    matches!(
        frame,
        MAV_FRAME_GLOBAL
            | MAV_FRAME_GLOBAL_INT
            | MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    )
}

/// Altitude relative to home (frames ending in RELATIVE_ALT) rather than AMSL.
fn is_relative(frame: MavFrame) -> bool {
    matches!(
        frame,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    )
}

impl Item {
    fn from_int(m: &MISSION_ITEM_INT_DATA) -> Self {
        Item {
            frame: m.frame,
            command: m.command,
            autocontinue: m.autocontinue,
            params: [m.param1, m.param2, m.param3, m.param4],
            x: m.x,
            y: m.y,
            z: m.z,
        }
    }

    fn from_float(m: &MISSION_ITEM_DATA) -> Self {
        let scale = if is_global(m.frame) { 1e7 } else { 1.0 };
        let int = |v: f32| (f64::from(v) * scale).round() as i32;
        Item {
            frame: m.frame,
            command: m.command,
            autocontinue: m.autocontinue,
            params: [m.param1, m.param2, m.param3, m.param4],
            x: int(m.x),
            y: int(m.y),
            z: m.z,
        }
    }

    fn to_int(self, seq: u16, current: bool, h: &MavHeader, t: MavMissionType) -> MavMessage {
        MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
            param1: self.params[0],
            param2: self.params[1],
            param3: self.params[2],
            param4: self.params[3],
            x: self.x,
            y: self.y,
            z: self.z,
            seq,
            command: self.command,
            target_system: h.system_id as u8,
            target_component: h.component_id,
            frame: self.frame,
            current: u8::from(current),
            autocontinue: self.autocontinue,
            mission_type: t,
        })
    }

    // Deliberately the same fields as `to_int`'s: MISSION_ITEM and MISSION_ITEM_INT are two
    // message structs (only x, y and their scaling differ), so one literal cannot build both.
    fn to_float(self, seq: u16, current: bool, h: &MavHeader, t: MavMissionType) -> MavMessage {
        let scale = if is_global(self.frame) { 1e-7 } else { 1.0 };
        MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
            param1: self.params[0],
            param2: self.params[1],
            param3: self.params[2],
            param4: self.params[3],
            x: (f64::from(self.x) * scale) as f32,
            y: (f64::from(self.y) * scale) as f32,
            z: self.z,
            seq,
            command: self.command,
            target_system: h.system_id as u8,
            target_component: h.component_id,
            frame: self.frame,
            current: u8::from(current),
            autocontinue: self.autocontinue,
            mission_type: t,
        })
    }

    /// Whether the item carries a position (x/y/z) at all.
    pub fn has_position(&self) -> bool {
        is_global(self.frame)
    }

    /// The item's position in the sim's local ENU frame around the origin `origin` (relative
    /// altitudes are above the home position, `home_z` m up); `None` for components left
    /// unset (latitude/longitude 0, altitude NaN), which keep the vehicle's own.
    pub fn local(&self, origin: &Home, home_z: f64) -> [Option<f64>; 3] {
        let home = origin;
        if !self.has_position() {
            return [None; 3];
        }
        let (e, n) = if self.x == 0 && self.y == 0 {
            (None, None)
        } else {
            let (e, n) = east_north_of(home, f64::from(self.x) * 1e-7, f64::from(self.y) * 1e-7);
            (Some(e), Some(n))
        };
        let z = f64::from(self.z);
        let up = z.is_finite().then(|| {
            if is_relative(self.frame) {
                z + home_z
            } else {
                z - home.alt_m
            }
        });
        [e, n, up]
    }

    /// The item's x/y as east/north (m) of `origin`, taken literally (latitude/longitude 0 is
    /// the point 0°/0°, not "unset": fence and rally points always carry a position).
    pub fn east_north(&self, origin: &Home) -> (f64, f64) {
        east_north_of(origin, f64::from(self.x) * 1e-7, f64::from(self.y) * 1e-7)
    }

    /// Why PX4 would refuse this item in a plan of type `t`, if it would.
    fn check(&self, t: MavMissionType) -> Result<(), MavMissionResult> {
        use MavCmd::*;
        use MavMissionResult::*;
        let cmd = self.command as u32;
        match t {
            MavMissionType::MAV_MISSION_TYPE_FENCE => {
                if !(5000..=5004).contains(&cmd) {
                    return Err(MAV_MISSION_UNSUPPORTED);
                }
                if !self.has_position() {
                    return Err(MAV_MISSION_UNSUPPORTED_FRAME);
                }
                let vertices = matches!(
                    self.command,
                    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                        | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
                );
                if vertices && self.params[0] < 3.0 {
                    return Err(MAV_MISSION_INVALID_PARAM1);
                }
                // A circle's radius is stored as given, as PX4 does (mavlink_mission.cpp
                // checks only a polygon's vertex count): MAVSDK-Python's published
                // `geofence.py` uploads a radius-0 inclusion circle beside its polygon.
                Ok(())
            }
            MavMissionType::MAV_MISSION_TYPE_RALLY => {
                if self.command != MAV_CMD_NAV_RALLY_POINT {
                    return Err(MAV_MISSION_UNSUPPORTED);
                }
                if !self.has_position() {
                    return Err(MAV_MISSION_UNSUPPORTED_FRAME);
                }
                Ok(())
            }
            _ => {
                // NAV commands (ids below 95) must be ones the navigator flies; DO_ and
                // CONDITION_ commands and the camera/gimbal ones are accepted and passed over.
                let flown = matches!(
                    self.command,
                    MAV_CMD_NAV_WAYPOINT
                        | MAV_CMD_NAV_LOITER_UNLIM
                        | MAV_CMD_NAV_LOITER_TIME
                        | MAV_CMD_NAV_RETURN_TO_LAUNCH
                        | MAV_CMD_NAV_LAND
                        | MAV_CMD_NAV_TAKEOFF
                        | MAV_CMD_NAV_DELAY
                );
                if cmd < 95 && !flown {
                    return Err(MAV_MISSION_UNSUPPORTED);
                }
                let positional = matches!(
                    self.command,
                    MAV_CMD_NAV_WAYPOINT
                        | MAV_CMD_NAV_LOITER_UNLIM
                        | MAV_CMD_NAV_LOITER_TIME
                        | MAV_CMD_NAV_LAND
                        | MAV_CMD_NAV_TAKEOFF
                );
                let frame_ok = is_global(self.frame)
                    || (!positional && self.frame == MavFrame::MAV_FRAME_MISSION);
                if !frame_ok {
                    return Err(MAV_MISSION_UNSUPPORTED_FRAME);
                }
                Ok(())
            }
        }
    }
}

/// An ongoing transfer (PX4 runs one at a time).
#[derive(Clone, Debug, Default)]
enum Transfer {
    #[default]
    Idle,
    /// Receiving a plan from `partner`.
    Upload {
        partner: MavHeader,
        kind: MavMissionType,
        count: u16,
        items: Vec<Item>,
        asked_at: f64,
        retries: u8,
    },
    /// Sending a plan to `partner` (it asks for the items).
    Download {
        partner: MavHeader,
        kind: MavMissionType,
        last_at: f64,
    },
}

/// One region of a geofence, in local ENU metres (x east, y north).
#[derive(Clone, Debug, PartialEq)]
enum Region {
    Polygon {
        inclusion: bool,
        vertices: Vec<(f64, f64)>,
    },
    Circle {
        inclusion: bool,
        centre: (f64, f64),
        radius: f64,
    },
}

impl Region {
    fn inclusion(&self) -> bool {
        match self {
            Region::Polygon { inclusion, .. } | Region::Circle { inclusion, .. } => *inclusion,
        }
    }

    fn contains(&self, x: f64, y: f64) -> bool {
        match self {
            Region::Circle { centre, radius, .. } => (x - centre.0).hypot(y - centre.1) <= *radius,
            Region::Polygon { vertices, .. } => {
                // Even-odd ray casting.
                let mut inside = false;
                let n = vertices.len();
                for i in 0..n {
                    let (xi, yi) = vertices[i];
                    let (xj, yj) = vertices[(i + n - 1) % n];
                    if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
                        inside = !inside;
                    }
                }
                inside
            }
        }
    }
}

/// The stored geofence: inclusion and exclusion polygons and circles.
#[derive(Clone, Debug, Default, PartialEq)]
pub(super) struct Fence {
    regions: Vec<Region>,
}

impl Fence {
    /// Builds the fence from uploaded fence items (consecutive polygon vertices with the same
    /// vertex count form one polygon); `None` if the vertex groups don't add up.
    fn from_items(items: &[Item], home: &Home) -> Option<Fence> {
        use MavCmd::*;
        let mut regions = Vec::new();
        let mut i = 0;
        while i < items.len() {
            let it = &items[i];
            let (x, y) = it.east_north(home);
            match it.command {
                MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION => {
                    let n = it.params[0] as usize;
                    let group = items.get(i..i + n)?;
                    if group
                        .iter()
                        .any(|g| g.command != it.command || g.params[0] as usize != n)
                    {
                        return None;
                    }
                    let vertices = group.iter().map(|g| g.east_north(home)).collect();
                    regions.push(Region::Polygon {
                        inclusion: it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                        vertices,
                    });
                    i += n;
                }
                MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION | MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION => {
                    regions.push(Region::Circle {
                        inclusion: it.command == MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                        centre: (x, y),
                        radius: f64::from(it.params[0]),
                    });
                    i += 1;
                }
                // The return point (5000) has no region.
                _ => i += 1,
            }
        }
        Some(Fence { regions })
    }

    /// True when (x, y) (ENU, m) is allowed: inside at least one inclusion region (if there
    /// are any) and outside every exclusion region.
    pub fn allows(&self, x: f64, y: f64) -> bool {
        let mut any_inclusion = false;
        let mut included = false;
        for r in &self.regions {
            if r.inclusion() {
                any_inclusion = true;
                included |= r.contains(x, y);
            } else if r.contains(x, y) {
                return false;
            }
        }
        included || !any_inclusion
    }

    /// No regions stored.
    pub fn is_empty(&self) -> bool {
        self.regions.is_empty()
    }
}

/// The three stored plans and the transfer in progress.
#[derive(Clone, Debug, Default)]
pub(super) struct Plans {
    pub mission: Vec<Item>,
    pub fence_items: Vec<Item>,
    pub rally: Vec<Item>,
    pub fence: Fence,
    transfer: Transfer,
}

impl Plans {
    fn items(&self, kind: MavMissionType) -> Option<&[Item]> {
        match kind {
            MavMissionType::MAV_MISSION_TYPE_MISSION => Some(&self.mission),
            MavMissionType::MAV_MISSION_TYPE_FENCE => Some(&self.fence_items),
            MavMissionType::MAV_MISSION_TYPE_RALLY => Some(&self.rally),
            MavMissionType::MAV_MISSION_TYPE_ALL => None,
        }
    }
}

/// Whether `h` comes from the transfer's `partner` (same system and component; the sequence
/// number does not matter).
fn same_component(partner: &MavHeader, h: &MavHeader) -> bool {
    (partner.system_id, partner.component_id) == (h.system_id, h.component_id)
}

/// A MISSION_ACK to `to`.
fn mission_ack(to: &MavHeader, kind: MavMissionType, result: MavMissionResult) -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: to.system_id as u8,
        target_component: to.component_id,
        mavtype: result,
        mission_type: kind,
        opaque_id: 0,
    })
}

fn request(to: &MavHeader, seq: u16, kind: MavMissionType) -> MavMessage {
    MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
        seq,
        target_system: to.system_id as u8,
        target_component: to.component_id,
        mission_type: kind,
    })
}

impl Vehicle {
    /// MISSION_COUNT: starts an upload (or clears the plan when the count is 0).
    pub(super) fn mission_count(
        &mut self,
        h: &MavHeader,
        m: &MISSION_COUNT_DATA,
        out: &mut Vec<Outgoing>,
    ) {
        let kind = m.mission_type;
        if kind == MavMissionType::MAV_MISSION_TYPE_ALL {
            out.push(Outgoing::reply(mission_ack(
                h,
                kind,
                MavMissionResult::MAV_MISSION_INVALID,
            )));
            return;
        }
        if m.count > MAX_ITEMS {
            out.push(Outgoing::reply(mission_ack(
                h,
                kind,
                MavMissionResult::MAV_MISSION_NO_SPACE,
            )));
            return;
        }
        if m.count == 0 {
            self.commit_plan(kind, Vec::new(), out);
            out.push(Outgoing::reply(mission_ack(
                h,
                kind,
                MavMissionResult::MAV_MISSION_ACCEPTED,
            )));
            return;
        }
        self.plans.transfer = Transfer::Upload {
            partner: *h,
            kind,
            count: m.count,
            items: Vec::with_capacity(usize::from(m.count)),
            asked_at: self.time(),
            retries: 0,
        };
        out.push(Outgoing::reply(request(h, 0, kind)));
    }

    /// MISSION_ITEM_INT or MISSION_ITEM during an upload.
    pub(super) fn mission_item(
        &mut self,
        h: &MavHeader,
        seq: u16,
        kind: MavMissionType,
        item: Option<Item>,
        out: &mut Vec<Outgoing>,
    ) {
        let now = self.time();
        let Transfer::Upload {
            partner,
            kind: up_kind,
            count,
            items,
            asked_at,
            retries,
        } = &mut self.plans.transfer
        else {
            // PX4 ignores items outside an upload.
            return;
        };
        if !same_component(partner, h) || kind != *up_kind {
            return;
        }
        let expected = items.len() as u16;
        if seq != expected {
            // A repeat or an item from the future: ask again for the one we need.
            out.push(Outgoing::reply(request(partner, expected, *up_kind)));
            return;
        }
        let failure = match item {
            None => Some(MavMissionResult::MAV_MISSION_UNSUPPORTED),
            Some(it) => it.check(kind).err(),
        };
        if let Some(result) = failure {
            let (p, k) = (*partner, *up_kind);
            self.plans.transfer = Transfer::Idle;
            out.push(Outgoing::reply(mission_ack(&p, k, result)));
            out.push(text(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Mission upload rejected: item {seq}: {result:?}"),
            ));
            return;
        }
        items.extend(item);
        if items.len() < usize::from(*count) {
            *asked_at = now;
            *retries = 0;
            let next = items.len() as u16;
            out.push(Outgoing::reply(request(partner, next, *up_kind)));
            return;
        }
        let (p, k, items) = (*partner, *up_kind, std::mem::take(items));
        self.plans.transfer = Transfer::Idle;
        let result = self.commit_plan(k, items, out);
        out.push(Outgoing::reply(mission_ack(&p, k, result)));
    }

    /// Replaces a plan with a completed upload; the fence must be well formed.
    fn commit_plan(
        &mut self,
        kind: MavMissionType,
        items: Vec<Item>,
        out: &mut Vec<Outgoing>,
    ) -> MavMissionResult {
        match kind {
            MavMissionType::MAV_MISSION_TYPE_FENCE => {
                let Some(fence) = Fence::from_items(&items, &self.cfg.home) else {
                    return MavMissionResult::MAV_MISSION_INVALID;
                };
                self.plans.fence = fence;
                self.plans.fence_items = items;
                self.nav.breached = false;
            }
            MavMissionType::MAV_MISSION_TYPE_RALLY => self.plans.rally = items,
            _ => {
                self.plans.mission = items;
                self.mission_replaced(out);
            }
        }
        self.check_mission(out);
        MavMissionResult::MAV_MISSION_ACCEPTED
    }

    /// Repeats an unanswered MISSION_REQUEST_INT; gives up after [`RETRIES`]. Ends idle
    /// downloads. Called from the flight stack.
    pub(super) fn mission_transfer_timeouts(&mut self, out: &mut Vec<Outgoing>) {
        let now = self.time();
        match &mut self.plans.transfer {
            Transfer::Upload {
                partner,
                kind,
                items,
                asked_at,
                retries,
                ..
            } if now - *asked_at >= RETRY_S => {
                if *retries >= RETRIES {
                    let (p, k) = (*partner, *kind);
                    self.plans.transfer = Transfer::Idle;
                    out.push(Outgoing::all(mission_ack(
                        &p,
                        k,
                        MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
                    )));
                    out.push(text(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Mission upload timed out",
                    ));
                } else {
                    *retries += 1;
                    *asked_at = now;
                    out.push(Outgoing::all(request(partner, items.len() as u16, *kind)));
                }
            }
            Transfer::Download { last_at, .. } if now - *last_at >= DOWNLOAD_TIMEOUT_S => {
                self.plans.transfer = Transfer::Idle;
            }
            _ => {}
        }
    }

    /// MISSION_REQUEST_LIST: starts a download with MISSION_COUNT.
    pub(super) fn mission_request_list(
        &mut self,
        h: &MavHeader,
        kind: MavMissionType,
        out: &mut Vec<Outgoing>,
    ) {
        let Some(items) = self.plans.items(kind) else {
            out.push(Outgoing::reply(mission_ack(
                h,
                kind,
                MavMissionResult::MAV_MISSION_INVALID,
            )));
            return;
        };
        let count = items.len() as u16;
        out.push(Outgoing::reply(MavMessage::MISSION_COUNT(
            MISSION_COUNT_DATA {
                count,
                target_system: h.system_id as u8,
                target_component: h.component_id,
                mission_type: kind,
                opaque_id: 0,
            },
        )));
        if count > 0 {
            self.plans.transfer = Transfer::Download {
                partner: *h,
                kind,
                last_at: self.time(),
            };
        }
    }

    /// MISSION_REQUEST_INT (`int`) or MISSION_REQUEST inside a download.
    pub(super) fn mission_request(
        &mut self,
        h: &MavHeader,
        seq: u16,
        kind: MavMissionType,
        int: bool,
        out: &mut Vec<Outgoing>,
    ) {
        let now = self.time();
        let Transfer::Download {
            partner,
            kind: down_kind,
            last_at,
        } = &mut self.plans.transfer
        else {
            return;
        };
        if !same_component(partner, h) || kind != *down_kind {
            return;
        }
        *last_at = now;
        let items = self.plans.items(kind).unwrap_or_default();
        let Some(item) = items.get(usize::from(seq)).copied() else {
            out.push(Outgoing::reply(mission_ack(
                h,
                kind,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
            )));
            return;
        };
        let current = match kind {
            MavMissionType::MAV_MISSION_TYPE_MISSION => seq == self.nav.current,
            _ => seq == 0,
        };
        let msg = if int {
            item.to_int(seq, current, h, kind)
        } else {
            item.to_float(seq, current, h, kind)
        };
        out.push(Outgoing::reply(msg));
    }

    /// MISSION_ACK from the client: the end of a download.
    pub(super) fn mission_ack_from_client(&mut self, h: &MavHeader) {
        if let Transfer::Download { partner, .. } = &self.plans.transfer
            && same_component(partner, h)
        {
            self.plans.transfer = Transfer::Idle;
        }
    }

    /// MISSION_CLEAR_ALL: empties one plan or (type ALL) all three.
    pub(super) fn mission_clear(
        &mut self,
        h: &MavHeader,
        kind: MavMissionType,
        out: &mut Vec<Outgoing>,
    ) {
        let kinds: &[MavMissionType] = match kind {
            MavMissionType::MAV_MISSION_TYPE_ALL => &[
                MavMissionType::MAV_MISSION_TYPE_MISSION,
                MavMissionType::MAV_MISSION_TYPE_FENCE,
                MavMissionType::MAV_MISSION_TYPE_RALLY,
            ],
            k => std::slice::from_ref(match k {
                MavMissionType::MAV_MISSION_TYPE_FENCE => &MavMissionType::MAV_MISSION_TYPE_FENCE,
                MavMissionType::MAV_MISSION_TYPE_RALLY => &MavMissionType::MAV_MISSION_TYPE_RALLY,
                _ => &MavMissionType::MAV_MISSION_TYPE_MISSION,
            }),
        };
        for k in kinds {
            self.commit_plan(*k, Vec::new(), out);
        }
        out.push(Outgoing::reply(mission_ack(
            h,
            kind,
            MavMissionResult::MAV_MISSION_ACCEPTED,
        )));
    }

    /// Dispatches the mission-protocol messages; false if `msg` is not one.
    pub(super) fn handle_mission_message(
        &mut self,
        h: &MavHeader,
        msg: &MavMessage,
        out: &mut Vec<Outgoing>,
    ) -> bool {
        match msg {
            MavMessage::MISSION_COUNT(m) => self.mission_count(h, m, out),
            MavMessage::MISSION_ITEM_INT(m) => {
                self.mission_item(h, m.seq, m.mission_type, Some(Item::from_int(m)), out)
            }
            MavMessage::MISSION_ITEM(m) => {
                self.mission_item(h, m.seq, m.mission_type, Some(Item::from_float(m)), out)
            }
            MavMessage::MISSION_REQUEST_LIST(m) => {
                self.mission_request_list(h, m.mission_type, out)
            }
            MavMessage::MISSION_REQUEST_INT(m) => {
                self.mission_request(h, m.seq, m.mission_type, true, out)
            }
            MavMessage::MISSION_REQUEST(m) => {
                self.mission_request(h, m.seq, m.mission_type, false, out)
            }
            MavMessage::MISSION_ACK(_) => self.mission_ack_from_client(h),
            MavMessage::MISSION_CLEAR_ALL(m) => self.mission_clear(h, m.mission_type, out),
            MavMessage::MISSION_SET_CURRENT(m) => {
                let _ = self.set_mission_current(m.seq, out);
            }
            _ => return false,
        }
        true
    }

    /// A mission item whose command or frame the dialect lacks (see
    /// [`crate::codec::Frame::UnknownMissionItem`]).
    pub(super) fn unknown_mission_item(
        &mut self,
        h: &MavHeader,
        seq: u16,
        kind: u8,
        out: &mut Vec<Outgoing>,
    ) {
        let kind = match kind {
            1 => MavMissionType::MAV_MISSION_TYPE_FENCE,
            2 => MavMissionType::MAV_MISSION_TYPE_RALLY,
            _ => MavMissionType::MAV_MISSION_TYPE_MISSION,
        };
        self.mission_item(h, seq, kind, None, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn item(command: MavCmd, p1: f32, north: f64, east: f64) -> Item {
        let home = Home::default();
        let (lat, lon) = crate::geo::lat_lon_of(&home, &nalgebra::Vector3::new(east, north, 0.0));
        Item {
            frame: MavFrame::MAV_FRAME_GLOBAL_INT,
            command,
            autocontinue: 0,
            params: [p1, 0.0, 0.0, 0.0],
            x: (lat * 1e7).round() as i32,
            y: (lon * 1e7).round() as i32,
            z: 0.0,
        }
    }

    #[test]
    fn fence_polygons_and_circles_include_and_exclude() {
        use MavCmd::*;
        let v = MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
        let items = [
            item(v, 4.0, -10.0, -10.0),
            item(v, 4.0, 10.0, -10.0),
            item(v, 4.0, 10.0, 10.0),
            item(v, 4.0, -10.0, 10.0),
            item(MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 3.0, 5.0, 5.0),
        ];
        let f = Fence::from_items(&items, &Home::default()).unwrap();
        assert!(f.allows(0.0, 0.0));
        assert!(!f.allows(0.0, 12.0), "outside the square");
        assert!(
            !f.allows(5.0, 6.0),
            "inside the excluded circle (x east 5, y north 6)"
        );
        assert!(f.allows(-9.0, 9.0));
        // A polygon whose vertex count doesn't match its group is refused.
        assert!(Fence::from_items(&items[..3], &Home::default()).is_none());
        assert!(Fence::default().allows(1e6, 1e6));
    }

    #[test]
    fn unsupported_items_are_named_as_px4_does() {
        let wp = item(MavCmd::MAV_CMD_NAV_WAYPOINT, 0.0, 1.0, 1.0);
        assert_eq!(wp.check(MavMissionType::MAV_MISSION_TYPE_MISSION), Ok(()));
        let local = Item {
            frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..wp
        };
        assert_eq!(
            local.check(MavMissionType::MAV_MISSION_TYPE_MISSION),
            Err(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME)
        );
        let spline = Item {
            command: MavCmd::MAV_CMD_NAV_SPLINE_WAYPOINT,
            ..wp
        };
        assert_eq!(
            spline.check(MavMissionType::MAV_MISSION_TYPE_MISSION),
            Err(MavMissionResult::MAV_MISSION_UNSUPPORTED)
        );
        assert_eq!(
            wp.check(MavMissionType::MAV_MISSION_TYPE_FENCE),
            Err(MavMissionResult::MAV_MISSION_UNSUPPORTED)
        );
        let speed = Item {
            frame: MavFrame::MAV_FRAME_MISSION,
            command: MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            ..wp
        };
        assert_eq!(
            speed.check(MavMissionType::MAV_MISSION_TYPE_MISSION),
            Ok(())
        );
    }
}
