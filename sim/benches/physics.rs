//! Criterion benchmark of one physics step (1 ms) per attitude model, with and without the
//! Table 1 disturbance, hovering under a constant command.

use adp_sim::disturbance::Disturbance;
use adp_sim::frames::level_with_yaw;
use adp_sim::quadrotor::{AttitudeModelKind, Quadrotor};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::UnitQuaternion;
use std::hint::black_box;

mod common;

fn quad(kind: AttitudeModelKind, d: &Disturbance) -> Quadrotor {
    let tilted = level_with_yaw(1.0) * UnitQuaternion::from_euler_angles(0.05, -0.05, 0.0);
    common::quad_under_command(kind, d, 1000.0, tilted)
}

fn step(c: &mut Criterion) {
    let mut g = c.benchmark_group("physics_step_1ms");
    for (dname, d) in [("none", Disturbance::None), ("table1", Disturbance::Table1)] {
        for kind in [
            AttitudeModelKind::Ideal,
            AttitudeModelKind::FirstOrder,
            AttitudeModelKind::RigidBody,
        ] {
            let mut q = quad(kind, &d);
            g.bench_with_input(BenchmarkId::new(kind.name(), dname), &(), |b, _| {
                b.iter(|| {
                    q.step();
                    black_box(q.state().p)
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, step);
criterion_main!(benches);
