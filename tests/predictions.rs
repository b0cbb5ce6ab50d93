//! The look-ahead (src/model/predict.rs) against the model
//! itself: from a state, `Model::tick` stepped tick by tick with the input
//! held for the whole horizon is the oracle. Each prediction must be within
//! 2 % or 5 ms (the larger) of it for the times, 2 % or 20 N for the
//! settled clamp force; on the six scenarios of docs/model.md §9 sampled
//! every 10 ms, and on random states, inputs and parameter sets.

use epb_estimator::model::predict::{HORIZON_S, Prediction, SETTLE_BAND_PA};
use epb_estimator::model::profile::{SCENARIOS, first_tick_at};
use epb_estimator::model::{Model, ModelParams, State};
use proptest::prelude::*;

mod common;
use common::states::{params, state};

/// An event of the model's run: the first tick at which it happens with
/// its threshold at the prediction's own definition (`at`), and the range
/// it moves over when the threshold moves by the accuracy asked of the
/// other quantities (20 N of clamp force, 100 Pa of settle band or of the
/// release pressure), so that a trajectory that just grazes a threshold (the chamber peaking 2 Pa
/// outside the band) does not make the event an ill-posed coin toss.
/// `None` is "not within the horizon".
#[derive(Debug, Clone, Copy)]
struct Event {
    at: Option<f64>,
    earliest: Option<f64>,
    latest: Option<f64>,
}

/// What the model does, tick by tick, with the input held.
#[derive(Debug)]
struct Truth {
    contact: Event,
    release: Event,
    settle: Event,
    force_n: f64,
}

/// Force and band margins of [`Event`].
const FORCE_MARGIN_N: f64 = 20.0;
const BAND_MARGIN_PA: f64 = 100.0;

fn truth(m: &Model, s: &State, p_kpa: f64) -> Truth {
    let ticks = (HORIZON_S / m.tick_s()).round() as u64;
    let p_epb = m.derived().p_atm_pa + p_kpa * 1e3;
    let mut y = *s;
    let first = |v: &mut Option<u64>, k: u64, cond: bool| {
        if cond && v.is_none() {
            *v = Some(k);
        }
    };
    let (mut contact, mut contact_late) = (None, None);
    let (mut release, mut release_early, mut release_late) = (None, None, None);
    // The chamber pressure at which the supply branch frees the pads
    // (docs/model.md §5.3), and that threshold 100 Pa higher: a motion that
    // only grazes it (the input within a few hundred pascals of it) frees
    // the pads at an ill-posed instant, late on the exponential tail.
    let d = m.derived();
    let pg_release = (d.f_kpl_n - d.k_p * d.x_ct_m) / d.area_piston_m2 + d.hysteresis_pa;
    let mut last_outside = [None; 3];
    for k in 0..=ticks {
        let f = m.estimate(&y).clamp_force_n;
        first(&mut contact, k, f > 0.0);
        first(&mut contact_late, k, f > FORCE_MARGIN_N);
        first(&mut release, k, f == 0.0);
        first(&mut release_early, k, f < FORCE_MARGIN_N);
        first(
            &mut release_late,
            k,
            f == 0.0 && (k == 0 || y.p_chamber_pa - d.p_atm_pa >= pg_release + BAND_MARGIN_PA),
        );
        let off = (y.p_chamber_pa - p_epb).abs();
        for (i, band) in [SETTLE_BAND_PA, SETTLE_BAND_PA + BAND_MARGIN_PA, SETTLE_BAND_PA - BAND_MARGIN_PA]
            .into_iter()
            .enumerate()
        {
            if off > band {
                last_outside[i] = Some(k);
            }
        }
        if k < ticks {
            m.tick(&mut y, p_kpa);
        }
    }
    let secs = |k: Option<u64>| k.map(|k| k as f64 * m.tick_s());
    let settle = |last: Option<u64>| match last {
        None => Some(0.0),
        Some(k) if k == ticks => None,
        Some(k) => secs(Some(k + 1)),
    };
    Truth {
        contact: Event { at: secs(contact), earliest: secs(contact), latest: secs(contact_late) },
        release: Event { at: secs(release), earliest: secs(release_early), latest: secs(release_late) },
        settle: Event {
            at: settle(last_outside[0]),
            earliest: settle(last_outside[1]),
            latest: settle(last_outside[2]),
        },
        force_n: m.estimate(&y).clamp_force_n,
    }
}

/// The time tolerance: 2 % or 5 ms, the larger.
fn tol(t: f64) -> f64 {
    (0.02 * t).max(5e-3)
}

