//! Control loop: one step per fresh LOCAL_POSITION_NED (default) or at a fixed rate on the
//! latest non-stale state. NED → ENU in, composite controller, allocation (tilt and thrust
//! limits), ENU/FLU → NED/FRD out, SET_ATTITUDE_TARGET, flight-log row. Safety trips (geofence,
//! non-finite, vehicle reboot) stop the stream at once and tell the supervisor.

use std::f64::consts::FRAC_PI_2;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use nalgebra::UnitQuaternion;

use super::config::{Config, StepTrigger};
use super::critic_file::AtEnd;
use super::mission::Leg;
use super::state::{ControlMode, Event, GuardEvent, PosSample, ResetEntry, SafetyTrip, Shared};
use super::summary::Metrics;
use crate::control::flight::{FlightLaw, FlightLawConfig};
use crate::control::guard::{self, Decision, Guard, GuardAction, GuardSample};
use crate::control::{FlightStep, MeasuredState, RefSample, StepStatus};
use crate::link::frames;
use crate::link::messages::{self, Attitude, Landed};
use crate::offline::flightlog::{LogSender, MAX_WEIGHTS, Phase, Row};

struct FlyCtx {
    /// The plan or leg engaged (its `Arc`'s address): a new one re-engages the controller.
    key: usize,
    leg: Arc<Leg>,
    /// The leg's clock origin (vehicle ms); `None` while a resumed leg waits for OFFBOARD.
    t0_ms: Option<u32>,
    done_sent: bool,
}

struct Loop {
    shared: Arc<Shared>,
    log: Option<LogSender>,
    law: FlightLaw,
    last_ms: Option<u32>,
    fly: Option<FlyCtx>,
    m: Metrics,
    dt_min: f64,
    dt_max: f64,
    /// Mission clock origin (vehicle ms), for rows of every phase.
    observe_t0: Option<u32>,
    last_seq: u64,
    /// The vehicle boot the last sample belonged to.
    boot: Option<u32>,
    /// Estimator resets already put in the metrics (`PosSample::reset.count`).
    resets_seen: u32,
    /// The in-flight stability guard (`control::guard`), fed every flying step.
    guard: Guard,
    /// The guard's first rung was taken: the safer law flies.
    degraded: bool,
    /// Predict over the link's round trip: `control.compensate_delay`, until the safer law
    /// (which does not) flies.
    predict: bool,
}

/// The flight law's configuration from the daemon's: the controller, what the observer is
/// told, the inner-loop model (`vehicle.thrust_tau_s`, `vehicle.attitude_lag_s`), the lead and
/// the telemetry period.
pub fn flight_law_config(cfg: &Config) -> FlightLawConfig {
    FlightLawConfig {
        controller: cfg.controller.clone(),
        observer_input: cfg.control.observer_input,
        thrust_tau_s: cfg.vehicle.thrust_tau_s,
        attitude_lag_s: cfg.vehicle.attitude_lag_s,
        identify_lag: cfg.control.identify_lag,
        lead_s: cfg.lead_s(),
        telemetry_period_s: 1.0 / cfg.link.telemetry_rate_hz,
        mass: cfg.vehicle.mass_kg,
        gravity: cfg.vehicle.gravity,
    }
}

