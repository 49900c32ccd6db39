//! Criterion benchmarks of the control core. Every controller benchmark includes the reference
//! evaluation (`PaperTrajectory::sample`) and the full `Controller::step`.
//!
//! Run: `cargo bench -p adp-bridge --no-default-features --bench controller -- --warm-up-time 1 --measurement-time 3`
//!
//! The group "reproduce" is reserved for the whole-reproduction benchmark (added with
//! `src/reproduce/`); see `reproduce_group`.

use adp_bridge::control::{
    BasisKind, Controller, ControllerConfig, Eso, MeasuredState, PaperTrajectory, Reference, Vec3,
};
use criterion::{Criterion, black_box, criterion_group, criterion_main};

const DT: f64 = 0.001;

/// A controller stepped on a cheap closed loop (double integrator) so weights and filters are
/// in a realistic, non-trivial state; time wraps every 20 s.
struct Loop {
    c: Controller,
    r: PaperTrajectory,
    x: MeasuredState,
    t: f64,
}

impl Loop {
    fn new(cfg: &ControllerConfig) -> Self {
        let x = MeasuredState {
            p: Vec3::new(-5.0, 3.0, 2.0),
            v: Vec3::zeros(),
        };
        let mut c = Controller::new(cfg).expect("valid config");
        c.reset(&x);
        let mut l = Self {
            c,
            r: PaperTrajectory::default(),
            x,
            t: 0.0,
        };
        for _ in 0..2000 {
            l.tick();
        }
        l
    }

    #[inline]
    fn tick(&mut self) -> Vec3 {
        let rs = self.r.sample(black_box(self.t));
        let out = self.c.step(&self.x, &rs, DT);
        self.x.v += out.u * DT;
        self.x.p += self.x.v * DT;
        self.t += DT;
        if self.t > 20.0 {
            self.t = 0.0;
        }
        out.u
    }
}

fn controller_steps(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("controller_step");
    let mut adp1_q = ControllerConfig::paper_adp1();
    adp1_q.critic.basis = BasisKind::QuadraticAll;
    let cases = [
        ("dr", ControllerConfig::paper_dr()),
        ("adp1_gaussian15", ControllerConfig::paper_adp1()),
        ("adp1_quadratic_all", adp1_q),
        ("adp2_gaussian15", ControllerConfig::paper_adp2()),
    ];
    for (name, cfg) in cases {
        let mut l = Loop::new(&cfg);
        g.bench_function(name, |b| b.iter(|| black_box(l.tick())));
    }
    g.finish();
}

fn eso_step(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("eso");
    let mut eso = Eso::new(10.0, 0.02).expect("valid");
    let r = PaperTrajectory::default();
    let mut t = 0.0;
    eso.reset(&MeasuredState::default());
    g.bench_function("eso_step_with_reference", |b| {
        b.iter(|| {
            let s = r.sample(black_box(t));
            let x = MeasuredState { p: s.p, v: s.v };
            eso.update(&x, &s.a, DT);
            t += DT;
            if t > 20.0 {
                t = 0.0;
            }
            black_box(eso.delta_hat())
        })
    });
    g.finish();
}

/// Reserved for the lead: the whole `reproduce` run is benchmarked here.
fn reproduce_group(cr: &mut Criterion) {
    let g = cr.benchmark_group("reproduce");
    g.finish();
}

criterion_group!(benches, eso_step, controller_steps, reproduce_group);
criterion_main!(benches);
