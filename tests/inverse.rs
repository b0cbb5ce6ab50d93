//! The inverse (src/model/inverse.rs) against the model
//! itself: the command held, `Model::tick` stepped tick by tick for the
//! whole horizon is the oracle. When the request is in reach, the clamp
//! force must settle within 2 % or 20 N of it, and `EPBE_TimeToForce` must
//! be within 2 % or 5 ms of the first tick from which the force stays in
//! that band; on the scenarios of docs/model.md §9 and on random states,
//! requests and parameter sets.

use epb_estimator::model::inverse::{Branch, Command, Reach};
use epb_estimator::model::predict::{HORIZON_S, force_tolerance_n};
use epb_estimator::model::profile::SCENARIOS;
use epb_estimator::model::{Model, ModelParams, State};
use proptest::prelude::*;

mod common;
use common::states::{params, state};

/// The model run with `p_kpa` held: the force at the horizon, and the time
/// from which the force stays within the band around `target` (the band
/// widened and narrowed by `margin` N for the earliest and latest), `None`
/// when it is outside at the horizon.
fn truth(
    m: &Model,
    s: &State,
    p_kpa: f64,
    target: f64,
    margin: f64,
    horizon_s: f64,
) -> (f64, [Option<f64>; 3]) {
    let ticks = (horizon_s / m.tick_s()).round() as u64;
    let tol = force_tolerance_n(target);
    let mut y = *s;
    let mut last_out = [None; 3];
    for k in 0..=ticks {
        let f = m.estimate(&y).clamp_force_n;
        for (i, band) in [tol, tol + margin, tol - margin].into_iter().enumerate() {
            if (f - target).abs() > band {
                last_out[i] = Some(k);
            }
        }
        if k < ticks {
            m.tick(&mut y, p_kpa);
        }
    }
    let time = |last: Option<u64>| match last {
        None => Some(0.0),
        Some(k) if k == ticks => None,
        Some(k) => Some((k + 1) as f64 * m.tick_s()),
    };
    (m.estimate(&y).clamp_force_n, [time(last_out[0]), time(last_out[1]), time(last_out[2])])
}

fn time_tol(t: f64) -> f64 {
    (0.02 * t).max(5e-3)
}

/// Checks one command; returns how much of the force tolerance it used.
fn check(m: &Model, s: &State, p_now: f64, request: f64) -> Result<(Command, f64), String> {
    let c = m.command_for_force(s, p_now, request);
    // The most venting gives from this state (its stroke only grows).
    let f_max = m.max_clamp_force_n().max(m.estimate(s).clamp_force_n);
    let ctx = || format!("from {s:?}, input {p_now} kPa, request {request} N: {c:?}");
    if request > f_max + 0.5 && c.reach != Reach::AboveMaximum {
        return Err(format!("a request above the maximum {f_max:.0} N is not flagged; {}", ctx()));
    }
    if !(0.0..=f_max + 1e-9).contains(&c.target_n) || c.pressure_kpa < 0.0 {
        return Err(format!("target or pressure out of range; {}", ctx()));
    }
    let (force, [at, earliest, latest]) = truth(m, s, c.pressure_kpa, c.target_n, 10.0, HORIZON_S);
    // A motion slower than the horizon (a large chamber venting through
    // small nozzles, close to atmosphere): it settles later; the time to
    // force says "not within the horizon".
    let force = if at.is_none() && c.time_to_force_s.is_none() {
        truth(m, s, c.pressure_kpa, c.target_n, 10.0, 12.0 * HORIZON_S).0
    } else {
        force
    };
    // What the command says it settles at is what the model does with it.
    if (force - c.settled_force_n).abs() > force_tolerance_n(force) {
        return Err(format!(
            "held, the force settles at {force:.1} N, not at the {:.1} N said; {}",
            c.settled_force_n,
            ctx()
        ));
    }
    let used = (force - c.target_n).abs() / force_tolerance_n(c.target_n);
    if c.reach == Reach::Unreachable {
        // Flagged unreachable: the pressure sent must indeed miss.
        if used <= 0.5 {
            return Err(format!(
                "flagged unreachable, but held the force settles at {force:.1} N; {}",
                ctx()
            ));
        }
        return Ok((c, 0.0));
    }
    if used > 1.0 {
        return Err(format!("held, the force settles at {force:.1} N; {}", ctx()));
    }
    let inf = f64::INFINITY;
    let g = c.time_to_force_s.unwrap_or(inf);
    let (lo, hi) = (earliest.unwrap_or(inf), latest.unwrap_or(inf));
    let miss = if g < lo {
        (lo.min(HORIZON_S) - g) / time_tol(lo.min(HORIZON_S))
    } else if g > hi {
        (g.min(HORIZON_S) - hi) / time_tol(hi)
    } else {
        0.0
    };
    if miss > 1.0 {
        return Err(format!("time to force {:?} s, the model {at:?} s; {}", c.time_to_force_s, ctx()));
    }
    Ok((c, used))
}