/// Run `law` (built once, from [`flight_law_config`]) until cancelled; returns the metrics.
pub async fn run(shared: Arc<Shared>, law: FlightLaw, log: Option<LogSender>) -> Metrics {
    let lc = flight_law_config(&shared.cfg);
    let bw = law.bandwidth();
    if bw.configured > bw.limit {
        tracing::warn!(
            "ESO bandwidth w0 = {:.2} rad/s capped at {:.2}: the observer's input misses \
             {:.0} ms of the inner loop (control.observer_input = {:?})",
            bw.configured,
            bw.limit,
            bw.residual_lag_s * 1e3,
            lc.observer_input
        );
    } else {
        tracing::info!(
            w0 = bw.configured,
            limit = format!("{:.1}", bw.limit),
            residual_ms = format!("{:.0}", bw.residual_lag_s * 1e3),
            "ESO bandwidth within the inner loop's limit"
        );
    }
    let cfg = &shared.cfg;
    let dt_min = cfg.link.dt_min_ms / 1000.0;
    let dt_max = (cfg.link.dt_max_ms / 1000.0).min(cfg.controller.dt_max);
    let mut lp = Loop {
        shared: shared.clone(),
        log,
        law,
        last_ms: None,
        fly: None,
        m: Metrics::default(),
        dt_min,
        dt_max,
        observe_t0: None,
        last_seq: 0,
        boot: None,
        resets_seen: 0,
        guard: Guard::new(&cfg.guard),
        degraded: false,
        predict: shared.cfg.control.compensate_delay,
    };
    let mut pos_rx = shared.pos.subscribe();
    match cfg.control.trigger {
        StepTrigger::OnPosition => loop {
            tokio::select! {
                () = shared.token.cancelled() => break,
                r = pos_rx.changed() => {
                    if r.is_err() { break; }
                    let s = *pos_rx.borrow_and_update();
                    if let Some(s) = s {
                        lp.on_sample(&s, None).await;
                    }
                }
            }
        },
        StepTrigger::FixedRate => {
            let period = cfg.wall(1.0 / cfg.control.rate_hz);
            let mut tick = tokio::time::interval(period.max(Duration::from_micros(100)));
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            loop {
                tokio::select! {
                    () = shared.token.cancelled() => break,
                    _ = tick.tick() => {
                        let s = *pos_rx.borrow();
                        if let Some(s) = s && s.received.elapsed() <= shared.stale_limit() {
                            lp.on_sample(&s, Some(1.0 / cfg.control.rate_hz)).await;
                        }
                    }
                }
            }
        }
    }
    lp.m.critic = lp.critic_at_end();
    lp.m
}

impl Loop {
    fn trip(&mut self, t: SafetyTrip) {
        // Reported once, by the supervisor (as the flight's error, or logged while stopping).
        tracing::debug!("safety: {t}");
        self.shared.set_mode(ControlMode::Off);
        self.fly = None;
        self.shared.event(Event::Safety(t));
    }

    async fn send_setpoint(&self, q: [f32; 4], thrust: f32) {
        let Some(target) = self.shared.target() else {
            return;
        };
        let msg = messages::set_attitude_target(
            target,
            self.shared.start.elapsed().as_millis() as u32,
            q,
            thrust,
        );
        let r = self.shared.conn.send(&self.shared.header(), &msg).await;
        if r.is_ok() {
            self.shared
                .stats
                .tx_setpoints
                .fetch_add(1, Ordering::Relaxed);
        }
        self.shared.note_send("SET_ATTITUDE_TARGET", &r);
    }

    /// The round trip (vehicle s) the step on `s` compensates: from the measurement to when the
    /// command acts (`control.compensate_delay`, `control.delay_ms`, else the measured one,
    /// `link::latency`), plus the time the sample waited here (the fixed-rate trigger); 0 off,
    /// before the vehicle answered a TIMESYNC, or once the guard's safer law flies (it does not
    /// predict: `control::guard::safer_law`).
    fn delay_for(&self, s: &PosSample) -> f64 {
        let cfg = &self.shared.cfg;
        if !self.predict {
            return 0.0;
        }
        let base = match cfg.control.delay_ms {
            Some(ms) => ms / 1000.0,
            None => {
                let arrival = s.received.duration_since(self.shared.start).as_secs_f64();
                match self
                    .shared
                    .delay
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .horizon_s(s.time_boot_ms, arrival)
                {
                    Some(d) => d,
                    None => return 0.0,
                }
            }
        };
        base + s.received.elapsed().as_secs_f64() * cfg.time_scale
    }

    /// The latest measured attitude, if it is fresher than the stale limit.
    fn measured_attitude(&self) -> Option<Attitude> {
        let stale = self.shared.stale_limit();
        let v = self.shared.vehicle.borrow();
        match (v.attitude, v.q_received) {
            (Some(a), Some(at)) if at.elapsed() <= stale => Some(a),
            _ => None,
        }
    }

    /// A row of `s`: the position as the vehicle reported it (the reference, in
    /// [`Self::fly_step`], is shifted by the same re-anchoring offset).
    fn base_row(&self, s: &PosSample, x: &MeasuredState, phase: Phase, t: f64, dt: f64) -> Row {
        let st = self.shared.stats.snapshot();
        let o = s.reset.offset;
        Row {
            time_s: t,
            vehicle_time_ms: s.time_boot_ms,
            phase,
            dt,
            p: [x.p.x + o.x, x.p.y + o.y, x.p.z + o.z],
            resets: s.reset.count,
            reset_offset: [o.x, o.y, o.z],
            v: [x.v.x, x.v.y, x.v.z],
            rx_msgs: st.rx_msgs,
            rx_errors: st.errors(),
            rx_rejected: st.rejected(),
            rx_ignored: st.rx_ignored,
            tx_setpoints: st.tx_setpoints,
            ..Row::default()
        }
    }

