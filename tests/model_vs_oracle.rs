//! The 1 ms tick held to a tight-tolerance integration of docs/model.md
//! (tests/common/oracle.rs) at every row: 0.5 kPa for pipe and chamber,
//! 0.1 mm for the stroke.

mod common;

use common::oracle::Oracle;
use epb_estimator::model::profile::{Profile, SCENARIOS, Scenario, simulate};
use epb_estimator::model::{Model, ModelParams};

const TOL_KPA: f64 = 0.5;
const TOL_MM: f64 = 0.1;

/// Largest row-wise differences (pipe kPa, chamber kPa, stroke mm).
fn worst_difference(params: &ModelParams, profile: &Profile) -> (f64, f64, f64) {
    let model = Model::new(params).unwrap();
    let rows = simulate(&model, profile);
    let samples: Vec<f64> = profile.samples().collect();
    let oracle = Oracle::new(params).run(&samples);
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for (r, o) in rows.iter().zip(&oracle) {
        worst.0 = worst.0.max((r.estimate.p_pipe_kpa - o.p_pipe_kpa).abs());
        worst.1 = worst.1.max((r.estimate.p_chamber_kpa - o.p_chamber_kpa).abs());
        worst.2 = worst.2.max((r.estimate.stroke_mm - o.stroke_mm).abs());
    }
    worst
}

fn with(changes: &[(&str, f64)]) -> ModelParams {
    let mut p = ModelParams::default();
    for (k, v) in changes {
        p.set(k, *v).unwrap();
    }
    p.validate().unwrap();
    p
}

fn assert_close(what: &str, params: &ModelParams, profile: &Profile) {
    let (pipe, chamber, stroke) = worst_difference(params, profile);
    println!("{what}: worst pipe {pipe:.3} kPa, chamber {chamber:.3} kPa, stroke {stroke:.4} mm");
    assert!(pipe <= TOL_KPA, "{what}: pipe differs by {pipe:.3} kPa");
    assert!(chamber <= TOL_KPA, "{what}: chamber differs by {chamber:.3} kPa");
    assert!(stroke <= TOL_MM, "{what}: stroke differs by {stroke:.4} mm");
}

/// A staircase through every regime: release in steps, re-apply in steps,
/// small steps inside the hysteresis band, a dump and a full re-apply.
fn staircase() -> Profile {
    let levels = [
        850.0, 620.0, 480.0, 530.0, 440.0, 300.0, 150.0, 190.0, 40.0, 0.0, 350.0, 520.0, 900.0, 100.0, 750.0,
    ];
    Profile {
        breakpoints: levels.iter().enumerate().map(|(i, &p)| (i as f64 * 0.7, p)).collect(),
        end_s: 10.5,
    }
}

#[test]
fn every_model_md_scenario_stays_within_tolerance_of_the_oracle() {
    for sc in SCENARIOS {
        assert_close(sc.name, &sc.params(&ModelParams::default()), &sc.profile());
    }
}

#[test]
fn other_parameter_sets_stay_within_tolerance_of_the_oracle() {
    let cycle = Scenario::by_name("full-cycle").unwrap().profile();
    let sets: &[(&str, &[(&str, f64)])] = &[
        ("thresholds 600/450", &[("threshold_kpa", 600.0), ("contact_kpa", 450.0)]),
        ("thresholds 350/180", &[("threshold_kpa", 350.0), ("contact_kpa", 180.0)]),
        ("pipe 0.5 m", &[("pipe_length_m", 0.5)]),
        ("pipe 20 m", &[("pipe_length_m", 20.0)]),
        ("nozzles 3 mm²", &[("nozzle1_area_mm2", 3.0), ("nozzle2_area_mm2", 3.0)]),
        ("nozzles 40 mm²", &[("nozzle1_area_mm2", 40.0), ("nozzle2_area_mm2", 40.0)]),
        (
            "pipe 0.5 m, nozzles 40 mm²",
            &[("pipe_length_m", 0.5), ("nozzle1_area_mm2", 40.0), ("nozzle2_area_mm2", 40.0)],
        ),
        (
            "pipe 20 m, nozzles 3 mm²",
            &[("pipe_length_m", 20.0), ("nozzle1_area_mm2", 3.0), ("nozzle2_area_mm2", 3.0)],
        ),
        (
            "pipe 0.5 m, nozzles 3/40 mm²",
            &[("pipe_length_m", 0.5), ("nozzle1_area_mm2", 3.0), ("nozzle2_area_mm2", 40.0)],
        ),
        ("no friction", &[("hysteresis_kpa", 0.0)]),
        ("worn brake", &[("max_stroke_mm", 20.0)]),
        ("soft brake, big band", &[("brake_stiffness_kn_per_m", 150.0), ("hysteresis_kpa", 150.0)]),
        (
            "stiffest documented corner",
            &[
                ("pipe_length_m", 0.5),
                ("pipe_diameter_mm", 6.0),
                ("nozzle1_area_mm2", 50.0),
                ("nozzle2_area_mm2", 50.0),
            ],
        ),
    ];
    for (name, changes) in sets {
        let p = with(changes);
        assert_close(&format!("{name}, full-cycle"), &p, &cycle);
        assert_close(&format!("{name}, staircase"), &p, &staircase());
    }
}

