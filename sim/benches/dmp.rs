//! Cost of one 3-D DMP step and of one imitation (B-Human's 2015 demo, 35 weights).
use criterion::{criterion_group, criterion_main, Criterion};
use nao_kick_sim::motion::demo_io::read_demo_csv;
use nao_kick_sim::motion::{Dmp, DmpSettings, Integrator};
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/reference/kicks/judy_kick_demo_2015.csv");
    let demo = read_demo_csv(&path).expect("shared/reference/kicks beside the project");
    for (name, settings) in [
        ("euler x4 (B-Human)", DmpSettings::bhuman_2015()),
        (
            "rk4 x4 (default)",
            DmpSettings {
                final_phase: 0.1,
                ..DmpSettings::default()
            },
        ),
    ] {
        let dmp = Dmp::imitate(&demo, &settings).unwrap();
        c.bench_function(&format!("dmp 3-D step, {name}"), |b| {
            let mut e = dmp.start();
            b.iter(|| {
                e.step();
                black_box(&e.y);
            })
        });
    }
    c.bench_function("dmp imitation, LWR, 97 samples x 3 dims", |b| {
        b.iter(|| Dmp::imitate(black_box(&demo), &DmpSettings::bhuman_2015()).unwrap())
    });
    c.bench_function("dmp imitation, ridge, 97 samples x 3 dims", |b| {
        let s = DmpSettings {
            integrator: Integrator::Rk4,
            ..DmpSettings::default()
        };
        b.iter(|| Dmp::imitate(black_box(&demo), &s).unwrap())
    });
}

criterion_group!(g, benches);
criterion_main!(g);
