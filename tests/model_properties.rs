//! Properties of the tick over random valid parameter sets and random
//! profiles (proptest), and mass conservation against the model's own
//! bookkeeping (docs/model.md §4, §6.2).

mod common;

use common::oracle::Oracle;
use epb_estimator::model::profile::{Profile, Scenario, simulate};
use epb_estimator::model::{Model, ModelParams, Phase};
use proptest::prelude::*;

/// Random parameter sets across the documented ranges, kept physical.
fn params() -> impl Strategy<Value = ModelParams> {
    (
        (250.0..900.0f64, 0.05..0.95f64, 0.5..30.0f64, 6.0..16.0f64),
        (1.0..50.0f64, 1.0..50.0f64, 100.0..300.0f64, 0.6..0.98f64),
        (5.0..40.0f64, 1.1..3.0f64, 0.0..2000.0f64, 0.0..150.0f64),
        (0.7..0.95f64, 0.95..0.9995f64, 1.05..2.0f64),
    )
        .prop_map(
            |((th, ct_frac, len, dia), (a1, a2, ap, cd), (xct, xmax_ratio, kfb, h), (_, blam, vol_ratio))| {
                let mut p = ModelParams::default();
                p.threshold_kpa = th;
                p.contact_kpa = th * ct_frac;
                p.pipe_length_m = len;
                p.pipe_diameter_mm = dia;
                p.nozzle1_area_mm2 = a1;
                p.nozzle2_area_mm2 = a2;
                p.piston_area_cm2 = ap;
                p.discharge_coefficient = cd;
                p.free_stroke_mm = xct;
                p.max_stroke_mm = xct * xmax_ratio;
                p.brake_stiffness_kn_per_m = kfb;
                p.hysteresis_kpa = h;
                p.laminar_ratio = blam;
                p.chamber_volume_l = vol_ratio * ap * 1e-4 * p.max_stroke_mm * 1e-3 * 1e3;
                p
            },
        )
}

/// Random profiles: 2 to 7 breakpoints of 0–1100 kPa over up to 4 s.
fn profiles() -> impl Strategy<Value = Profile> {
    prop::collection::vec((0.02..0.9f64, 0.0..1100.0f64), 2..7).prop_map(|steps| {
        let mut t = 0.0;
        let breakpoints: Vec<(f64, f64)> = steps
            .iter()
            .map(|&(dt, p)| {
                let b = (t, p);
                t += dt;
                b
            })
            .collect();
        Profile { breakpoints, end_s: t }
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, .. ProptestConfig::default() })]

    #[test]
    fn estimates_stay_physical(params in params(), profile in profiles()) {
        prop_assume!(params.validate().is_ok());
        let model = Model::new(&params).unwrap();
        let oracle = Oracle::new(&params);
        let rows = simulate(&model, &profile);
        let inputs = profile.breakpoints.iter().map(|b| b.1);
        let lo = inputs.clone().fold(f64::INFINITY, f64::min) - 0.5;
        let hi = inputs.fold(f64::NEG_INFINITY, f64::max) + 0.5;
        let h = params.hysteresis_kpa * 1e3;
        for r in &rows {
            let e = r.estimate;
            for v in [e.p_pipe_kpa, e.p_chamber_kpa, e.stroke_mm, e.clamp_force_n] {
                prop_assert!(v.is_finite(), "non-finite at {} s: {e:?}", r.t_s);
            }
            prop_assert!(e.p_pipe_kpa >= lo && e.p_pipe_kpa <= hi, "pipe {} outside [{lo}, {hi}] at {} s", e.p_pipe_kpa, r.t_s);
            prop_assert!(e.p_chamber_kpa >= lo && e.p_chamber_kpa <= hi, "chamber {} outside [{lo}, {hi}] at {} s", e.p_chamber_kpa, r.t_s);
            prop_assert!(e.stroke_mm >= 0.0 && e.stroke_mm <= params.max_stroke_mm + 1e-9);
            let expected_phase = if e.stroke_mm < 0.01 {
                Phase::Released
            } else if e.stroke_mm < params.free_stroke_mm {
                Phase::FreeStroke
            } else if e.stroke_mm < params.max_stroke_mm - 0.01 {
                Phase::Clamping
            } else {
                Phase::FullStroke
            };
            prop_assert_eq!(e.phase, expected_phase);
            // The hysteresis band of docs/model.md §5.3: x_rel(pg) ≤ x ≤ x_rel(pg − H).
            let pg = e.p_chamber_kpa * 1e3;
            let x = e.stroke_mm * 1e-3;
            prop_assert!(x >= oracle.x_rel(pg).0 - 1e-9, "below the release branch at {} s", r.t_s);
            prop_assert!(x <= oracle.x_rel(pg - h).0 + 1e-9, "above the supply branch at {} s", r.t_s);
        }
    }
}

