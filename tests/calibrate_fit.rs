//! The calibration core (docs/calibration.md): logs of two manoeuvres
//! from a truck whose parameters the fit is not given, generated with the
//! real model and 2 kPa of Gaussian noise on the measured pressure every
//! 10 ms; the fit from the defaults predicts a third, different manoeuvre
//! within 5 kPa RMS and 15 kPa worst case. Also: the excitation error,
//! robustness to outlier samples, and the TOML fragment read back.

use std::time::Instant;

use epb_estimator::calibrate::{self, FitReport, Manoeuvre, residuals::predict_all};
use epb_estimator::model::profile::Profile;
use epb_estimator::model::{Model, ModelParams};

/// xorshift64* and Box–Muller: reproducible noise without a dependency.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

/// A log of `profile` on `truck`: the measured chamber pressure every
/// 10 ms with `noise_kpa` of Gaussian noise, and the noise-free truth at
/// the same ticks.
fn log(
    name: &str,
    truck: &ModelParams,
    profile: &Profile,
    noise_kpa: f64,
    rng: &mut Rng,
) -> (Manoeuvre, Vec<f64>) {
    let epb_kpa: Vec<f64> = profile.samples().collect();
    let model = Model::new(truck).expect("a valid truck");
    let blank = Manoeuvre {
        name: name.into(),
        epb_kpa: epb_kpa.clone(),
        measured_kpa: vec![None; epb_kpa.len()],
        ..Manoeuvre::default()
    };
    let truth = predict_all(&model, &blank);
    let mut measured_kpa = vec![None; epb_kpa.len()];
    let mut truth_at = Vec::new();
    for k in (0..epb_kpa.len()).step_by(10) {
        measured_kpa[k] = Some(truth[k] + noise_kpa * rng.gauss());
        truth_at.push(truth[k]);
    }
    (Manoeuvre { name: name.into(), epb_kpa, measured_kpa, ..Manoeuvre::default() }, truth_at)
}

fn profile(breakpoints: &[(f64, f64)], end_s: f64) -> Profile {
    Profile { breakpoints: breakpoints.to_vec(), end_s }
}

/// Release to 50 kPa and re-apply: crosses threshold and contact both ways.
fn release_and_reapply() -> Profile {
    profile(&[(0.0, 850.0), (0.5, 50.0), (5.0, 700.0)], 10.0)
}

/// Two steps down: a stop in the free stroke, then on to the pads.
fn two_step() -> Profile {
    profile(&[(0.0, 850.0), (0.5, 550.0), (4.0, 50.0)], 8.0)
}

/// The manoeuvre to predict: a slow staircase down and up again, never
/// seen by the fit.
fn staircase() -> Profile {
    let mut b = vec![(0.0, 850.0)];
    for (i, p) in [700.0, 600.0, 500.0, 420.0, 300.0, 150.0, 350.0, 550.0, 800.0].iter().enumerate() {
        b.push((0.5 + 1.2 * i as f64, *p));
    }
    profile(&b, 12.0)
}

/// A partial cycle: down into the free stroke and back.
fn partial_cycle() -> Profile {
    profile(&[(0.0, 850.0), (0.5, 450.0), (3.0, 850.0)], 6.0)
}

fn truck(th: f64, ct: f64, h: f64, a1: f64, a2: f64) -> ModelParams {
    let p = ModelParams {
        threshold_kpa: th,
        contact_kpa: ct,
        hysteresis_kpa: h,
        nozzle1_area_mm2: a1,
        nozzle2_area_mm2: a2,
        ..ModelParams::default()
    };
    p.validate().expect("a valid truck");
    p
}