#[test]
fn oracle_converges() {
    // The oracle's own error, from halving its step on the stiffest case.
    let p = with(&[("pipe_length_m", 0.5), ("nozzle1_area_mm2", 40.0), ("nozzle2_area_mm2", 40.0)]);
    let samples: Vec<f64> = Scenario::by_name("full-cycle").unwrap().profile().samples().collect();
    let coarse = Oracle::new(&p);
    let mut fine = Oracle::new(&p);
    fine.micro_steps *= 2;
    let worst = coarse
        .run(&samples)
        .iter()
        .zip(fine.run(&samples))
        .map(|(a, b)| (a.p_pipe_kpa - b.p_pipe_kpa).abs().max((a.p_chamber_kpa - b.p_chamber_kpa).abs()))
        .fold(0.0, f64::max);
    assert!(worst < 0.01, "oracle moves by {worst} kPa when its step halves");
}

#[test]
fn full_release_matches_model_md_figures() {
    // docs/model.md §9.3: ≈545 kPa 0.3 s after the step, within 10 kPa of 50 kPa about
    // 1.5 s after it, final stroke ≈24 mm.
    let model = Model::new(&ModelParams::default()).unwrap();
    let rows = simulate(&model, &Scenario::by_name("full-release").unwrap().profile());
    let at = |t: f64| rows[(t * 1000.0).round() as usize].estimate;
    assert!((at(0.8).p_chamber_kpa - 545.0).abs() < 10.0, "{:?}", at(0.8));
    let settle = rows.iter().position(|r| r.t_s > 0.5 && r.estimate.p_chamber_kpa < 60.0).unwrap();
    let settle_s = rows[settle].t_s - 0.5;
    assert!((1.2..1.8).contains(&settle_s), "settles {settle_s} s after the step");
    // The chamber lags the EPB step by more than a second (the thesis).
    assert!(at(1.5).p_chamber_kpa > 100.0);
    assert!((rows.last().unwrap().estimate.stroke_mm - 24.0).abs() < 1.0);
}

#[test]
fn full_cycle_shows_the_hysteresis_band() {
    // docs/model.md §9.3: the 5 mm stroke is passed at ≈467 kPa on release and ≈537 kPa
    // on supply.
    let model = Model::new(&ModelParams::default()).unwrap();
    let rows = simulate(&model, &Scenario::by_name("full-cycle").unwrap().profile());
    let crossing = |from: usize, falling: bool| {
        rows[from..]
            .windows(2)
            .find(|w| {
                let (a, b) = (w[0].estimate.stroke_mm, w[1].estimate.stroke_mm);
                if falling { a < 5.0 && b >= 5.0 } else { a > 5.0 && b <= 5.0 }
            })
            .map(|w| w[1].estimate.p_chamber_kpa)
            .unwrap()
    };
    let release = crossing(500, true);
    let supply = crossing(6000, false);
    assert!((release - 466.7).abs() < 2.0, "release crosses 5 mm at {release}");
    assert!((supply - 536.7).abs() < 2.0, "supply crosses 5 mm at {supply}");
}
