//! EPB pressure profiles: the six reference scenarios (docs/model.md §9) and
//! `t_s,p_epb_kpa` CSV files (§9.4), with the time base of docs/model.md §7.1:
//! row k is the state at t_k = k·1 ms before the step to t_k+1, with the
//! input that holds at t_k.

use std::path::Path;

use super::{Estimate, Model, ModelParams, TICK_S};

/// A piecewise-constant EPB pressure: breakpoints (t_s, gauge kPa), each held
/// until the next, and the time of the last row.
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    pub breakpoints: Vec<(f64, f64)>,
    pub end_s: f64,
}

/// A reference scenario (docs/model.md §9.1).
pub struct Scenario {
    pub name: &'static str,
    pub breakpoints: &'static [(f64, f64)],
    pub end_s: f64,
    /// A parameter that the scenario changes, as `--set` would.
    pub change: Option<(&'static str, f64)>,
}

/// The six reference scenarios (docs/model.md §9.1).
pub const SCENARIOS: &[Scenario] = &[
    Scenario { name: "full-release", breakpoints: &[(0.0, 850.0), (0.5, 50.0)], end_s: 5.0, change: None },
    Scenario {
        name: "partial-release",
        breakpoints: &[(0.0, 850.0), (0.5, 350.0)],
        end_s: 5.0,
        change: None,
    },
    Scenario {
        name: "full-cycle",
        breakpoints: &[(0.0, 850.0), (0.5, 50.0), (6.0, 600.0)],
        end_s: 12.0,
        change: None,
    },
    Scenario {
        name: "two-step",
        breakpoints: &[(0.0, 850.0), (0.5, 550.0), (4.0, 50.0)],
        end_s: 8.0,
        change: None,
    },
    Scenario {
        name: "partial-cycle",
        breakpoints: &[(0.0, 850.0), (0.5, 550.0), (4.0, 850.0)],
        end_s: 8.0,
        change: None,
    },
    Scenario {
        name: "full-release-long-pipe",
        breakpoints: &[(0.0, 850.0), (0.5, 50.0)],
        end_s: 5.0,
        change: Some(("pipe_length_m", 10.0)),
    },
];

/// A profile that cannot be used. Displays as one line naming the source.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    #[error("{file}: cannot read: {source}")]
    Unreadable { file: String, source: std::io::Error },
    #[error("{file}:{line}: {what}")]
    Malformed { file: String, line: usize, what: String },
    #[error("unknown scenario `{0}` (known: {names})", names = scenario_names())]
    UnknownScenario(String),
}

impl ProfileError {
    /// Missing or unreadable file (exit 66) rather than bad data (exit 65);
    /// profile files: docs/model.md §9.4.
    pub fn is_unreadable(&self) -> bool {
        matches!(self, ProfileError::Unreadable { .. })
    }
}

fn scenario_names() -> String {
    SCENARIOS.iter().map(|s| s.name).collect::<Vec<_>>().join(", ")
}

impl Scenario {
    /// The scenario of docs/model.md §9.1 with this name.
    pub fn by_name(name: &str) -> Result<&'static Scenario, ProfileError> {
        SCENARIOS
            .iter()
            .find(|s| s.name == name)
            .ok_or_else(|| ProfileError::UnknownScenario(name.to_string()))
    }

    /// The scenario's EPB pressure breakpoints (docs/model.md §9.1).
    pub fn profile(&self) -> Profile {
        Profile { breakpoints: self.breakpoints.to_vec(), end_s: self.end_s }
    }

    /// The scenario's parameters: `base` with the scenario's change applied
    /// (docs/model.md §9.1).
    pub fn params(&self, base: &ModelParams) -> ModelParams {
        let mut p = base.clone();
        if let Some((key, value)) = self.change {
            // The key is one of the KEYS (docs/model.md §2.1): a scenario table entry.
            let _ = p.set(key, value);
        }
        p
    }
}

/// The tick index from which a breakpoint at `t_s` applies: the first k
/// with k·1 ms ≥ t (to within a nanosecond, so 0.5 s is row 500;
/// docs/model.md §7.1).
pub fn first_tick_at(t_s: f64) -> u64 {
    ((t_s / TICK_S) - 1e-6).ceil().max(0.0) as u64
}