/// Residual statistics of `params` against the truth and the noisy log.
fn predict(params: &ModelParams, m: &Manoeuvre, truth: &[f64]) -> ((f64, f64), (f64, f64)) {
    let est = predict_all(&Model::new(params).unwrap(), m);
    let est: Vec<f64> = m.measured_kpa.iter().zip(&est).filter_map(|(y, e)| y.map(|_| *e)).collect();
    let stats = |r: Vec<f64>| {
        let rms = (r.iter().map(|r| r * r).sum::<f64>() / r.len() as f64).sqrt();
        (rms, r.iter().fold(0.0f64, |a, r| a.max(r.abs())))
    };
    let measured: Vec<f64> = m.measured_kpa.iter().flatten().copied().collect();
    (
        stats(est.iter().zip(truth).map(|(e, t)| e - t).collect()),
        stats(est.iter().zip(&measured).map(|(e, y)| e - y).collect()),
    )
}

/// Fits the default keys from the defaults to two logs of `truck` and
/// checks the prediction of `third`.
fn fit_and_predict(label: &str, truck: &ModelParams, seed: u64, third: &Profile) -> FitReport {
    let mut rng = Rng(seed);
    let (a, _) = log("release-reapply", truck, &release_and_reapply(), 2.0, &mut rng);
    let (b, _) = log("two-step", truck, &two_step(), 2.0, &mut rng);
    let started = Instant::now();
    let mut last = None;
    let report = calibrate::fit(&ModelParams::default(), &calibrate::default_fit_keys(), &[a, b], &mut |p| {
        last = Some(p)
    })
    .expect("the fit runs");
    let took = started.elapsed();
    println!("{label}: fit took {:.1} s\n{report}", took.as_secs_f64());
    assert!(last.is_some_and(|p| p.iteration > 0), "progress was reported");
    let (c, truth) = log("third", truck, third, 2.0, &mut rng);
    let ((rms_t, max_t), (rms_m, max_m)) = predict(&report.params, &c, &truth);
    println!(
        "{label}: third manoeuvre against truth RMS {rms_t:.2} max {max_t:.2} kPa; against the noisy \
         log RMS {rms_m:.2} max {max_m:.2} kPa"
    );
    assert!(rms_t < 5.0 && max_t < 15.0, "{label}: prediction vs truth RMS {rms_t:.2}, max {max_t:.2} kPa");
    // The measurement adds 2 kPa RMS and up to about 4σ at some sample.
    assert!(rms_m < 5.5 && max_m < 23.0, "{label}: prediction vs log RMS {rms_m:.2}, max {max_m:.2} kPa");
    report
}

#[test]
fn fitted_parameters_predict_a_third_manoeuvre() {
    let truck = truck(560.0, 430.0, 95.0, 7.0, 13.0);
    let report = fit_and_predict("truck A", &truck, 0x5eed_0001, &staircase());
    assert!(report.after.overall.rms_kpa < 3.0, "{report}");
    assert!(report.before.overall.rms_kpa > report.after.overall.rms_kpa);
    for k in &report.fitted {
        let truth = truck.get(&k.key).unwrap();
        println!("{}: fitted {} ± {:?}, truth {truth}", k.key, k.value, k.sigma);
    }
    assert!((report.params.threshold_kpa - 560.0).abs() < 10.0, "{report}");
    assert!((report.params.contact_kpa - 430.0).abs() < 15.0, "{report}");
}

#[test]
fn a_second_truck_far_from_the_defaults() {
    let truck = truck(630.0, 300.0, 30.0, 20.0, 4.5);
    fit_and_predict("truck B", &truck, 0x5eed_0002, &partial_cycle());
}

#[test]
fn too_little_excitation_is_a_clear_error() {
    let mut rng = Rng(3);
    let truck = truck(560.0, 430.0, 95.0, 7.0, 13.0);
    // Down to 450 kPa and back: never below the contact pressure.
    let (m, _) = log("partial", &truck, &partial_cycle(), 2.0, &mut rng);
    let e = calibrate::fit(&ModelParams::default(), &calibrate::default_fit_keys(), &[m], &mut |_| {})
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "no release below contact_kpa = 400 kPa in any log (the lowest measured pressure is 448 kPa): \
         contact_kpa cannot be fitted"
    );
    assert_eq!(epb_estimator::error::CliError::from(e).status, 65);
}

