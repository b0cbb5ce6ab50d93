//! The cost of one channel's look-ahead (`cargo bench --bench predict`;
//! src/model/predict.rs): the release step of full-release (the state at
//! 850 kPa with 50 kPa just held), the supply step of full-cycle, a state
//! at rest, and the worst case: of 2000 random states and inputs with the
//! defaults and of 2000 with the stiffest documented set, the one that
//! takes the most steps.

use criterion::{Criterion, criterion_group, criterion_main};
use epb_estimator::model::piston::x_release;
use epb_estimator::model::{Model, ModelParams, State};
use std::hint::black_box;

/// The state of 2000 pseudo-random ones (pipe and chamber 0–1000 kPa,
/// stroke across the friction band, input 0–1000 kPa) whose look-ahead
/// takes the most steps, and that count.
fn worst(m: &Model) -> (State, f64, u32) {
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    let mut rnd = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let d = m.derived();
    let mut best = (m.initial_state(0.0), 0.0, 0);
    for _ in 0..2000 {
        let pg = 1e6 * rnd();
        let (lo, hi) = (x_release(d, pg).0, x_release(d, pg - d.hysteresis_pa).0);
        let s = State {
            p_pipe_pa: d.p_atm_pa + 1e6 * rnd(),
            p_chamber_pa: d.p_atm_pa + pg,
            x_m: lo + rnd() * (hi - lo),
        };
        let p = 1000.0 * rnd();
        let steps = m.predict(&s, p).steps;
        if steps > best.2 {
            best = (s, p, steps);
        }
    }
    best
}

fn bench_predict(c: &mut Criterion) {
    let defaults = Model::new(&ModelParams::default()).unwrap();
    let stiff = Model::new(&ModelParams {
        pipe_length_m: 0.5,
        pipe_diameter_mm: 6.0,
        nozzle1_area_mm2: 50.0,
        nozzle2_area_mm2: 50.0,
        ..ModelParams::default()
    })
    .unwrap();
    let mut group = c.benchmark_group("predict");
    let release = defaults.initial_state(850.0);
    let steps = defaults.predict(&release, 50.0).steps;
    group.bench_function(format!("full_release_step ({steps} steps)"), |b| {
        b.iter(|| defaults.predict(black_box(&release), black_box(50.0)))
    });
    let mut applied = defaults.initial_state(850.0);
    for _ in 0..5500 {
        defaults.tick(&mut applied, 50.0);
    }
    let steps = defaults.predict(&applied, 600.0).steps;
    group.bench_function(format!("full_cycle_supply_step ({steps} steps)"), |b| {
        b.iter(|| defaults.predict(black_box(&applied), black_box(600.0)))
    });
    let steps = defaults.predict(&release, 850.0).steps;
    group.bench_function(format!("at_rest ({steps} steps)"), |b| {
        b.iter(|| defaults.predict(black_box(&release), black_box(850.0)))
    });
    for (name, m) in [("defaults", &defaults), ("stiffest_documented", &stiff)] {
        let (s, p, steps) = worst(m);
        group.bench_function(format!("worst_of_2000_{name} ({steps} steps)"), |b| {
            b.iter(|| m.predict(black_box(&s), black_box(p)))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_predict);
criterion_main!(benches);
