//! Criterion benchmarks of the control core. Every controller benchmark includes the reference
//! evaluation (`PaperTrajectory::sample`) and the full `Controller::step`.
//!
//! Run: `cargo bench -p adp-bridge --no-default-features --bench controller -- --warm-up-time 1 --measurement-time 3`
//!
//! The group "reproduce" times the whole reproduction's simulation (see `reproduce_group`).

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

/// Pieces of the ADP1 step, to see where the time goes.
fn internals(cr: &mut Criterion) {
    use adp_bridge::control::critic::{CriticConfig, ErrorDynamics};
    use adp_bridge::control::{Basis, Critic, Gaussian15, Vec6};
    let mut g = cr.benchmark_group("internals");
    let r = PaperTrajectory::default();
    let mut t = 0.0;
    g.bench_function("paper_reference_sample", |b| {
        b.iter(|| {
            t += DT;
            black_box(r.sample(black_box(t)))
        })
    });
    let e = Vec6::new(0.3, -0.2, 0.1, 0.05, -0.4, 0.2);
    g.bench_function("libm_exp", |b| {
        b.iter(|| black_box(black_box(-0.37f64).exp()))
    });
    g.bench_function("libm_sin_cos", |b| {
        b.iter(|| black_box(black_box(0.37f64).sin_cos()))
    });
    let mut m = [[0.5f64; 15]; 15];
    let v = [0.25f64; 15];
    g.bench_function("matvec15", |b| {
        b.iter(|| {
            let mut p = [0.0f64; 15];
            let mm = black_box(&mut m);
            for j in 0..15 {
                for i in 0..15 {
                    p[i] += mm[j][i] * v[j];
                }
            }
            black_box(p)
        })
    });
    let mut m16 = [[0.5f64; 16]; 15];
    g.bench_function("matvec15_padded16", |b| {
        b.iter(|| {
            let mut p = [0.0f64; 16];
            let mm = black_box(&mut m16);
            for j in 0..15 {
                let vj = v[j];
                for i in 0..16 {
                    p[i] += mm[j][i] * vj;
                }
            }
            black_box(p)
        })
    });
    let gb = Gaussian15::default();
    g.bench_function("gaussian15_eval", |b| {
        b.iter(|| black_box(gb.phi(&gb.eval(black_box(&e)))))
    });
    let model = ErrorDynamics::paper(&Vec3::repeat(1.0), &Vec3::repeat(2.0));
    let mut c = Critic::<Gaussian15, 15>::new(&CriticConfig::default(), model).expect("valid");
    for k in 0..3000 {
        let ek = e * (1.0 + (k as f64 * 0.01).sin());
        c.step(&ek, DT);
    }
    g.bench_function("critic_g15_evaluate", |b| {
        b.iter(|| black_box(c.evaluate(black_box(&e))))
    });
    let ev = c.evaluate(&e).expect("finite");
    g.bench_function("critic_g15_commit", |b| {
        b.iter(|| black_box(c.commit(black_box(&ev), DT)))
    });
    g.finish();
}

/// The whole `reproduce` simulation: the nine Section IV runs of 20 s at dt = 1 ms (threads,
/// no figures, no files), and one ADP1 run alone.
fn reproduce_group(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("reproduce");
    g.sample_size(10);
    g.bench_function("all_nine_runs_T20", |b| {
        b.iter(|| {
            black_box(
                adp_bridge::reproduce::run_all(
                    20.0,
                    1e-3,
                    adp_bridge::reproduce::Hold::Midpoint,
                    0.01,
                )
                .unwrap(),
            )
        })
    });
    let spec = adp_bridge::reproduce::scenarios(20.0, 1e-3, adp_bridge::reproduce::Hold::Midpoint)
        .into_iter()
        .find(|s| s.key == "iva_adp1")
        .unwrap();
    g.bench_function("iva_adp1_T20", |b| {
        b.iter(|| black_box(adp_bridge::reproduce::simulate(&spec, 0.01).unwrap()))
    });
    g.finish();
}

criterion_group!(
    benches,
    eso_step,
    controller_steps,
    internals,
    reproduce_group
);
criterion_main!(benches);