#[test]
fn outlier_samples_do_not_pull_the_fit() {
    let truck = truck(540.0, 410.0, 60.0, 9.0, 12.0);
    let mut rng = Rng(0x0071_1e25);
    let (mut a, _) = log("release-reapply", &truck, &release_and_reapply(), 2.0, &mut rng);
    let (b, _) = log("two-step", &truck, &two_step(), 2.0, &mut rng);
    // Eight samples 200 kPa off, in the transients where they pull hardest.
    for (n, k) in [520, 600, 700, 900, 1300, 5100, 5300, 6000].iter().enumerate() {
        let v = a.measured_kpa[*k].as_mut().unwrap();
        *v += if n % 2 == 0 { 200.0 } else { -200.0 };
    }
    let report =
        calibrate::fit(&ModelParams::default(), &calibrate::default_fit_keys(), &[a, b], &mut |_| {})
            .unwrap();
    println!("{report}");
    let (c, truth) = log("third", &truck, &staircase(), 2.0, &mut rng);
    let ((rms, max), _) = predict(&report.params, &c, &truth);
    assert!(rms < 5.0 && max < 15.0, "RMS {rms:.2}, max {max:.2} kPa\n{report}");
    assert!(report.outliers >= 8, "{report}");
}

#[test]
fn the_toml_fragment_reads_back_as_the_fitted_model() {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Config {
        model: ModelParams,
    }
    // The pipe is held, not fitted: the fragment carries it too.
    let truck = ModelParams { pipe_length_m: 6.5, ..truck(520.0, 380.0, 70.0, 10.0, 11.0) };
    let base = ModelParams { pipe_length_m: 6.5, ..ModelParams::default() };
    let mut rng = Rng(11);
    let (a, _) = log("release-reapply", &truck, &release_and_reapply(), 2.0, &mut rng);
    let (b, _) = log("two-step", &truck, &two_step(), 2.0, &mut rng);
    // Three keys keep the test quick; the fragment carries any set.
    let keys: Vec<String> = ["threshold_kpa", "contact_kpa", "nozzle2_area_mm2"].map(String::from).to_vec();
    let report = calibrate::fit(&base, &keys, &[a, b], &mut |_| {}).unwrap();
    let fragment = report.toml_fragment();
    println!("{fragment}");
    let parsed: Config = toml::from_str(&fragment).expect("the fragment parses");
    assert_eq!(parsed.model, report.params);
    assert!(fragment.contains("[model]") && fragment.contains("pipe_length_m = 6.5"));
    assert!(fragment.lines().next().unwrap().starts_with('#'));
}

#[test]
fn keys_the_logs_cannot_separate_or_do_not_show_are_warned_about() {
    let truck = truck(560.0, 430.0, 95.0, 7.0, 13.0);
    let mut rng = Rng(31);
    let (a, _) = log("release-reapply", &truck, &release_and_reapply(), 2.0, &mut rng);
    // Cd multiplies both areas: the logs fix Cd·A₁ and Cd·A₂, not three keys.
    let keys: Vec<String> =
        ["nozzle1_area_mm2", "nozzle2_area_mm2", "discharge_coefficient"].map(String::from).to_vec();
    let report = calibrate::fit(&truck, &keys, std::slice::from_ref(&a), &mut |_| {}).unwrap();
    println!("{report}");
    assert!(
        report.warnings.iter().any(|w| w.contains("correlated") || w.contains("near singular")),
        "{report}"
    );
    // The foundation brake acts only below the contact pressure, which a
    // stop at 470 kPa never reaches.
    let (b, _) = log("stop", &truck, &profile(&[(0.0, 850.0), (0.5, 470.0)], 5.0), 2.0, &mut rng);
    let keys: Vec<String> = ["threshold_kpa", "brake_stiffness_kn_per_m"].map(String::from).to_vec();
    let report = calibrate::fit(&truck, &keys, &[b], &mut |_| {}).unwrap();
    println!("{report}");
    let stiffness = &report.fitted[1];
    assert!(stiffness.sigma.is_none() && stiffness.sensitivity_kpa < 0.2, "{report}");
    assert_eq!(stiffness.value, truck.brake_stiffness_kn_per_m, "it keeps its starting value");
    assert!(
        report.warnings.iter().any(|w| w.starts_with("brake_stiffness_kn_per_m: not identifiable")),
        "{report}"
    );
    assert!((report.params.threshold_kpa - 560.0).abs() < 5.0, "{report}");
}