/// The change of air mass in pipe and chamber (docs/model.md §4 and §6.2:
/// V_pipe/(γRT)·Δp_pipe, and eq. 3.15 for the chamber) equals the integral
/// of the flow through nozzle 1, to 0.05 % of the mass exchanged (the
/// 1 ms trapezoid rule of the test itself leaves about 0.005 %).
fn assert_mass_conserved(params: &ModelParams, profile: &Profile) {
    let model = Model::new(params).unwrap();
    let oracle = Oracle::new(params);
    let rows = simulate(&model, profile);
    let p_atm = oracle.p_atm();
    let abs = |kpa: f64| p_atm + kpa * 1e3;
    let (mut inflow, mut stored, mut exchanged) = (0.0, 0.0, 0.0);
    for w in rows.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let (pp0, pp1) = (abs(a.estimate.p_pipe_kpa), abs(b.estimate.p_pipe_kpa));
        let m1 = 0.5e-3 * (oracle.nozzle1_flow(a.p_epb_kpa, pp0) + oracle.nozzle1_flow(a.p_epb_kpa, pp1));
        inflow += m1;
        exchanged += m1.abs();
        stored += oracle.pipe_capacitance() * (pp1 - pp0)
            + oracle.chamber_mass_increment(
                abs(a.estimate.p_chamber_kpa),
                abs(b.estimate.p_chamber_kpa),
                a.estimate.stroke_mm * 1e-3,
                b.estimate.stroke_mm * 1e-3,
            );
    }
    let error = (stored - inflow).abs() / exchanged;
    assert!(error < 5e-4, "mass balance off by {:.3} % of {exchanged:.5} kg exchanged", 100.0 * error);
}

#[test]
fn mass_is_conserved_over_a_full_cycle() {
    let cycle = Scenario::by_name("full-cycle").unwrap().profile();
    assert_mass_conserved(&ModelParams::default(), &cycle);
    let long = ModelParams { pipe_length_m: 20.0, nozzle1_area_mm2: 3.0, ..ModelParams::default() };
    assert_mass_conserved(&long, &cycle);
    let worn = ModelParams { max_stroke_mm: 20.0, hysteresis_kpa: 0.0, ..ModelParams::default() };
    assert_mass_conserved(&worn, &Scenario::by_name("two-step").unwrap().profile());
}

/// A corner of the ranges that the substep budget cannot resolve (a tiny
/// dead volume behind a large, short-stroke piston: the chamber's time
/// constant is tens of microseconds) is refused when loaded, naming what
/// to change, rather than stepped with too few substeps.
#[test]
fn a_parameter_set_too_stiff_for_the_substep_budget_is_refused() {
    let p = ModelParams {
        piston_area_cm2: 20.0,
        max_stroke_mm: 1.0,
        free_stroke_mm: 0.5,
        chamber_volume_l: 0.00205,
        nozzle1_area_mm2: 50.0,
        nozzle2_area_mm2: 50.0,
        ..ModelParams::default()
    };
    p.validate().expect("each key is within its range");
    let e = Model::new(&p).expect_err("too stiff");
    let text = e.to_string();
    assert!(text.contains("substeps per tick (at most 256)") && text.contains("chamber_volume_l"), "{text}");
    Model::new(&ModelParams::default()).expect("the defaults are fine");
}