    async fn on_sample(&mut self, s: &PosSample, fixed_dt: Option<f64>) {
        // Vehicle clock (classified by the link, `link::clock`): a new boot = reboot (never fly
        // on old state); the same timestamp = duplicate. Late (reordered) samples were dropped.
        let mode = self.shared.mode.borrow().clone();
        let active = matches!(mode, ControlMode::Fly(_) | ControlMode::Idle);
        let rebooted = self.boot.is_some_and(|b| b != s.boot);
        self.boot = Some(s.boot);
        let dt_raw = match self.last_ms {
            Some(last) if rebooted => {
                self.last_ms = Some(s.time_boot_ms);
                if active {
                    self.trip(SafetyTrip::VehicleReboot {
                        was_ms: last,
                        now_ms: s.time_boot_ms,
                    });
                }
                return;
            }
            Some(last) if s.time_boot_ms == last && fixed_dt.is_none() => return,
            Some(last) => s.time_boot_ms.saturating_sub(last) as f64 / 1000.0,
            None => 0.01,
        };
        self.last_ms = Some(s.time_boot_ms);
        if self.last_seq != 0 && s.seq > self.last_seq + 1 && fixed_dt.is_none() {
            self.m.skipped_positions += s.seq - self.last_seq - 1;
        }
        self.last_seq = s.seq;
        if let Some(reset) = s.reset.last {
            if s.reset.count != self.resets_seen {
                self.resets_seen = s.reset.count;
                let flying = matches!(mode, ControlMode::Fly(_) | ControlMode::Rejoin(_));
                self.m.resets.push(ResetEntry {
                    at: self.shared.elapsed(),
                    plan_t: flying.then(|| self.shared.plan_t()),
                    reset,
                });
            } else if let Some(e) = self.m.resets.last_mut()
                && e.reset.t_s == reset.t_s
            {
                // The counter came after the step: the same reset, now corroborated.
                e.reset.source = reset.source;
            }
        }
        let dt = fixed_dt.unwrap_or(dt_raw).clamp(self.dt_min, self.dt_max);
        let x = s.state;
        match mode {
            ControlMode::Off => {
                self.fly = None;
            }
            ControlMode::Idle => {
                self.fly = None;
                // Level at the current heading (North if none is known yet).
                let yaw = self
                    .shared
                    .vehicle
                    .borrow()
                    .attitude
                    .map_or(FRAC_PI_2, |a| a.yaw_enu);
                let q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
                self.send_setpoint(messages::mavlink_attitude(&q), 0.0)
                    .await;
            }
            ControlMode::Observe(phase) => {
                self.fly = None;
                let t0 = *self.observe_t0.get_or_insert(s.time_boot_ms);
                let t = s.time_boot_ms.saturating_sub(t0) as f64 / 1000.0;
                if let Some(l) = &self.log {
                    l.send(self.base_row(s, &x, phase, t, dt));
                }
            }
            ControlMode::Fly(plan) => {
                let key = Arc::as_ptr(&plan) as usize;
                self.fly(s, &x, dt, key, || Arc::new(Leg::first(plan.clone())))
                    .await;
            }
            ControlMode::Rejoin(leg) => {
                let key = Arc::as_ptr(&leg) as usize;
                self.fly(s, &x, dt, key, || leg.clone()).await;
            }
        }
    }

    /// A step of the plan or leg `key` (engaged afresh, from `x`, if it is a new one).
    async fn fly(
        &mut self,
        s: &PosSample,
        x: &MeasuredState,
        dt: f64,
        key: usize,
        leg: impl FnOnce() -> Arc<Leg>,
    ) {
        if self.fly.as_ref().is_none_or(|f| f.key != key) {
            let leg = leg();
            self.law.reset(x);
            // After the reset, which clears the critic: every engagement starts from it.
            self.load_critic(leg.resume);
            // A new leg's steps do not continue the last ones; the guard's rung stays.
            self.guard.restart_window();
            // Rows keep the flight's clock (from the first engagement) through every resume.
            self.observe_t0.get_or_insert(s.time_boot_ms);
            tracing::info!(
                trajectory = %leg.plan.traj.name,
                resume = leg.resume,
                plan_t = format!("{:.2}", leg.from_t),
                "controller engaged"
            );
            self.fly = Some(FlyCtx {
                key,
                t0_ms: (!leg.wait_offboard).then_some(s.time_boot_ms),
                leg,
                done_sent: false,
            });
        }
        let Some(f) = self.fly.as_mut() else { return };
        if f.t0_ms.is_none() {
            let offboard = self.shared.cfg.profile.offboard();
            let mode = self.shared.vehicle.borrow().custom_mode;
            if mode == offboard.custom_mode(self.shared.cfg.profile) {
                f.t0_ms = Some(s.time_boot_ms);
                tracing::info!("OFFBOARD again: rejoining the plan");
            }
        }
        let tau = f
            .t0_ms
            .map_or(0.0, |t0| s.time_boot_ms.saturating_sub(t0) as f64 / 1000.0);
        let leg = f.leg.clone();
        self.fly_step(s, x, dt, &leg, tau).await;
    }