#[test]
fn residuals_of_the_true_truck_are_the_measurement_noise() {
    let truck = truck(560.0, 430.0, 95.0, 7.0, 13.0);
    let mut rng = Rng(21);
    let (a, _) = log("release-reapply", &truck, &release_and_reapply(), 2.0, &mut rng);
    let (b, _) = log("staircase", &truck, &staircase(), 2.0, &mut rng);
    let report = calibrate::residual_report(&truck, &[a.clone(), b.clone()]);
    println!("{report}");
    assert_eq!(report.overall.count, a.measured_count() + b.measured_count());
    assert!((report.overall.rms_kpa - 2.0).abs() < 0.2, "{report}");
    assert!(report.overall.max_abs_kpa < 10.0, "{report}");
    let text = report.to_string();
    assert!(text.contains("release-reapply") && text.contains("staircase") && text.contains("overall"));
    // The defaults do not describe this truck.
    assert!(calibrate::residual_report(&ModelParams::default(), &[a]).overall.rms_kpa > 10.0);
}

#[test]
fn the_plot_draws_measured_against_estimated_before_and_after() {
    let truck = truck(560.0, 430.0, 95.0, 7.0, 13.0);
    let mut rng = Rng(22);
    let (a, _) = log("release-reapply", &truck, &release_and_reapply(), 2.0, &mut rng);
    let (b, _) = log("two-step", &truck, &two_step(), 2.0, &mut rng);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("calibrate.svg");
    calibrate::write_plot(&path, &[a, b], &ModelParams::default(), &truck).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    for text in [
        "<svg",
        "release-reapply: RMS error",
        "two-step: RMS error",
        "chamber pressure (kPa gauge)",
        "time (s)",
        "measured",
        "model, before (RMS",
        "model, after (RMS 2.0 kPa)",
        "threshold 560 kPa (fitted)",
        "contact 430 kPa (fitted)",
    ] {
        assert!(svg.contains(text), "the plot lacks `{text}`");
    }
    // A missing folder is made; one that cannot be (a file in the way) is
    // an error that names the plot.
    let nested = dir.path().join("no/such/dir.svg");
    calibrate::write_plot(&nested, &[], &truck, &truck).unwrap();
    assert!(nested.is_file());
    let e = calibrate::write_plot(&nested.join("x.svg"), &[], &truck, &truck).unwrap_err();
    assert!(e.contains("no/such/dir.svg/x.svg") && !e.contains('\n'), "{e}");
}

/// Training manoeuvres of random levels and timing: a release to a low
/// pressure and a re-apply, and two steps down.
fn random_training(rng: &mut Rng) -> (Profile, Profile) {
    let supply = 750.0 + 150.0 * rng.uniform();
    let low = 100.0 * rng.uniform();
    let t1 = 0.3 + 0.5 * rng.uniform();
    let t2 = t1 + 3.0 + 2.0 * rng.uniform();
    let a = profile(&[(0.0, supply), (t1, low), (t2, 600.0 + 300.0 * rng.uniform())], t2 + 4.0);
    let mid = 450.0 + 150.0 * rng.uniform();
    let b = profile(&[(0.0, supply), (t1, mid), (t1 + 3.0, low)], t1 + 7.0);
    (a, b)
}