/// From rest, released at 850 kPa, and applied at 0 kPa: every request
/// from 0 to beyond the maximum, every 250 N.
#[test]
fn commands_from_rest_settle_at_the_request() {
    let m = Model::new(&ModelParams::default()).unwrap();
    let f_max = m.max_clamp_force_n();
    let mut worst = 0.0f64;
    let mut n = 0;
    for p_rest in [850.0, 0.0, 300.0] {
        let s = m.initial_state(p_rest);
        let mut request = 0.0;
        while request < f_max + 1000.0 {
            let (c, used) = check(&m, &s, p_rest, request).unwrap_or_else(|e| panic!("{e}"));
            // From rest nothing carries the stroke on: always in reach
            // up to the maximum.
            if request <= f_max {
                assert_eq!(c.reach, Reach::InReach, "{c:?}");
            } else {
                assert_eq!(c.reach, Reach::AboveMaximum, "{c:?}");
            }
            worst = worst.max(used);
            n += 1;
            request += 250.0;
        }
    }
    eprintln!("{n} requests from rest: worst settled force {worst:.2} of the tolerance");
}

/// The branch follows the sign of (request − the force the present state
/// settles at): more force vents (a lower pressure than now), less fills.
#[test]
fn the_branch_follows_the_sign_of_the_difference() {
    let m = Model::new(&ModelParams::default()).unwrap();
    // At rest at 100 kPa: in contact, some force.
    let s = m.initial_state(100.0);
    let f_now = m.estimate(&s).clamp_force_n;
    assert!(f_now > 1000.0);
    let more = m.command_for_force(&s, 100.0, f_now + 2000.0);
    assert_eq!(more.branch, Branch::Apply);
    assert!(more.pressure_kpa < 100.0, "{more:?}");
    let less = m.command_for_force(&s, 100.0, f_now - 2000.0);
    assert_eq!(less.branch, Branch::Release);
    // Less force needs more than H above the present pressure.
    let h_kpa = m.derived().hysteresis_pa * 1e-3;
    assert!(less.pressure_kpa > 100.0 + h_kpa - 1.0, "{less:?}");
    let same = m.command_for_force(&s, 100.0, f_now);
    assert_eq!(same.branch, Branch::Hold);
    assert_eq!(same.pressure_kpa, 100.0);
}

/// Every scenario every 50 ms, with requests across the range: the state
/// in motion, where the path matters.
#[test]
fn commands_during_the_scenarios_settle_at_the_request() {
    let mut worst = 0.0f64;
    let (mut n, mut unreachable, mut worst_steps) = (0, 0, 0);
    for sc in SCENARIOS {
        let m = Model::new(&sc.params(&ModelParams::default())).unwrap();
        let inputs: Vec<f64> = sc.profile().samples().collect();
        let f_max = m.max_clamp_force_n();
        let mut s = m.initial_state(inputs[0]);
        for (k, &p) in inputs.iter().enumerate() {
            if k % 50 == 0 {
                for frac in [0.0, 0.1, 0.35, 0.6, 0.9] {
                    let (c, used) = check(&m, &s, p, frac * f_max)
                        .unwrap_or_else(|e| panic!("{} at t = {k} ms: {e}", sc.name));
                    worst = worst.max(used);
                    worst_steps = worst_steps.max(c.steps);
                    unreachable += usize::from(c.reach == Reach::Unreachable);
                    n += 1;
                }
            }
            m.tick(&mut s, p);
        }
    }
    eprintln!(
        "{n} commands during the scenarios: worst settled force {worst:.2} of the tolerance, \
         {unreachable} unreachable, at most {worst_steps} look-ahead steps"
    );
    // Unreachable is for a motion already past the request: rare.
    assert!(unreachable * 20 < n, "{unreachable} of {n} unreachable");
}

proptest! {
    #![proptest_config(common::states::config(64))]

    /// Random states and requests with the defaults.
    #[test]
    fn commands_from_random_states_settle_at_the_request(
        p_pipe in 0.0..1000.0f64, p_c in 0.0..1000.0f64, band in 0.0..1.0f64, p in 0.0..1000.0f64,
        frac in 0.0..1.2f64,
    ) {
        let m = Model::new(&ModelParams::default()).unwrap();
        let s = state(&m, p_pipe, p_c, band);
        check(&m, &s, p, frac * m.max_clamp_force_n()).map_err(TestCaseError::fail)?;
    }

    /// Random parameter sets from rest: always in reach below the maximum.
    #[test]
    fn commands_for_random_parameters_settle_at_the_request(
        params in params(), p_rest in 0.0..1000.0f64, frac in 0.0..1.0f64,
    ) {
        // A random set may be too stiff for the tick (refused at load).
        let m = Model::new(&params);
        prop_assume!(m.is_ok(), "refused at load: {:?}", m.err());
        let m = m.unwrap();
        let s = m.initial_state(p_rest);
        let (c, _) = check(&m, &s, p_rest, frac * m.max_clamp_force_n()).map_err(TestCaseError::fail)?;
        prop_assert_eq!(c.reach, Reach::InReach);
    }
}