    /// `--critic-in` into the law just reset: every engagement (a resume too) starts the critic
    /// from the snapshot, as it starts the observer afresh. Not into the stability guard's
    /// safer law (u_e off), which has no critic.
    fn load_critic(&mut self, resume: u32) {
        let Some(c) = &self.shared.cfg.critic_in else {
            return;
        };
        if self.law.controller().irl().is_none() {
            return;
        }
        // Checked against the same controller configuration with the rest of the config.
        match self.law.controller_mut().load_critic(&c.snapshot) {
            Ok(()) => tracing::info!(
                file = %c.path.display(),
                resume,
                converged = ?c.snapshot.converged,
                "critic loaded"
            ),
            Err(e) => tracing::warn!(
                "the critic snapshot {} did not load ({e}): the critic starts cold",
                c.path.display()
            ),
        }
    }

    /// The critic of the law flown, for `--critic-out` (once, when the task stops).
    fn critic_at_end(&self) -> AtEnd {
        match self.law.controller().irl() {
            Some(_) if self.m.steps == 0 => AtEnd::NeverFlew,
            Some(c) => AtEnd::Flew {
                snapshot: Box::new(c.snapshot()),
                stats: *c.stats(),
                fallback_s: c.axis_fallback_s(),
            },
            None if self.degraded => AtEnd::SaferLaw,
            None => AtEnd::NoCritic,
        }
    }

    /// The guard took a rung (`d`) at the step (plan time `plan_t`, log time `t`): fly the
    /// safer law from the next step on, or stop streaming and ask the supervisor for HOLD and
    /// the end action. `false` = the stream stopped.
    fn on_guard(&mut self, d: Decision, plan_t: f64, t: f64) -> bool {
        let mut law = String::new();
        let mut d = d;
        if d.action == GuardAction::Degrade {
            let cfg = &self.shared.cfg;
            // The round trip measured (TIMESYNC): what the safer law, which does not predict,
            // misses.
            let rt = self
                .shared
                .delay
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .round_trip_s();
            let safe = guard::safer_law(&flight_law_config(cfg), rt, cfg.control.compensate_delay);
            // In place: the observer's estimates, the command history and the lags identified
            // carry over, so the switch itself is no new transient.
            let switched = if safe.changed.is_empty() {
                Ok(false)
            } else {
                self.law.switch_to(&safe.law).map(|()| true)
            };
            let what = &safe.changed;
            match switched {
                Ok(true) => {
                    self.degraded = true;
                    self.predict = safe.compensate_delay;
                    law = what.join(", ");
                }
                Ok(false) => d = self.guard.hold_instead(&d),
                Err(e) => {
                    tracing::warn!("stability guard: the safer law does not build ({e}): HOLD");
                    d = self.guard.hold_instead(&d);
                }
            }
        }
        let why = d.to_string();
        self.shared.event(Event::Guard(GuardEvent {
            at: self.shared.elapsed(),
            plan_t,
            log_t: t,
            action: d.action,
            why: why.clone(),
            law,
        }));
        if d.action == GuardAction::Hold {
            self.trip(SafetyTrip::Unstable(why));
            return false;
        }
        true
    }