/// A robustness sweep over random hidden trucks (thresholds 400–650,
/// contact 250–550 below them, hysteresis 0–150, nozzle areas 3–30 mm²),
/// each fitted from the defaults and checked on manoeuvres it did not
/// see. Slow: `cargo test --release --test calibrate_fit -- --ignored --nocapture`;
/// `SWEEP_TRUCKS=N` sets the number, `SWEEP_SEED` the first seed,
/// `SWEEP_PROFILES=1` draws the training manoeuvres at random too, and
/// `SWEEP_PIPE=1` gives each truck a pipe length of 3–12 m that the fit
/// does not know, `SWEEP_FIT_PIPE=1` fits it too, `SWEEP_BASE=1` starts
/// from a random configuration rather than the defaults, and
/// `SWEEP_NOISE_MKPA` sets the noise (mkPa, default 2000).
#[test]
#[ignore]
fn sweep_random_trucks() {
    let env = |k: &str, d: u64| std::env::var(k).ok().and_then(|s| s.parse().ok()).unwrap_or(d);
    let (n, seed0) = (env("SWEEP_TRUCKS", 10) as usize, env("SWEEP_SEED", 1));
    let (random_profiles, random_pipe) = (env("SWEEP_PROFILES", 0) == 1, env("SWEEP_PIPE", 0) == 1);
    let random_base = env("SWEEP_BASE", 0) == 1;
    let noise = env("SWEEP_NOISE_MKPA", 2000) as f64 * 1e-3;
    let mut keys = calibrate::default_fit_keys();
    if env("SWEEP_FIT_PIPE", 0) == 1 {
        keys.push("pipe_length_m".into());
    }
    let mut failures = 0;
    let mut times = Vec::new();
    for i in 0..n {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15 ^ (seed0 + i as u64).wrapping_mul(0x1234_5678_9abc_def1));
        let th = 400.0 + 250.0 * rng.uniform();
        let ct = (250.0 + (th - 30.0 - 250.0).min(300.0) * rng.uniform()).min(th - 30.0);
        let h = 150.0 * rng.uniform();
        let a1 = (3f64.ln() + (30f64 / 3.0).ln() * rng.uniform()).exp();
        let a2 = (3f64.ln() + (30f64 / 3.0).ln() * rng.uniform()).exp();
        let mut truck = truck(th, ct, h, a1, a2);
        if random_pipe {
            truck.pipe_length_m = 3.0 + 9.0 * rng.uniform();
        }
        let (pa, pb) =
            if random_profiles { random_training(&mut rng) } else { (release_and_reapply(), two_step()) };
        let (a, _) = log("release-reapply", &truck, &pa, noise, &mut rng);
        let (b, _) = log("two-step", &truck, &pb, noise, &mut rng);
        let base = if random_base {
            let th = 400.0 + 250.0 * rng.uniform();
            let ct = 250.0 + (th - 300.0) * rng.uniform();
            let area = |rng: &mut Rng| (3f64.ln() + (30f64 / 3.0).ln() * rng.uniform()).exp();
            self::truck(th, ct, 150.0 * rng.uniform(), area(&mut rng), area(&mut rng))
        } else {
            ModelParams::default()
        };
        let started = Instant::now();
        let verbose = env("SWEEP_VERBOSE", 0) == 1;
        let report = calibrate::fit(&base, &keys, &[a, b], &mut |p| {
            if verbose {
                println!("  {p}");
            }
        });
        let took = started.elapsed().as_secs_f64();
        times.push(took);
        let Ok(report) = report else {
            println!("truck {i}: {th:.0}/{ct:.0}/{h:.0}/{a1:.1}/{a2:.1}: {}", report.unwrap_err());
            failures += 1;
            continue;
        };
        if verbose {
            println!("{report}");
        }
        let mut worst: (f64, f64) = (0.0, 0.0);
        for third in [staircase(), partial_cycle(), release_and_reapply()] {
            let (c, truth) = log("third", &truck, &third, noise, &mut rng);
            let ((rms, max), _) = predict(&report.params, &c, &truth);
            worst = (worst.0.max(rms), worst.1.max(max));
        }
        let ok = worst.0 < 5.0 && worst.1 < 15.0;
        failures += usize::from(!ok);
        let p = &report.params;
        println!(
            "truck {i}: truth {th:.0}/{ct:.0}/{h:.0}/{a1:.2}/{a2:.2} pipe {:.1} m, fitted \
             {:.0}/{:.0}/{:.0}/{:.2}/{:.2} pipe {:.1} m after {:.2} kPa, predict RMS {:.2} max {:.2} kPa, {took:.1} s {}",
            truck.pipe_length_m,
            p.threshold_kpa,
            p.contact_kpa,
            p.hysteresis_kpa,
            p.nozzle1_area_mm2,
            p.nozzle2_area_mm2,
            p.pipe_length_m,
            report.after.overall.rms_kpa,
            worst.0,
            worst.1,
            if ok { "ok" } else { "FAIL" }
        );
    }
    times.sort_by(f64::total_cmp);
    println!("{failures} of {n} failed; median fit {:.1} s, slowest {:.1} s", times[n / 2], times[n - 1]);
    assert_eq!(failures, 0);
}