/// How far outside the allowed range a predicted time is, as a fraction
/// of the tolerance (≤ 1 passes). `None` is beyond the horizon.
fn time_miss(got: Option<f64>, want: Event) -> f64 {
    let inf = f64::INFINITY;
    let (g, lo, hi) = (got.unwrap_or(inf), want.earliest.unwrap_or(inf), want.latest.unwrap_or(inf));
    if g < lo {
        // Early, or predicted where the model has nothing within the horizon.
        let lo = lo.min(HORIZON_S);
        ((lo - g) / tol(lo)).max(0.0)
    } else if g > hi {
        let g = g.min(HORIZON_S);
        ((g - hi) / tol(hi)).max(0.0)
    } else {
        0.0
    }
}

/// The same against the exact event (no threshold margin), for reports.
fn exact_miss(got: Option<f64>, want: Option<f64>) -> f64 {
    time_miss(got, Event { at: want, earliest: want, latest: want })
}

fn force_miss(got: f64, want: f64) -> f64 {
    (got - want).abs() / (0.02 * want).max(20.0)
}

fn check(m: &Model, s: &State, p_kpa: f64) -> Result<(Prediction, f64), String> {
    let p = m.predict(s, p_kpa);
    let t = truth(m, s, p_kpa);
    let ctx = || format!("from {s:?} with {p_kpa} kPa held: {p:?} vs {t:?}");
    for (what, got, want) in [
        ("time to contact", p.time_to_contact_s, t.contact),
        ("time to release", p.time_to_release_s, t.release),
        ("time to settle", p.time_to_settle_s, t.settle),
    ] {
        if time_miss(got, want) > 1.0 {
            return Err(format!("{what}; {}", ctx()));
        }
    }
    if force_miss(p.settled_clamp_force_n, t.force_n) > 1.0 {
        return Err(format!("settled clamp force; {}", ctx()));
    }
    let exact = exact_miss(p.time_to_contact_s, t.contact.at)
        .max(exact_miss(p.time_to_release_s, t.release.at))
        .max(exact_miss(p.time_to_settle_s, t.settle.at))
        .max(force_miss(p.settled_clamp_force_n, t.force_n));
    Ok((p, exact))
}

/// Every scenario, every 10 ms: the state the estimator has then and the
/// input it holds.
#[test]
fn predictions_match_the_model_on_every_scenario() {
    let mut worst_steps = 0;
    let mut worst_exact = 0.0f64;
    let mut checked = 0;
    for sc in SCENARIOS {
        let m = Model::new(&sc.params(&ModelParams::default())).unwrap();
        let profile = sc.profile();
        let inputs: Vec<f64> = profile.samples().collect();
        let mut s = m.initial_state(inputs[0]);
        for (k, &p) in inputs.iter().enumerate() {
            if k % 10 == 0 {
                let (pred, exact) =
                    check(&m, &s, p).unwrap_or_else(|e| panic!("{} at t = {} ms: {e}", sc.name, k));
                worst_steps = worst_steps.max(pred.steps);
                worst_exact = worst_exact.max(exact);
                checked += 1;
            }
            m.tick(&mut s, p);
        }
        // The step itself: the state just before a breakpoint with the
        // new input already held.
        for &(t_b, p) in &profile.breakpoints[1..] {
            let mut s = m.initial_state(inputs[0]);
            for &q in &inputs[..first_tick_at(t_b) as usize] {
                m.tick(&mut s, q);
            }
            check(&m, &s, p).unwrap_or_else(|e| panic!("{} at the step at {t_b} s: {e}", sc.name));
        }
    }
    eprintln!(
        "{checked} instants, at most {worst_steps} look-ahead steps; worst error {worst_exact:.2} of the \
         tolerance against the exact events"
    );
}

