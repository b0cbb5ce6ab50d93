//! The piston: quasi-static force balance (thesis eq. 3.16–3.24, inertia
//! neglected), the seal-friction play operator and the piston phase
//! (docs/model.md §5; the compliance for the chamber, §6.3).

use super::params::Derived;

/// Stroke tolerance of the phase boundaries (docs/model.md §5.5): 0.01 mm.
const PHASE_TOL_M: f64 = 1e-5;

/// The release-branch position x_rel(pg) (m) and its slope −dx/dp (m/Pa)
/// at gauge chamber pressure `pg_pa` (docs/model.md §5.2).
#[inline]
pub fn x_release(d: &Derived, pg_pa: f64) -> (f64, f64) {
    let f_a = pg_pa * d.area_piston_m2;
    if f_a >= d.f_kpl_n {
        return (0.0, 0.0); // Released: the air holds the spring fully back.
    }
    let x1 = (d.f_kpl_n - f_a) / d.k_p;
    if x1 <= d.x_ct_m {
        return (x1, d.area_piston_m2 / d.k_p); // free stroke: spring alone
    }
    // Pads in contact: spring against spring plus foundation brake.
    let x2 = (d.f_kpl_n - f_a + d.k_fb * d.x_ct_m) / (d.k_p + d.k_fb);
    if x2 >= d.x_max_m { (d.x_max_m, 0.0) } else { (x2, d.area_piston_m2 / (d.k_p + d.k_fb)) }
}

/// The play operator: x ← clamp(x, x_rel(pg), x_rel(pg − H))
/// (docs/model.md §5.3).
#[inline]
pub fn play(d: &Derived, x: f64, pg_pa: f64) -> f64 {
    let (lo, _) = x_release(d, pg_pa);
    let (hi, _) = x_release(d, pg_pa - d.hysteresis_pa);
    x.max(lo).min(hi)
}

/// S = −dx/dp on the branch that the piston is being pushed along
/// (docs/model.md §6.3): the release branch when air leaves (`m_dot2` < 0)
/// and x sits on it, the supply branch when air enters and x sits on it,
/// zero inside the band or at a stop.
#[inline]
pub fn compliance(d: &Derived, x: f64, pg_pa: f64, m_dot2: f64) -> f64 {
    // "Sits on" the branch: within a nanometre, or beyond it (a stage of the
    // step may carry the pressure past the point where the branch reaches x).
    const ON: f64 = 1e-9;
    if m_dot2 < 0.0 {
        let (x_rel, s) = x_release(d, pg_pa);
        if x_rel >= x - ON { s } else { 0.0 }
    } else if m_dot2 > 0.0 {
        let (x_sup, s) = x_release(d, pg_pa - d.hysteresis_pa);
        if x_sup <= x + ON { s } else { 0.0 }
    } else {
        0.0
    }
}

/// Clamp force F_fb = K_fb·max(x − x_ct, 0) (N; docs/model.md §5.4).
#[inline]
pub fn clamp_force_n(d: &Derived, x: f64) -> f64 {
    d.k_fb * (x - d.x_ct_m).max(0.0)
}

/// The piston phase (docs/model.md §5.5), with its CAN code.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Phase {
    Released = 0,
    FreeStroke = 1,
    Clamping = 2,
    FullStroke = 3,
    /// No valid estimate (CAN only).
    NotAvailable = 7,
}

impl Phase {
    /// The phase of stroke `x` (m), docs/model.md §5.5.
    pub fn of_stroke(d: &Derived, x: f64) -> Phase {
        if x < PHASE_TOL_M {
            Phase::Released
        } else if x < d.x_ct_m {
            Phase::FreeStroke
        } else if x < d.x_max_m - PHASE_TOL_M {
            Phase::Clamping
        } else {
            Phase::FullStroke
        }
    }

    /// The phase's name, as in docs/model.md §5.5.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Released => "Released",
            Phase::FreeStroke => "FreeStroke",
            Phase::Clamping => "Clamping",
            Phase::FullStroke => "FullStroke",
            Phase::NotAvailable => "NotAvailable",
        }
    }

    /// The phase's CAN code (docs/model.md §5.5).
    pub fn code(self) -> u8 {
        self as u8
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::params::ModelParams;

    fn derived() -> Derived {
        Derived::new(&ModelParams::default())
    }

    #[test]
    fn release_branch_passes_the_thresholds() {
        let d = derived();
        assert_eq!(x_release(&d, 500e3).0, 0.0);
        let (x, s) = x_release(&d, 450e3);
        assert!((x - 7.5e-3).abs() < 1e-12 && s > 0.0);
        assert!((x_release(&d, 400e3).0 - 15e-3).abs() < 1e-12);
        // Below contact the foundation brake stiffens the spring.
        let (x, s2) = x_release(&d, 50e3);
        assert!(x > 15e-3 && x < 57e-3);
        assert!(s2 < s);
        assert_eq!(x_release(&d, -3e6), (57e-3, 0.0));
    }

    #[test]
    fn play_operator_holds_the_piston_inside_the_band() {
        let d = derived();
        let x = x_release(&d, 450e3).0;
        // Raise the pressure by less than H: the piston stays.
        assert_eq!(play(&d, x, 500e3), x);
        // By more than H: it is pushed back along the supply branch.
        assert!(play(&d, x, 560e3) < x);
        // Lower the pressure: it follows the release branch.
        assert!(play(&d, x, 440e3) > x);
    }

    #[test]
    fn phase_follows_stroke() {
        let d = derived();
        assert_eq!(Phase::of_stroke(&d, 0.0), Phase::Released);
        assert_eq!(Phase::of_stroke(&d, 5e-3), Phase::FreeStroke);
        assert_eq!(Phase::of_stroke(&d, 20e-3), Phase::Clamping);
        assert_eq!(Phase::of_stroke(&d, 57e-3), Phase::FullStroke);
    }
}
