//! Another client lowers the position stream in flight (issue 22: a GCS's or router's
//! stream-rate request): the bridge notices the drop, says so, asks for its rates again, and
//! the flight completes at the rate it measured before OFFBOARD. On adp-sim, whose stream
//! intervals are the vehicle's, as on one PX4 MAVLink instance or one ArduPilot channel.

use std::net::UdpSocket;
use std::time::Duration;

use crate::util::junk::encode;
use crate::util::rig::{Rig, bridge_config, flight_slot, fly_with, init_tracing, wall};
use adp_bridge::app::{EndAction, Outcome};
use mavlink::dialects::common::{self as mav, MavMessage};

const SPEED: f64 = 2.0;
const LIMIT: Duration = Duration::from_secs(60);

/// SET_MESSAGE_INTERVAL LOCAL_POSITION_NED at `hz`, as a GCS (255/190) sends it.
fn lower_positions(hz: f32) -> Vec<u8> {
    let msg = MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
        command: mav::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        param1: 32.0,
        param2: 1e6 / hz,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    encode(true, 255, 190, &msg)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rate_lowered_by_another_client_in_flight_is_noticed_and_asked_for_again() {
    init_tracing();
    let _slot = flight_slot().await;
    let sim = adp_bridge::app::demo::demo_sim("px4", "table1").expect("px4 sim");
    let mut rig = Rig::start(SPEED, 11, sim);
    let sim_addr = rig.sim.as_ref().expect("sim").local_addr();
    let cfg = bridge_config("paper", 12.0, EndAction::Hold, SPEED);
    let conn = rig.connect().await;
    // The GCS: from its own socket straight to the vehicle, well into the flight (the
    // warm-up, arming and the climb take ≈ 8 s of vehicle time).
    let gcs = async move {
        tokio::time::sleep(wall(12.0, SPEED)).await;
        let sock = UdpSocket::bind("127.0.0.1:0").expect("gcs socket");
        for _ in 0..3 {
            sock.send_to(&lower_positions(20.0), sim_addr)
                .expect("send");
            tokio::time::sleep(wall(0.1, SPEED)).await;
        }
    };
    let r = fly_with(cfg, conn, LIMIT, gcs).await;
    rig.stop_sim();
    let s = r.unwrap_or_else(|e| panic!("flight failed: {e:#}\n{}", rig.proxy.report()));
    s.print();
    let f = &s.telemetry.in_flight;
    println!("{}", s.telemetry.in_flight_line());
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(f.drops >= 1, "the drop to 20 Hz was not noticed: {f:?}");
    // The window that saw the drop also saw the rate before it and, asked again at once, the
    // rate back: its mean is all the watch reports (measured: 49.4 Hz).
    assert!(
        f.lowest_hz.is_some_and(|h| h < 0.7 * 100.0),
        "lowest rate {:?} (asked 100 Hz, lowered to 20 Hz)",
        f.lowest_hz
    );
    assert!(f.reasserts >= 1, "{f:?}");
    assert!(f.backs >= 1, "the rate never came back: {f:?}");
    assert_eq!(
        s.timeline.gaps.len(),
        0,
        "a telemetry gap: {:?}",
        s.timeline.gaps
    );
}
