//! The cost of one tick of one channel (`cargo bench`): the defaults at rest,
//! the defaults in a release transient, and the stiffest documented set.

use criterion::{Criterion, criterion_group, criterion_main};
use epb_estimator::model::{Model, ModelParams};
use std::hint::black_box;

fn bench_tick(c: &mut Criterion) {
    let defaults = Model::new(&ModelParams::default()).unwrap();
    let stiff_params = ModelParams {
        pipe_length_m: 0.5,
        pipe_diameter_mm: 6.0,
        nozzle1_area_mm2: 50.0,
        nozzle2_area_mm2: 50.0,
        ..ModelParams::default()
    };
    let stiff = Model::new(&stiff_params).unwrap();

    // A release from 850 to 50 kPa and back, so every flow regime and
    // piston branch is visited; the state cycles and never settles.
    let profile: Vec<f64> = (0..4000).map(|k| if (k / 2000) % 2 == 0 { 50.0 } else { 850.0 }).collect();
    let mut group = c.benchmark_group("tick");
    for (name, model) in [("defaults", &defaults), ("stiffest_documented", &stiff)] {
        let mut s = model.initial_state(850.0);
        let mut k = 0usize;
        group.bench_function(format!("{name}_cycling ({} substeps)", model.substeps()), |b| {
            b.iter(|| {
                model.tick(&mut s, black_box(profile[k % profile.len()]));
                k += 1;
            })
        });
    }
    let mut s = defaults.initial_state(850.0);
    group.bench_function("defaults_at_rest", |b| b.iter(|| defaults.tick(&mut s, black_box(850.0))));
    group.finish();
}

criterion_group!(benches, bench_tick);
criterion_main!(benches);