    /// One controller step `tau` s into `leg`: the state checked, the references, the law,
    /// the setpoint sent; then, off the critical path, the metrics, the guard, the log row.
    async fn fly_step(&mut self, s: &PosSample, x: &MeasuredState, dt: f64, leg: &Leg, tau: f64) {
        let plan = &*leg.plan;
        let t0 = self.observe_t0.unwrap_or(s.time_boot_ms);
        let t = s.time_boot_ms.saturating_sub(t0) as f64 / 1000.0;
        if !self.state_is_safe(s, x) {
            return;
        }
        let refs = self.references(s, leg, tau);
        let q_meas = self.measured_attitude();
        let q_meas_enu = q_meas.as_ref().map(|a| a.q_enu_flu);
        let st = self.law.step_delayed(
            x,
            q_meas_enu.as_ref(),
            &refs.aim,
            &refs.jerk,
            plan.yaw,
            &plan.limits,
            dt,
            refs.delay_s,
        );
        if !self.step_status_ok(&st) {
            return;
        }
        let q = messages::mavlink_attitude(&st.att.q_enu_flu);
        let thrust = frames::normalized_thrust(st.att.thrust_n, plan.full_scale_n);
        if !(q.iter().all(|c| c.is_finite()) && st.att.thrust_n.is_finite()) {
            self.trip(SafetyTrip::NonFinite("setpoint"));
            return;
        }
        self.send_setpoint(q, thrust).await;

        // Off the critical path. Measured: the position against the reference at the
        // measurement's time.
        let ep = (x.p - refs.now.p).norm();
        self.account(&st, refs.phase, ep, dt);
        // The guard sees every flying step; its rung shows in this step's row.
        // The guard judges the command less the plan's own feed-forward (its acceleration and
        // the lead on its jerk): a planned manoeuvre (a take-off's transfer, a circle's
        // centripetal swing) is not a limit cycle.
        let fb = st.u_cmd - refs.aim.a - refs.jerk * self.law.lead_s();
        let decision = self.guard.step(&GuardSample {
            dt,
            u_xy: [fb.x, fb.y],
            tilt_limited: st.att.tilt_limited,
            thrust_limited: st.att.thrust_limited,
            error_m: ep,
            airborne: self.shared.vehicle.borrow().landed != Landed::OnGround,
            tracking: refs.phase == Phase::Track,
        });
        if self.log.is_some() {
            let sent = Sent {
                t,
                dt,
                q,
                thrust,
                q_meas,
            };
            let row = self.step_row(s, x, &refs, &st, &sent);
            if let Some(l) = &self.log {
                l.send(row);
            }
        }
        if let Some(d) = decision
            && !self.on_guard(d, refs.plan_t, t)
        {
            return;
        }
        if let Some(f) = &mut self.fly
            && !f.done_sent
            && f.t0_ms.is_some()
            && leg.done(tau)
        {
            f.done_sent = true;
            self.shared.event(Event::MissionDone);
        }
    }

    /// The state is finite and inside the geofence, else the trip is taken (`false`). The
    /// fence holds for the position flown on and for the one the vehicle reports (they differ
    /// by the estimator resets' offset): after a reset either may be the true one.
    fn state_is_safe(&mut self, s: &PosSample, x: &MeasuredState) -> bool {
        if !x.is_finite() {
            self.trip(SafetyTrip::NonFinite("vehicle state"));
            return false;
        }
        let o = s.reset.offset;
        for p in [
            [x.p.x, x.p.y, x.p.z],
            [x.p.x + o.x, x.p.y + o.y, x.p.z + o.z],
        ] {
            if !self.shared.cfg.geofence.contains(&p) {
                self.trip(SafetyTrip::Geofence(p));
                return false;
            }
        }
        true
    }

    /// The reference at the measurement's time (what the tracking error is measured against)
    /// and when the command will act, a round trip later (what the law aims at), with the
    /// latter's jerk; the plan time is published for the supervisor.
    fn references(&mut self, s: &PosSample, leg: &Leg, tau: f64) -> Refs {
        let (phase, now, plan_t) = leg.sample(tau);
        self.shared
            .plan_t_bits
            .store(plan_t.to_bits(), Ordering::Relaxed);
        let delay_s = self.delay_for(s);
        let ahead = tau + delay_s;
        let aim = if delay_s > 0.0 {
            leg.sample(ahead).1
        } else {
            now
        };
        // The reference's jerk by central difference (the feed-forward lead).
        let eps = 1e-3;
        let lo = (ahead - eps).max(0.0);
        let jerk = (leg.sample(ahead + eps).1.a - leg.sample(lo).1.a) / (ahead + eps - lo);
        Refs {
            phase,
            now,
            aim,
            jerk,
            plan_t,
            delay_s,
        }
    }

    /// The law's step status: a held step is counted, a non-finite one trips (`false`).
    fn step_status_ok(&mut self, st: &FlightStep) -> bool {
        if st.observer_fallback {
            self.m.observer_fallback_steps += 1;
        }
        match st.out.status {
            StepStatus::Ok => true,
            StepStatus::HeldBadDt => {
                self.m.held_steps += 1;
                true
            }
            StepStatus::HeldNonFiniteInput => {
                self.trip(SafetyTrip::NonFinite("controller input"));
                false
            }
            StepStatus::HeldNonFiniteOutput => {
                self.trip(SafetyTrip::NonFinite("controller output"));
                false
            }
        }
    }