/// The residuals of the true truck through the whole log path (synthetic
/// candump log → replay engine → manoeuvre → residual report), at the
/// plan's `[rt] period_us` and across an input gap longer than
/// `lost_after_ms` during which the EPB vents: the prediction steps as the
/// engine does (its period; no estimate while the input is lost; from rest
/// at the input that returns), so the residuals stay at the measurement
/// noise. Stepping at 1 ms whatever the period, or carrying the model
/// through the gap on the stale input, gives residuals of tens of kPa.
#[test]
fn calibrate_predicts_at_the_plans_period_and_restarts_after_input_lost() {
    use epb_estimator::config::Config;
    use epb_estimator::plan::Plan;
    use epb_estimator::service::calibrate::{Measured, load_manoeuvres};
    use epb_estimator::service::replay::Interfaces;
    use epb_estimator::synth::{SynthOptions, synth_log};

    let truck = truck(560.0, 430.0, 95.0, 7.0, 13.0);
    // Release to 850 kPa; no input from 3.5 s to 7 s (lost after 4.5 s:
    // lost_after_ms = 1 s); the EPB vents to 50 kPa at 5 s, unseen; input
    // returns at 7 s; release again at 8 s. (A vent while the input is only
    // stale would be followed by no estimator: it holds the last input.)
    let profile = profile(&[(0.0, 0.0), (0.5, 850.0), (5.0, 50.0), (8.0, 850.0)], 11.0);
    let dir = tempfile::tempdir().expect("temp dir");
    for period_us in [1000u32, 500] {
        let cfg_path = dir.path().join(format!("p{period_us}.toml"));
        std::fs::write(
            &cfg_path,
            format!(
                "[can]\ndbc = [\"{}/dbc/epb-estimator.dbc\"]\n[rt]\nperiod_us = {period_us}\n",
                env!("CARGO_MANIFEST_DIR")
            ),
        )
        .expect("write config");
        let cfg = Config::load_with_env(Some(&cfg_path), std::iter::empty()).expect("config");
        let plan = Plan::compile(&cfg).expect("plan");
        let opts = SynthOptions {
            other_fps: 0,
            measured: Some((truck.clone(), 0.5)),
            gaps: vec![(3.5, 3.5)],
            ..SynthOptions::default()
        };
        let log = synth_log(&plan.database, &profile, &opts).expect("synthetic log");
        let log_path = dir.path().join(format!("p{period_us}.log"));
        std::fs::write(&log_path, log).expect("write log");
        let measured = Measured::lookup(&plan, "EPB_TestRig.TR_ChamberPressure").expect("measured signal");
        let data = load_manoeuvres(&plan, &measured, &[log_path], &Interfaces::same("can0"), false)
            .expect("manoeuvre");
        let m = &data[0];
        assert_eq!(m.tick_s, f64::from(period_us) * 1e-6);
        assert!(m.estimating.iter().any(|on| !on), "the gap made the input lost");
        let report = calibrate::residual_report(&truck, &data);
        println!("period {period_us} us: {report}");
        assert!(report.overall.count > 700, "{report}");
        assert!(report.overall.rms_kpa < 1.5, "period {period_us} us: {report}");
        assert!(report.overall.max_abs_kpa < 8.0, "period {period_us} us: {report}");
    }
}
