//! An independent, high-accuracy integration of docs/model.md for the tests.
//!
//! Written again from the model's text (now docs/model.md), not from src/model, so that a wrong
//! equation in the estimator is not repeated here: classical RK4 with
//! micro-steps small enough (≤ 2 µs, and ≤ 0.2/λ for the stiffest linear
//! mode) that its own error is far below the tolerances it checks
//! (`oracle_converges` halves the step and compares).

#![allow(dead_code)]

use epb_estimator::model::ModelParams;

pub struct Oracle {
    g: f64,
    rt: f64,
    p_atm: f64,
    cd: f64,
    b_lam: f64,
    a1: f64,
    a2: f64,
    v_pipe: f64,
    a_p: f64,
    p_th: f64,
    p_ct: f64,
    x_ct: f64,
    x_max: f64,
    k_fb: f64,
    v_max: f64,
    h_pa: f64,
    pub micro_steps: u32,
}

#[derive(Clone, Copy, Debug)]
pub struct OState {
    pub p_pipe: f64,
    pub p_c: f64,
    pub x: f64,
}

/// Gauge kPa, mm, N: one row of the oracle's trace.
#[derive(Clone, Copy, Debug)]
pub struct ORow {
    pub p_pipe_kpa: f64,
    pub p_chamber_kpa: f64,
    pub stroke_mm: f64,
    pub clamp_force_n: f64,
}

impl Oracle {
    pub fn new(p: &ModelParams) -> Oracle {
        let mut o = Oracle {
            g: p.gamma,
            rt: p.gas_constant_j_per_kg_k * p.temperature_k,
            p_atm: p.atmosphere_kpa * 1000.0,
            cd: p.discharge_coefficient,
            b_lam: p.laminar_ratio,
            a1: p.nozzle1_area_mm2 / 1e6,
            a2: p.nozzle2_area_mm2 / 1e6,
            v_pipe: std::f64::consts::PI / 4.0 * (p.pipe_diameter_mm / 1000.0).powi(2) * p.pipe_length_m,
            a_p: p.piston_area_cm2 / 1e4,
            p_th: p.threshold_kpa * 1000.0,
            p_ct: p.contact_kpa * 1000.0,
            x_ct: p.free_stroke_mm / 1000.0,
            x_max: p.max_stroke_mm / 1000.0,
            k_fb: p.brake_stiffness_kn_per_m * 1000.0,
            v_max: p.chamber_volume_l / 1000.0,
            h_pa: p.hysteresis_kpa * 1000.0,
            micro_steps: 500,
        };
        // Stiffest linear mode: the laminar conductances into the smallest node.
        let g_lam = |a: f64| o.cd * a * o.cm(o.b_lam) / (1.0 - o.b_lam);
        let c_pipe = o.v_pipe / (o.g * o.rt);
        let c_min = c_pipe.min((o.v_max - o.a_p * o.x_max) / (o.g * o.rt));
        let lambda = (g_lam(o.a1) + g_lam(o.a2)) / c_min;
        o.micro_steps = o.micro_steps.max((lambda * 1e-3 / 0.2).ceil() as u32);
        o
    }

    fn cm(&self, r: f64) -> f64 {
        let g = self.g;
        let b_cr = (2.0 / (g + 1.0)).powf(g / (g - 1.0));
        let c_sub = (2.0 * g / (self.rt * (g - 1.0))).sqrt();
        let c_ch = (2.0 * g / (self.rt * (g + 1.0))).sqrt() * (2.0 / (g + 1.0)).powf(1.0 / (g - 1.0));
        let turbulent = |r: f64| {
            if r <= b_cr { c_ch } else { c_sub * (r.powf(2.0 / g) - r.powf((g + 1.0) / g)).max(0.0).sqrt() }
        };
        if r > self.b_lam { turbulent(self.b_lam) * (1.0 - r) / (1.0 - self.b_lam) } else { turbulent(r) }
    }

    /// ṁ from a to b through area `a`.
    pub fn mdot(&self, pa: f64, pb: f64, area: f64) -> f64 {
        let (ph, pl, s) = if pa >= pb { (pa, pb, 1.0) } else { (pb, pa, -1.0) };
        s * self.cd * self.cm(pl / ph) * area * ph
    }

    /// x_rel(pg) and −dx/dp on the release branch.
    pub fn x_rel(&self, pg: f64) -> (f64, f64) {
        let f_kpl = self.p_th * self.a_p;
        let k_p = (self.p_th - self.p_ct) * self.a_p / self.x_ct;
        let f_a = pg * self.a_p;
        if f_a >= f_kpl {
            return (0.0, 0.0);
        }
        let x1 = (f_kpl - f_a) / k_p;
        if x1 <= self.x_ct {
            return (x1, self.a_p / k_p);
        }
        let x2 = (f_kpl - f_a + self.k_fb * self.x_ct) / (k_p + self.k_fb);
        if x2 >= self.x_max { (self.x_max, 0.0) } else { (x2, self.a_p / (k_p + self.k_fb)) }
    }

