//! Cost of predicting one joint one 10 ms step with the motor model.
use criterion::{criterion_group, criterion_main, Criterion};
use nao_kick_sim::motor::model::{advance, MotorParams, MotorState};
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let p = MotorParams::bhuman_leg(38.82);
    for (name, h) in [("1 ms substeps", 0.001), ("5 ms substeps (B-Human)", 0.005)] {
        c.bench_function(
            &format!("motor model: one joint, one 10 ms step, {name}"),
            |b| {
                let mut s = MotorState::at_rest(0.0);
                let mut u = 0.0;
                b.iter(|| {
                    u = if u > 0.5 { 0.0 } else { u + 0.01 };
                    advance(black_box(&p), &mut s, black_box(u), 0.01, h);
                    black_box(s.y)
                })
            },
        );
    }
}

criterion_group!(g, benches);
criterion_main!(g);
