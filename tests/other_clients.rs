//! Other clients on the vehicle's link (issue 22: behind a router, beside a GCS), on adp-sim:
//! - another client lowers the position stream in flight (a GCS's or router's stream-rate
//!   request): the bridge notices the drop, says so, asks for its rates again, and the flight
//!   completes at the rate it measured before OFFBOARD (adp-sim's stream intervals are the
//!   vehicle's, as on one PX4 MAVLink instance or one ArduPilot channel);
//! - the autopilot's answers to another client (COMMAND_ACKs addressed to a GCS, which a
//!   router forwards to every endpoint) never answer the bridge's own commands.

use std::net::UdpSocket;
use std::time::Duration;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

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

/// The autopilot (1/1) refusing `cmd` to a GCS (255/190).
fn denied_to_the_gcs(cmd: mav::MavCmd) -> Vec<u8> {
    let msg = MavMessage::COMMAND_ACK(mav::COMMAND_ACK_DATA {
        command: cmd,
        result: mav::MavResult::MAV_RESULT_DENIED,
        progress: 0,
        result_param2: 0,
        target_system: 255,
        target_component: 190,
    });
    encode(true, 1, 1, &msg)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_autopilots_answers_to_a_gcs_never_answer_the_bridge() {
    init_tracing();
    let _slot = flight_slot().await;
    let sim = adp_bridge::app::demo::demo_sim("px4", "table1").expect("px4 sim");
    let mut rig = Rig::start(SPEED, 12, sim);
    let cfg = bridge_config("paper", 4.0, EndAction::Hold, SPEED);
    let conn = rig.connect().await;
    // From the start, every 20 ms of wall: "DENIED" for arming, for the mode and for the
    // stream rates, addressed to the GCS. Taken for the bridge's, they would refuse its arming.
    let frames = [
        denied_to_the_gcs(mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        denied_to_the_gcs(mav::MavCmd::MAV_CMD_DO_SET_MODE),
        denied_to_the_gcs(mav::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL),
    ];
    let injector = rig.proxy.injector();
    let stop = Arc::new(AtomicBool::new(false));
    let (stop2, sent) = (stop.clone(), Arc::new(std::sync::atomic::AtomicU64::new(0)));
    let sent2 = sent.clone();
    let flood = std::thread::spawn(move || {
        let mut k = 0;
        while !stop2.load(Ordering::Relaxed) {
            if injector.inject(&frames[k % frames.len()]) {
                sent2.fetch_add(1, Ordering::Relaxed);
            }
            k += 1;
            std::thread::sleep(Duration::from_millis(20));
        }
    });
    let r = fly_with(cfg, conn, LIMIT, async {}).await;
    stop.store(true, Ordering::Relaxed);
    flood.join().expect("flood thread");
    rig.stop_sim();
    let s = r.unwrap_or_else(|e| panic!("flight failed: {e:#}\n{}", rig.proxy.report()));
    s.print();
    let sent = sent.load(Ordering::Relaxed);
    assert_eq!(s.outcome, Outcome::Completed);
    assert_eq!(s.answers.denied, 0, "{:?}", s.answers);
    // Counted from when the bridge locked onto the autopilot (before that nothing is its).
    assert!(
        s.link.rx_for_others >= sent * 8 / 10 && s.link.rx_for_others <= sent,
        "{} of {sent} answers to the GCS counted as another client's",
        s.link.rx_for_others
    );
}