proptest! {
    #![proptest_config(common::states::config(64))]

    /// Random states (pipe and chamber anywhere in 0–1000 kPa, the stroke
    /// anywhere in the friction band at that pressure) and random held
    /// inputs, with the defaults.
    #[test]
    fn predictions_match_the_model_from_random_states(
        p_pipe in 0.0..1000.0f64, p_c in 0.0..1000.0f64, band in 0.0..1.0f64, p in 0.0..1000.0f64,
    ) {
        let m = Model::new(&ModelParams::default()).unwrap();
        let s = state(&m, p_pipe, p_c, band);
        check(&m, &s, p).map_err(TestCaseError::fail)?;
    }

    /// Random parameter sets, states and inputs.
    #[test]
    fn predictions_match_the_model_for_random_parameters(
        params in params(), p_pipe in 0.0..1000.0f64, p_c in 0.0..1000.0f64, band in 0.0..1.0f64,
        p in 0.0..1000.0f64,
    ) {
        // A random set may be too stiff for the tick (refused at load).
        let m = Model::new(&params);
        prop_assume!(m.is_ok(), "refused at load: {:?}", m.err());
        let m = m.unwrap();
        let s = state(&m, p_pipe, p_c, band);
        // The oracle is the model at its own substep count; where that is
        // not converged itself (its result moves by more than half the
        // tolerance at 4× the substeps: very long pipes between wide
        // nozzles, where the stroke held over a substep, docs/model.md
        // §7.5, shifts the chamber's turning point by kilopascals), the
        // model is no oracle for anything to 2 %, and the case is skipped.
        let fine = Model::with_tick_and_substeps(&params, m.tick_s(), 4 * m.substeps()).unwrap();
        let (a, b) = (truth(&m, &s, p), truth(&fine, &s, p));
        let drift = exact_miss(a.contact.at, b.contact.at)
            .max(exact_miss(a.release.at, b.release.at))
            .max(exact_miss(a.settle.at, b.settle.at))
            .max(force_miss(a.force_n, b.force_n));
        prop_assume!(drift <= 0.5, "the model itself is not converged here");
        check(&m, &s, p).map_err(TestCaseError::fail)?;
    }
}

/// The worst error as a fraction of its tolerance, and the most steps,
/// over many random states and parameter sets (a survey, for tuning).
#[test]
#[ignore]
fn survey() {
    let mut seed = 0x2545_F491_4F6C_DD1Du64;
    let mut rnd = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let n: usize = std::env::var("SURVEY_N").ok().and_then(|v| v.parse().ok()).unwrap_or(300);
    let (mut worst, mut worst_at, mut steps, mut total) = (0.0f64, String::new(), 0u32, 0u64);
    for i in 0..n {
        let mut p = ModelParams::default();
        if i % 2 == 1 {
            p.threshold_kpa = 250.0 + 650.0 * rnd();
            p.contact_kpa = p.threshold_kpa * (0.05 + 0.9 * rnd());
            p.pipe_length_m = 0.5 + 29.5 * rnd();
            p.pipe_diameter_mm = 6.0 + 10.0 * rnd();
            p.nozzle1_area_mm2 = 1.0 + 49.0 * rnd();
            p.nozzle2_area_mm2 = 1.0 + 49.0 * rnd();
            p.hysteresis_kpa = 150.0 * rnd();
            p.brake_stiffness_kn_per_m = 2000.0 * rnd();
        }
        let m = Model::new(&p).unwrap();
        let s = state(&m, 1000.0 * rnd(), 1000.0 * rnd(), rnd());
        let input = 1000.0 * rnd();
        let pr = m.predict(&s, input);
        let t = truth(&m, &s, input);
        steps = steps.max(pr.steps);
        total += u64::from(pr.steps);
        let r = time_miss(pr.time_to_contact_s, t.contact)
            .max(time_miss(pr.time_to_release_s, t.release))
            .max(time_miss(pr.time_to_settle_s, t.settle))
            .max(force_miss(pr.settled_clamp_force_n, t.force_n));
        if r > worst {
            worst = r;
            worst_at = format!("{i}: {s:?} {input} {pr:?} {t:?}");
        }
    }
    eprintln!(
        "worst {worst:.3} of the tolerance at {worst_at}\nsteps: at most {steps}, mean {}",
        total / n.max(1) as u64
    );
}

