//! `simulate --controller graduated` (docs/predictions.md): both controllers
//! close the loop on the model and end within 2 % of the target; the
//! predictive one, which vents or fills at the full rate and holds when the
//! look-ahead says the lag would otherwise carry the force past the band,
//! gets there no later than the baseline's single step, and does not leave
//! the band once it has switched.

use epb_estimator::model::inverse::Reach;
use epb_estimator::model::{Model, ModelParams};
use epb_estimator::service::controller::{REQUEST_AT_S, compare};

mod common;

#[test]
fn both_controllers_settle_at_the_target_and_the_predictive_one_is_not_slower() {
    let model = Model::new(&ModelParams::default()).unwrap();
    let f_max = model.max_clamp_force_n();
    for (from_kpa, target) in
        [(850.0, 1000.0), (850.0, 2000.0), (850.0, 5000.0), (0.0, 1000.0), (0.0, 4000.0), (100.0, 500.0)]
    {
        let [baseline, predictive] = compare(&model, target, from_kpa, 850.0, 10);
        assert_eq!(baseline.reach, Reach::InReach);
        for r in [&baseline, &predictive] {
            let end = r.trace.last().unwrap().3;
            assert!(
                (end - target).abs() <= 0.02 * target,
                "{} from {from_kpa} kPa to {target} N ends at {end:.1} N",
                r.name
            );
            // The band is left for good at most by the band itself.
            assert!(r.overshoot_n <= 0.02 * target + 1e-9, "{}: overshoot {:.1} N", r.name, r.overshoot_n);
        }
        let (tb, tp) = (baseline.time_to_target_s.unwrap(), predictive.time_to_target_s.unwrap());
        eprintln!(
            "from {from_kpa} kPa to {target} N (max {f_max:.0} N): baseline {:.0} ms, predictive {:.0} ms, \
             overshoot {:.0} N / {:.0} N",
            tb * 1e3,
            tp * 1e3,
            baseline.overshoot_n,
            predictive.overshoot_n
        );
        assert!(tp <= tb + 1e-9, "from {from_kpa} kPa to {target} N: predictive {tp} s, baseline {tb} s");
        assert!(predictive.switched_at_s.is_some_and(|t| t >= REQUEST_AT_S));
    }
}

#[test]
fn a_request_above_the_maximum_is_clamped_and_flagged() {
    let model = Model::new(&ModelParams::default()).unwrap();
    let f_max = model.max_clamp_force_n();
    let [baseline, _] = compare(&model, f_max * 1.5, 850.0, 850.0, 10);
    assert_eq!(baseline.reach, Reach::AboveMaximum);
    assert!((baseline.target_n - f_max).abs() < 1e-6);
    assert_eq!(baseline.hold_kpa, 0.0);
}

#[test]
fn the_command_line_reports_both_and_refuses_a_bad_force() {
    let out = common::binary()
        .args(["simulate", "--controller", "graduated", "--target-force", "2000"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.starts_with("baseline: hold ") && text.contains("\npredictive: hold "), "{text}");
    let out = common::binary()
        .args(["simulate", "--controller", "graduated", "--target-force=-5"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--target-force") && err.lines().count() == 1, "{err}");
}