    /// The step in the flight's metrics (the track's error, the limits hit, the weights).
    fn account(&mut self, st: &FlightStep, phase: Phase, ep: f64, dt: f64) {
        let m = &mut self.m;
        if st.delay_s > 0.0 {
            m.compensated_steps += 1;
        }
        m.steps += 1;
        m.tilt_limited += st.att.tilt_limited as u64;
        m.thrust_limited += st.att.thrust_limited as u64;
        if phase == Phase::Track {
            m.track_steps += 1;
            m.track_tilt_limited += st.att.tilt_limited as u64;
            m.sum_sq += ep * ep;
            m.max_err = m.max_err.max(ep);
            m.value_integral += st.out.cost_e * dt;
        }
        let w = self.law.controller().weights();
        let wn = w.iter().map(|x| x * x).sum::<f64>().sqrt();
        m.max_weight_norm = m.max_weight_norm.max(wn);
        m.weight_clamps += st.out.weight_clamped as u64;
    }

    /// The flight log's row of a flown step.
    fn step_row(
        &self,
        s: &PosSample,
        x: &MeasuredState,
        refs: &Refs,
        st: &FlightStep,
        sent: &Sent,
    ) -> Row {
        let out = &st.out;
        let w = self.law.controller().weights();
        let mut row = self.base_row(s, x, refs.phase, sent.t, sent.dt);
        // The plan shifted by the resets: in the frame the vehicle reports.
        let o = s.reset.offset;
        let r = &refs.now;
        row.ref_p = [r.p.x + o.x, r.p.y + o.y, r.p.z + o.z];
        row.ref_v = [r.v.x, r.v.y, r.v.z];
        row.delay_s = st.delay_s;
        row.e.copy_from_slice(out.e.as_slice());
        row.delta_hat = [out.delta_hat[3], out.delta_hat[4], out.delta_hat[5]];
        row.u_d = [out.u_d.x, out.u_d.y, out.u_d.z];
        row.u_e = [out.u_e.x, out.u_e.y, out.u_e.z];
        row.u = [out.u.x, out.u.y, out.u.z];
        let n = w.len().min(MAX_WEIGHTS);
        row.weights[..n].copy_from_slice(&w[..n]);
        row.n_weights = n;
        row.sigma = self.law.controller().last_sigma();
        row.cost_e = out.cost_e;
        row.cost_u = out.cost_u;
        row.value = self.law.controller().value(&out.e);
        let q = sent.q;
        row.q = [q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64];
        row.thrust = sent.thrust as f64;
        row.thrust_n = st.att.thrust_n;
        row.tilt_limited = st.att.tilt_limited;
        row.thrust_limited = st.att.thrust_limited;
        row.sent = true;
        row.tx_setpoints = self.shared.stats.tx_setpoints.load(Ordering::Relaxed);
        if let Some(a) = &sent.q_meas {
            row.q_meas = a.q_ned_frd.map(f64::from);
        }
        row.u_applied = [st.u_told.x, st.u_told.y, st.u_told.z];
        row.u_cmd = [st.u_cmd.x, st.u_cmd.y, st.u_cmd.z];
        row.guard = self.guard.state().code();
        row
    }
}

/// A step's references ([`Loop::references`]).
struct Refs {
    phase: Phase,
    /// At the measurement's time.
    now: RefSample,
    /// Where the command will act (a round trip later).
    aim: RefSample,
    /// `aim`'s jerk.
    jerk: crate::control::Vec3,
    plan_t: f64,
    /// The delay compensated (s).
    delay_s: f64,
}

/// When a step was flown, what it sent, and the attitude it was measured against, for its
/// log row.
struct Sent {
    /// The flight log's time (s).
    t: f64,
    /// The step (s).
    dt: f64,
    q: [f32; 4],
    thrust: f32,
    q_meas: Option<Attitude>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_fly_the_control_layers_daemon_defaults() {
        // `FlightLawConfig::daemon_defaults` (the closed-loop tests' law) is what these fly.
        let cfg = Config::try_from(super::super::RawConfig::default()).unwrap();
        assert_eq!(
            flight_law_config(&cfg),
            crate::control::flight::FlightLawConfig::daemon_defaults()
        );
    }
}