/// EPBE_Prediction as the engine sends it: every 10 ms with counter and
/// CRC, all ones before the first input, then the look-ahead of the
/// channel's state with the held input, rounded to 4 ms and 8 N.
#[test]
fn the_engine_sends_the_prediction_of_its_state() {
    use epb_estimator::can::codec::crc8_j1850;
    use epb_estimator::config::Config;
    use epb_estimator::plan::Plan;
    use epb_estimator::service::engine::{Engine, LoopHealth};

    let cfg = Config::load_with_env(None, std::iter::empty()).expect("bundled config");
    let mut engine = Engine::new(Plan::compile(&cfg).expect("bundled plan"));
    let (msg, sig) =
        engine.plan().channels[0].prediction.clone().expect("EPBE_Prediction in the bundled DBC");
    assert_eq!((msg.id, msg.extended, msg.len, msg.period_ticks), (0x0CFF_3480, true, 8, 10));
    let model = engine.plan().channels[0].model.clone();
    let mut sent = Vec::new();
    let mut counter = 0;
    for k in 0..3000u64 {
        if (5..).step_by(10).take_while(|&t| t <= k).last() == Some(k) {
            let p = if k < 500 { 850.0 } else { 50.0 };
            let mut data = [0u8; 64];
            let n = engine.plan().channels[0].input_frame(p, counter, &mut data);
            counter += 1;
            engine.offer(0, &data[..n]).expect("a good frame");
        }
        // One channel: never short of budget, so on its schedule from the
        // first input's tick (tick 0 before it).
        let due = if k < 5 { k % 10 == 0 } else { (k - 5) % 10 == 0 };
        let expected = engine.predict(0);
        engine.step(LoopHealth::default(), &mut |_, f| {
            if f.id == 0x0CFF_3480 {
                sent.push((k, f.data, expected));
            }
        });
        assert_eq!(due, sent.last().is_some_and(|s| s.0 == k), "tick {k}");
    }
    assert!(sent.len() >= 299);
    let mut previous_counter = None;
    for (k, data, expected) in &sent {
        assert_eq!(data[7], crc8_j1850(&data[..7]), "tick {k}: CRC");
        let c = sig.time_to_contact.signal.extract_raw(data);
        let counter = msg.counter.as_ref().expect("a counter").extract_raw(data);
        if let Some(p) = previous_counter {
            assert_eq!(counter, (p + 1) % 16, "tick {k}: counter");
        }
        previous_counter = Some(counter);
        let Some(e) = expected else {
            // Before the first input: nothing to predict from.
            assert_eq!(c, 0xFFF, "tick {k}");
            assert_eq!(sig.settled_clamp_force.signal.extract_raw(data), 0xFFF, "tick {k}");
            continue;
        };
        let time = |s: &epb_estimator::can::inbound::Scaled, t: Option<f64>| match t {
            None => assert_eq!(s.signal.extract_raw(data), 0xFFF, "tick {k}: {}", s.signal.name()),
            Some(t) => assert!((s.decode(data) - t * 1e3).abs() <= 2.0, "tick {k}: {}", s.signal.name()),
        };
        time(&sig.time_to_contact, e.time_to_contact_s);
        time(&sig.time_to_release, e.time_to_release_s);
        time(&sig.time_to_settle, e.time_to_settle_s);
        assert!((sig.settled_clamp_force.decode(data) - e.settled_clamp_force_n).abs() <= 4.0, "tick {k}");
    }
    // After the release step, the frame says what the model then does.
    let (_, data, _) = sent.iter().find(|s| s.0 >= 600).expect("a frame after the step");
    let force = sig.settled_clamp_force.decode(data);
    let settled = model.estimate(&{
        let mut s = model.initial_state(50.0);
        s.x_m = epb_estimator::model::piston::x_release(model.derived(), 50e3).0;
        s
    });
    assert!((force - settled.clamp_force_n).abs() <= 20.0, "{force} vs {}", settled.clamp_force_n);
}

/// With 16 channels, the look-aheads are spread over the ticks of the
/// period: no tick computes more than two.
#[test]
fn sixteen_channels_spread_their_predictions_over_the_period() {
    use epb_estimator::config::Config;
    use epb_estimator::plan::Plan;
    use epb_estimator::service::engine::{Engine, LoopHealth};

    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sixteen-channels.toml");
    let cfg = Config::load_with_env(Some(&path), std::iter::empty()).expect("config/sixteen-channels.toml");
    let mut engine = Engine::new(Plan::compile(&cfg).expect("plan"));
    assert_eq!(engine.plan().channels.len(), 16);
    let mut per_tick = std::collections::BTreeMap::<u64, usize>::new();
    for k in 0..200u64 {
        if k % 10 == 0 {
            for ch in 0..16 {
                let mut data = [0u8; 64];
                let n = engine.plan().channels[ch].input_frame(300.0, k / 10, &mut data);
                engine.offer(ch, &data[..n]).expect("a good frame");
            }
        }
        engine.step(LoopHealth::default(), &mut |_, f| {
            if f.id & !0xFF == 0x0CFF_3400 {
                *per_tick.entry(k).or_default() += 1;
            }
        });
    }
    assert_eq!(per_tick.values().sum::<usize>(), 16 * 20);
    assert!(per_tick.values().all(|&n| n <= 2), "{per_tick:?}");
}

