//! The link budget (issue 22, `link::budget`) end to end on adp-sim: a link of 5760 bytes/s
//! each way (`link.bytes_per_s`, a 57600-baud radio) is flown at the rates the budget chose,
//! and what crossed the link (counted by the fault proxy, vehicle time) stays within the
//! budget; a link too slow for the slowest rate the controller accepts is refused before
//! anything is sent.

use std::time::Duration;

use crate::util::fault_proxy::{Dir, Fate};
use crate::util::rig::{Rig, bridge_config, flight_slot, fly_with, init_tracing};
use adp_bridge::app::EndAction;

const SPEED: f64 = 2.0;
const LIMIT: Duration = Duration::from_secs(60);
const MSG_SET_ATTITUDE_TARGET: u32 = 82;
const MSG_LOCAL_POSITION_NED: u32 = 32;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_57600_baud_budget_flies_at_the_rates_that_fit_and_stays_within_them() {
    init_tracing();
    let _slot = flight_slot().await;
    let sim = adp_bridge::app::demo::demo_sim("px4", "table1").expect("px4 sim");
    let mut rig = Rig::start(SPEED, 7, sim);
    let mut cfg = bridge_config("paper", 8.0, EndAction::Hold, SPEED);
    cfg.link.bytes_per_s = Some(5760.0);
    let conn = rig.connect().await;
    let r = fly_with(cfg, conn, LIMIT, async {}).await;
    rig.stop_sim();
    let s = r.unwrap_or_else(|e| panic!("flight failed: {e:#}\n{}", rig.proxy.report()));
    s.print();
    let b = &s.budget;
    let line = b.line();
    println!("{line}");
    // 100 Hz asked; 4.6 kB/s usable: 40 Hz, and ODOMETRY gets nothing of what is left.
    assert_eq!(
        (b.rate_hz, b.setpoint_hz, b.lowered_from),
        (40.0, 40.0, Some(100.0))
    );
    assert_eq!(b.odometry_hz, 0.0, "{line}");
    assert!(
        line.contains("at 40 Hz (asked 100 Hz: lowered to fit)"),
        "{line}"
    );
    let (p, _, _) = s
        .telemetry
        .measured
        .expect("rates measured before OFFBOARD");
    assert!((p - 40.0).abs() < 4.0, "positions at {p:.1} Hz");

    // What crossed the link in flight, second by second (vehicle time): from 4 s after the
    // first setpoint (the warm-up's mode and arming commands are behind) to 1 s before the
    // last.
    let events = rig.proxy.events();
    let t0 = events.first().expect("traffic").at;
    let vt = |e: &crate::util::fault_proxy::Event| (e.at - t0).as_secs_f64() * SPEED;
    let sp_times: Vec<f64> = events
        .iter()
        .filter(|e| e.dir == Dir::ToSim && e.msg_ids.contains(&MSG_SET_ATTITUDE_TARGET))
        .map(vt)
        .collect();
    let (first, last) = (sp_times[0], sp_times[sp_times.len() - 1]);
    let (mut worst_up, mut setpoints, mut positions, mut n) = (0.0f64, 0.0, 0.0, 0.0);
    let mut w = first + 4.0;
    while w + 1.0 < last - 1.0 {
        let inside = |e: &&crate::util::fault_proxy::Event| {
            e.fate == Fate::Forwarded && (w..w + 1.0).contains(&vt(e))
        };
        let up: f64 = events
            .iter()
            .filter(inside)
            .filter(|e| e.dir == Dir::ToSim)
            .map(|e| e.bytes.as_ref().map_or(0, Vec::len) as f64)
            .sum();
        worst_up = worst_up.max(up);
        let count = |dir: Dir, id: u32| {
            events
                .iter()
                .filter(inside)
                .filter(|e| e.dir == dir)
                .map(|e| e.msg_ids.iter().filter(|m| **m == id).count() as f64)
                .sum::<f64>()
        };
        setpoints += count(Dir::ToSim, MSG_SET_ATTITUDE_TARGET);
        positions += count(Dir::ToBridge, MSG_LOCAL_POSITION_NED);
        n += 1.0;
        w += 1.0;
    }
    assert!(n >= 5.0, "only {n} windows");
    let (sp_hz, pos_hz) = (setpoints / n, positions / n);
    println!(
        "link: up at most {worst_up:.0} B/s (budget {:.0}), setpoints {sp_hz:.1} Hz, \
         positions {pos_hz:.1} Hz over {n} s",
        b.up_bps
    );
    assert!(
        worst_up <= b.up_bps,
        "up {worst_up:.0} B/s > {:.0}",
        b.up_bps
    );
    assert!((pos_hz - 40.0).abs() < 4.0, "positions {pos_hz:.1} Hz");
    assert!(sp_hz <= 44.0, "setpoints {sp_hz:.1} Hz");
    assert!(s.metrics.rms() < 0.3, "RMS {:.3} m", s.metrics.rms());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_link_too_slow_for_the_controller_is_refused_before_anything_is_sent() {
    init_tracing();
    let _slot = flight_slot().await;
    let sim = adp_bridge::app::demo::demo_sim("px4", "table1").expect("px4 sim");
    let mut rig = Rig::start(SPEED, 8, sim);
    let mut cfg = bridge_config("paper", 8.0, EndAction::Hold, SPEED);
    cfg.link.bytes_per_s = Some(1500.0);
    let conn = rig.connect().await;
    let r = fly_with(cfg, conn, LIMIT, async {}).await;
    rig.stop_sim();
    let e = format!("{:#}", r.expect_err("a 1.5 kB/s link cannot carry 10 Hz"));
    println!("{e}");
    assert!(
        e.contains("link budget: link.bytes_per_s = 1500")
            && e.contains("at 10 Hz")
            && e.contains("at most")
            && e.contains("Not flying"),
        "{e}"
    );
    let sent = rig.proxy.counters(Dir::ToSim)[0];
    assert_eq!(sent, 0, "the bridge sent {sent} datagrams");
}