impl Profile {
    /// Reads a `t_s,p_epb_kpa` CSV: an optional header, then rows with
    /// strictly increasing, non-negative times; `#` starts a comment
    /// (docs/model.md §9.4).
    pub fn from_csv_file(path: &Path) -> Result<Profile, ProfileError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|source| ProfileError::Unreadable { file: file.clone(), source })?;
        Profile::from_csv_str(&text, &file)
    }

    /// As [`Profile::from_csv_file`] for text read from `file` (docs/model.md §9.4).
    pub fn from_csv_str(text: &str, file: &str) -> Result<Profile, ProfileError> {
        let bad = |line: usize, what: String| ProfileError::Malformed { file: file.to_string(), line, what };
        let mut breakpoints: Vec<(f64, f64)> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line_no = i + 1;
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != 2 {
                return Err(bad(
                    line_no,
                    format!("expected 2 fields `t_s,p_epb_kpa`, found {}", fields.len()),
                ));
            }
            let (t, p) = match (fields[0].parse::<f64>(), fields[1].parse::<f64>()) {
                (Ok(t), Ok(p)) => (t, p),
                _ if breakpoints.is_empty() && fields[0].parse::<f64>().is_err() => continue, // header
                _ => return Err(bad(line_no, format!("`{line}` is not two numbers"))),
            };
            if !t.is_finite() || t < 0.0 {
                return Err(bad(line_no, format!("time {t} s must be finite and ≥ 0")));
            }
            if !p.is_finite() || !(-100.0..=2000.0).contains(&p) {
                return Err(bad(line_no, format!("EPB pressure {p} kPa is outside [-100, 2000] kPa gauge")));
            }
            if let Some(&(t_prev, _)) = breakpoints.last()
                && t <= t_prev
            {
                return Err(bad(line_no, format!("time {t} s does not increase (previous {t_prev} s)")));
            }
            breakpoints.push((t, p));
        }
        let Some(&(end_s, _)) = breakpoints.last() else {
            return Err(bad(1, "no breakpoints".to_string()));
        };
        Ok(Profile { breakpoints, end_s })
    }

    /// Number of rows: t = 0 to the end inclusive (docs/model.md §7.1).
    pub fn rows(&self) -> u64 {
        first_tick_at(self.end_s) + 1
    }

    /// An iterator over the input at every row, k = 0, 1, … (zero-order
    /// hold, docs/model.md §7.1)
    pub fn samples(&self) -> impl Iterator<Item = f64> + '_ {
        let mut next = 0;
        let mut value = self.breakpoints.first().map_or(0.0, |b| b.1);
        (0..self.rows()).map(move |k| {
            while next < self.breakpoints.len() && first_tick_at(self.breakpoints[next].0) <= k {
                value = self.breakpoints[next].1;
                next += 1;
            }
            value
        })
    }
}

/// One row of a trace.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    pub t_s: f64,
    pub p_epb_kpa: f64,
    pub estimate: Estimate,
}

/// Runs the model on a profile from the initial state of its first sample:
/// one row per tick, the state before each step (docs/model.md §7.1).
pub fn simulate(model: &Model, profile: &Profile) -> Vec<Row> {
    let mut rows = Vec::with_capacity(profile.rows() as usize);
    let mut state = None;
    for (k, p_epb_kpa) in profile.samples().enumerate() {
        let s = state.get_or_insert_with(|| model.initial_state(p_epb_kpa));
        rows.push(Row { t_s: k as f64 * TICK_S, p_epb_kpa, estimate: model.estimate(s) });
        model.tick(s, p_epb_kpa);
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn breakpoints_apply_from_the_first_row_at_or_after_them() {
        let p = Profile { breakpoints: vec![(0.0, 1.0), (0.5, 2.0), (0.5005, 3.0)], end_s: 0.502 };
        let v: Vec<f64> = p.samples().collect();
        assert_eq!(v.len(), 503);
        assert_eq!(v[499], 1.0);
        assert_eq!(v[500], 2.0);
        assert_eq!(v[501], 3.0);
    }

    #[test]
    fn csv_errors_name_the_file_and_line() {
        let e = Profile::from_csv_str("t_s,p_epb_kpa\n0,850\n0.5,abc\n", "p.csv").unwrap_err();
        assert_eq!(e.to_string(), "p.csv:3: `0.5,abc` is not two numbers");
        let e = Profile::from_csv_str("0,850\n0,50\n", "p.csv").unwrap_err();
        assert!(e.to_string().starts_with("p.csv:2: time 0 s does not increase"));
        let e = Profile::from_csv_str("", "p.csv").unwrap_err();
        assert!(e.to_string().contains("no breakpoints"));
    }

    #[test]
    fn every_scenario_is_known_by_name() {
        for s in SCENARIOS {
            assert_eq!(Scenario::by_name(s.name).unwrap().name, s.name);
        }
        assert!(Scenario::by_name("nope").is_err());
    }
}