/// Sixteen channels all in motion at once (the stiffest documented set,
/// stepping 850 <-> 0 kPa): no tick takes more look-ahead steps than its
/// budget, a look-ahead that does not fit is put off and counted, and every
/// channel still gets one EPBE_Prediction per period on average, none more
/// than a few ticks late.
#[test]
fn the_tick_budget_bounds_the_lookahead_and_loses_no_prediction() {
    use epb_estimator::config::Config;
    use epb_estimator::model::predict::MAX_STEPS;
    use epb_estimator::plan::Plan;
    use epb_estimator::service::engine::{Engine, LoopHealth, TICK_LOOKAHEAD_STEPS};

    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sixteen-channels.toml");
    let mut cfg =
        Config::load_with_env(Some(&path), std::iter::empty()).expect("config/sixteen-channels.toml");
    // The stiffest documented set (benches/tick.rs): the longest look-aheads.
    for c in &mut cfg.channels {
        c.model.pipe_length_m = 0.5;
        c.model.pipe_diameter_mm = 6.0;
        c.model.nozzle1_area_mm2 = 50.0;
        c.model.nozzle2_area_mm2 = 50.0;
    }
    let mut engine = Engine::new(Plan::compile(&cfg).expect("plan"));
    let n = engine.plan().channels.len();
    assert!(
        TICK_LOOKAHEAD_STEPS >= MAX_STEPS.max(epb_estimator::model::inverse::COMMAND_MAX_STEPS),
        "the first look-ahead of a tick must always fit"
    );
    let mut frames = vec![Vec::new(); n];
    let ticks = 4000u64;
    for k in 0..ticks {
        if k % 10 == 0 {
            // Each channel its own phase, so that they move at different times too.
            for ch in 0..n {
                let p = if ((k + 37 * ch as u64) / 500).is_multiple_of(2) { 850.0 } else { 0.0 };
                let mut data = [0u8; 64];
                let len = engine.plan().channels[ch].input_frame(p, k / 10, &mut data);
                engine.offer(ch, &data[..len]).expect("a good frame");
            }
        }
        engine.step(LoopHealth::default(), &mut |ch, f| {
            if f.id & !0xFF == 0x0CFF_3400 {
                frames[ch].push(k);
            }
        });
    }
    eprintln!(
        "16 channels in motion: at most {} look-ahead steps in a tick (budget {TICK_LOOKAHEAD_STEPS}), \
         {} look-aheads put off",
        engine.lookahead_steps_max(),
        engine.lookahead_deferred()
    );
    assert!(engine.lookahead_steps_max() <= TICK_LOOKAHEAD_STEPS);
    let frames_overloaded = overload(&cfg);
    for (ch, f) in frames_overloaded.iter().enumerate() {
        let worst_gap = f.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0);
        assert!(
            f.len() > 100 && worst_gap <= 40,
            "overloaded, channel {ch}: {} frames, worst gap {worst_gap}",
            f.len()
        );
    }
    for (ch, f) in frames.iter().enumerate() {
        let expected = (ticks / 10) as usize;
        assert!(f.len() + 1 >= expected, "channel {ch}: {} of {expected} predictions", f.len());
        let worst_gap = f.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0);
        assert!(worst_gap <= 15, "channel {ch}: {worst_gap} ticks between two predictions");
    }
}

/// The same sixteen channels with EPBE_Prediction every 2 ms: more
/// look-ahead than any tick's budget holds. The budget still bounds every
/// tick, the look-aheads put off are counted, and every channel still gets
/// its turn (the frames each channel sent, by tick).
fn overload(cfg: &epb_estimator::config::Config) -> Vec<Vec<u64>> {
    use epb_estimator::plan::Plan;
    use epb_estimator::service::engine::{Engine, LoopHealth, TICK_LOOKAHEAD_STEPS};
    let mut cfg = cfg.clone();
    for c in &mut cfg.channels {
        c.section.prediction_period_ms = Some(2);
    }
    let mut engine = Engine::new(Plan::compile(&cfg).expect("plan"));
    let n = engine.plan().channels.len();
    let mut frames = vec![Vec::new(); n];
    for k in 0..4000u64 {
        if k % 10 == 0 {
            for ch in 0..n {
                let p = if (k / 500).is_multiple_of(2) { 850.0 } else { 0.0 };
                let mut data = [0u8; 64];
                let len = engine.plan().channels[ch].input_frame(p, k / 10, &mut data);
                engine.offer(ch, &data[..len]).expect("a good frame");
            }
        }
        engine.step(LoopHealth::default(), &mut |ch, f| {
            if f.id & !0xFF == 0x0CFF_3400 {
                frames[ch].push(k);
            }
        });
    }
    eprintln!(
        "overloaded (every 2 ms, in step): at most {} look-ahead steps in a tick, {} put off",
        engine.lookahead_steps_max(),
        engine.lookahead_deferred()
    );
    assert!(engine.lookahead_steps_max() <= TICK_LOOKAHEAD_STEPS);
    assert!(engine.lookahead_deferred() > 0, "the overload must put some look-aheads off");
    frames
}