    pub fn initial(&self, p_epb_kpa: f64) -> OState {
        let p = self.p_atm + p_epb_kpa * 1000.0;
        OState { p_pipe: p, p_c: p, x: self.x_rel(p - self.p_atm).0 }
    }

    fn deriv(&self, p_epb: f64, pp: f64, pc: f64, x: f64) -> (f64, f64) {
        let m1 = self.mdot(p_epb, pp, self.a1);
        let m2 = self.mdot(pp, pc, self.a2);
        let pg = pc - self.p_atm;
        let tol = 1e-9;
        let s = if m2 < 0.0 {
            let (xr, s) = self.x_rel(pg);
            if xr >= x - tol { s } else { 0.0 }
        } else if m2 > 0.0 {
            let (xs, s) = self.x_rel(pg - self.h_pa);
            if xs <= x + tol { s } else { 0.0 }
        } else {
            0.0
        };
        let v_c = self.v_max - self.a_p * x;
        let dpp = self.g * self.rt / self.v_pipe * (m1 - m2);
        let dpc = m2 / (v_c / (self.g * self.rt) + pc * self.a_p * s / self.rt);
        (dpp, dpc)
    }

    /// One millisecond with `p_epb_kpa` held.
    pub fn tick(&self, s: &mut OState, p_epb_kpa: f64) {
        let p_epb = self.p_atm + p_epb_kpa * 1000.0;
        let h = 1e-3 / f64::from(self.micro_steps);
        for _ in 0..self.micro_steps {
            let (a1, b1) = self.deriv(p_epb, s.p_pipe, s.p_c, s.x);
            let (a2, b2) = self.deriv(p_epb, s.p_pipe + 0.5 * h * a1, s.p_c + 0.5 * h * b1, s.x);
            let (a3, b3) = self.deriv(p_epb, s.p_pipe + 0.5 * h * a2, s.p_c + 0.5 * h * b2, s.x);
            let (a4, b4) = self.deriv(p_epb, s.p_pipe + h * a3, s.p_c + h * b3, s.x);
            s.p_pipe += h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
            s.p_c += h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4);
            let pg = s.p_c - self.p_atm;
            s.x = s.x.max(self.x_rel(pg).0).min(self.x_rel(pg - self.h_pa).0);
        }
    }

    pub fn row(&self, s: &OState) -> ORow {
        ORow {
            p_pipe_kpa: (s.p_pipe - self.p_atm) / 1000.0,
            p_chamber_kpa: (s.p_c - self.p_atm) / 1000.0,
            stroke_mm: s.x * 1000.0,
            clamp_force_n: self.k_fb * (s.x - self.x_ct).max(0.0),
        }
    }

    /// Runs a sampled input (one value per row) and returns one row per tick.
    pub fn run(&self, samples: &[f64]) -> Vec<ORow> {
        let mut s = self.initial(samples[0]);
        samples
            .iter()
            .map(|&p| {
                let r = self.row(&s);
                self.tick(&mut s, p);
                r
            })
            .collect()
    }

    /// Chamber and pipe "mass" bookkeeping of docs/model.md §4 and §6.2: pipe V/(γRT)·dp; the
    /// chamber V_c/(γRT)·dp_c + p_c·A_p/(RT)·(−dV_c/A_p… ) as eq. 3.15.
    pub fn pipe_capacitance(&self) -> f64 {
        self.v_pipe / (self.g * self.rt)
    }
    pub fn chamber_mass_increment(&self, pc0: f64, pc1: f64, x0: f64, x1: f64) -> f64 {
        // ṁ2 = dp_c/dt·V_c/(γRT) + p_c·A_p/(RT)·dx·(−1)·(−1): the piston moving
        // in (x falling) enlarges V_c and takes air at the chamber pressure.
        let v_c = self.v_max - self.a_p * 0.5 * (x0 + x1);
        let p_mid = 0.5 * (pc0 + pc1);
        v_c / (self.g * self.rt) * (pc1 - pc0) - p_mid * self.a_p / self.rt * (x1 - x0)
    }
    pub fn p_atm(&self) -> f64 {
        self.p_atm
    }
    pub fn nozzle1_flow(&self, p_epb_kpa: f64, p_pipe_pa: f64) -> f64 {
        self.mdot(self.p_atm + p_epb_kpa * 1000.0, p_pipe_pa, self.a1)
    }
}
