//! Dwell times of the non-repeated switching sequence, conditions (14) and (17).
//!
//! With `g_j = phi_{sigma(t_j)}(V, t_{j+1} - t_j) / V` the gain of the bound over the j-th
//! dwell, (14) asks
//!
//! ```text
//! S_s = sum_{k=0..s} prod_{j=k..s} g_j  <=  B_s = beta / ((M - 2 - s) chi^(M-2-s)) - 1
//! ```
//!
//! and `S_s = g_s (1 + S_{s-1})`, `S_{-1} = 0`. For exponential bounds `g = e^{m tau}`, so the
//! longest admissible dwell of step s is `tau_s = ln(B_s / (1 + S_{s-1})) / m`. At
//! `s = M - 2` the right side is unbounded: the last candidate needs no dwell limit.
//! Algorithm 2 uses the same budget (17); a pruned candidate does not advance s.
//!
//! The size of M*: the paper's M* starts with the M - 1 controllers other than sigma(t_f), so
//! `M - 2 - s` in (14) is "candidates left after this one". Section 3.4 keeps sigma(t_f) in M*
//! under possible false alarms: M* then starts with all M controllers and every `M` above
//! becomes `M + 1` (up to M - 1 wrong candidates before the right one). The `*_for` functions
//! take the number of candidates `n = |M*|` at the start of the search (`n = M - 1` in the
//! paper), so (14) reads `B_s = beta / ((n - 1 - s) chi^(n-1-s)) - 1` and Theorem 1 needs
//! `beta > max[(n-1)(1+chi)chi^(n-1), (n-1)(n-2)chi^(n-2)]`.

use std::fmt;

/// Errors of a dwell computation; each carries the offending value.
#[derive(Debug, Clone, PartialEq)]
pub enum DwellError {
    /// The bank must hold at least 3 controllers (M - 2 >= 1 candidate may fail).
    TooFewControllers(usize),
    /// `chi < 1` contradicts Assumption 2.
    ChiBelowOne(f64),
    /// beta must exceed `max[(M-2)(1+chi)chi^(M-2), (M-2)(M-3)chi^(M-3)]`.
    BetaInadmissible { beta: f64, bound: f64 },
    /// With the current controller kept in M* (section 3.4) there are `candidates = M`
    /// candidates: beta must exceed `max[(M-1)(1+chi)chi^(M-1), (M-1)(M-2)chi^(M-2)]`.
    BetaInadmissibleKeepCurrent {
        beta: f64,
        bound: f64,
        candidates: usize,
    },
    /// A growth rate that is not a positive finite number.
    BadRate { index: usize, rate: f64 },
    /// More candidates than `M - 1` (the bank minus the faulty controller).
    TooManyCandidates { given: usize, max: usize },
    /// No candidate given.
    NoCandidates,
}

impl fmt::Display for DwellError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DwellError::TooFewControllers(m) => {
                write!(f, "the bank must hold at least 3 controllers, got M = {m}")
            }
            DwellError::ChiBelowOne(chi) => write!(f, "chi must be >= 1 (Assumption 2), got {chi}"),
            DwellError::BetaInadmissible { beta, bound } => write!(
                f,
                "beta = {beta} is not admissible: it must exceed \
                 max[(M-2)(1+chi)chi^(M-2), (M-2)(M-3)chi^(M-3)] = {bound}"
            ),
            DwellError::BetaInadmissibleKeepCurrent { beta, bound, candidates } => write!(
                f,
                "beta = {beta} is not admissible with keep_current (section 3.4): M* holds all \
                 M = {candidates} controllers, up to M - 1 = {} wrong candidates, so Theorem 1 needs \
                 beta > max[(M-1)(1+chi)chi^(M-1), (M-1)(M-2)chi^(M-2)] = {bound}",
                candidates - 1
            ),
            DwellError::BadRate { index, rate } => write!(
                f,
                "growth rate #{} must be a positive finite number, got {rate}",
                index + 1
            ),
            DwellError::TooManyCandidates { given, max } => write!(
                f,
                "{given} candidates given but at most M - 1 = {max} can be tried"
            ),
            DwellError::NoCandidates => write!(f, "no candidate growth rate given"),
        }
    }
}

impl std::error::Error for DwellError {}

/// `max[(M-2)(1+chi)chi^(M-2), (M-2)(M-3)chi^(M-3)]`: beta must exceed it (Theorem 1).
pub fn beta_lower_bound(m: usize, chi: f64) -> f64 {
    beta_lower_bound_for(m.saturating_sub(1), chi)
}

/// Theorem 1's bound for `n` candidates in M* at the start of the search:
/// `max[(n-1)(1+chi)chi^(n-1), (n-1)(n-2)chi^(n-2)]` (`n = M - 1` gives the paper's).
pub fn beta_lower_bound_for(n: usize, chi: f64) -> f64 {
    let e = n as f64 - 1.0;
    let a = e * (1.0 + chi) * chi.powf(e);
    let b = e * (e - 1.0) * chi.powf(e - 1.0);
    a.max(b)
}

/// [`check_parameters`] for a search over `n` candidates (`n = M - 1`, or `M` with the current
/// controller kept in M*); the error names the bound that beta must exceed.
pub fn check_parameters_for(m: usize, n: usize, beta: f64, chi: f64) -> Result<(), DwellError> {
    check_parameters_chi(m, chi)?;
    let bound = beta_lower_bound_for(n, chi);
    if !beta.is_finite() || beta <= bound {
        return Err(if n + 1 == m {
            DwellError::BetaInadmissible { beta, bound }
        } else {
            DwellError::BetaInadmissibleKeepCurrent {
                beta,
                bound,
                candidates: n,
            }
        });
    }
    Ok(())
}

fn check_parameters_chi(m: usize, chi: f64) -> Result<(), DwellError> {
    if m < 3 {
        return Err(DwellError::TooFewControllers(m));
    }
    if chi.is_nan() || chi < 1.0 {
        return Err(DwellError::ChiBelowOne(chi));
    }
    Ok(())
}

/// Checks M, chi and beta together (the paper's M* of M - 1 candidates).
pub fn check_parameters(m: usize, beta: f64, chi: f64) -> Result<(), DwellError> {
    check_parameters_for(m, m.saturating_sub(1), beta, chi)
}

/// Right side `B_s` of (14)/(17); `None` for `s >= M - 2` (unbounded: last candidate).
#[inline]
pub fn budget(m: usize, beta: f64, chi: f64, s: usize) -> Option<f64> {
    budget_for(m.saturating_sub(1), beta, chi, s)
}

/// `B_s` for a search over `n` candidates: `beta / ((n-1-s) chi^(n-1-s)) - 1`; `None` for
/// `s >= n - 1` (the last candidate, no dwell limit).
#[inline]
pub fn budget_for(n: usize, beta: f64, chi: f64, s: usize) -> Option<f64> {
    if s + 1 >= n {
        return None;
    }
    let e = (n - 1 - s) as f64;
    Some(beta / (e * chi.powf(e)) - 1.0)
}

/// Longest admissible dwell `tau_s = ln(B_s / (1 + S_{s-1})) / m` for a candidate of growth
/// rate `rate`; non-positive when the budget is already spent.
#[inline]
pub fn longest_dwell(budget: f64, sum_prev: f64, rate: f64) -> f64 {
    (budget / (1.0 + sum_prev)).ln() / rate
}

/// Shortest dwell any switching sequence can be asked for, over every step and the fastest
/// growth rate: the budget with every earlier dwell used in full, `S_{s-1} = B_{s-1}` (a
/// rounded-down earlier dwell only lengthens later ones). Returns `(dwell_s, step)`.
pub fn shortest_dwell(m: usize, beta: f64, chi: f64, max_rate: f64) -> Option<(f64, usize)> {
    shortest_dwell_for(m.saturating_sub(1), beta, chi, max_rate)
}

/// [`shortest_dwell`] for a search over `n` candidates.
pub fn shortest_dwell_for(n: usize, beta: f64, chi: f64, max_rate: f64) -> Option<(f64, usize)> {
    let mut prev = 0.0;
    let mut best: Option<(f64, usize)> = None;
    for s in 0..n.saturating_sub(1) {
        let b = budget_for(n, beta, chi, s)?;
        let tau = longest_dwell(b, prev, max_rate);
        if best.is_none_or(|(t, _)| tau < t) {
            best = Some((tau, s));
        }
        prev = b;
    }
    best
}

/// One step of a continuous-time dwell plan.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanStep {
    pub step: usize,
    pub rate: f64,
    /// `B_s`, `None` = unbounded.
    pub budget: Option<f64>,
    /// `tau_s`, `None` = no dwell limit.
    pub dwell: Option<f64>,
    /// When this candidate is applied.
    pub start: f64,
}

/// The schedule of (14) for candidates tried in the given order, each dwell used in full
/// (the paper's worked example). The candidate after the last given one, if the bank has
/// one left, is applied from `final_start` on.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub steps: Vec<PlanStep>,
    pub final_start: f64,
}

/// Computes the dwell plan for `m` controllers, `beta`, `chi` and the growth rates of the
/// candidates in the order tried, starting at the detection time `start`.
pub fn plan(m: usize, beta: f64, chi: f64, rates: &[f64], start: f64) -> Result<Plan, DwellError> {
    check_parameters(m, beta, chi)?;
    if rates.is_empty() {
        return Err(DwellError::NoCandidates);
    }
    if rates.len() > m - 1 {
        return Err(DwellError::TooManyCandidates {
            given: rates.len(),
            max: m - 1,
        });
    }
    if let Some((index, &rate)) = rates
        .iter()
        .enumerate()
        .find(|(_, r)| !(r.is_finite() && **r > 0.0))
    {
        return Err(DwellError::BadRate { index, rate });
    }
    let mut steps = Vec::with_capacity(rates.len());
    let mut sum = 0.0;
    let mut t = start;
    for (s, &rate) in rates.iter().enumerate() {
        let b = budget(m, beta, chi, s);
        let dwell = b.map(|b| longest_dwell(b, sum, rate));
        steps.push(PlanStep {
            step: s,
            rate,
            budget: b,
            dwell,
            start: t,
        });
        match dwell {
            Some(tau) => {
                sum = (rate * tau).exp() * (1.0 + sum);
                t += tau;
            }
            None => break,
        }
    }
    Ok(Plan {
        steps,
        final_start: t,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round4(x: f64) -> f64 {
        (x * 1e4).round() / 1e4
    }

    /// The paper's Algorithm 1 example (section 5): M = 5, chi = 1, beta = 6.5, rates of
    /// V2, V3, V4 under fault 1, detection at 2.343 s.
    #[test]
    fn eq14_reproduces_the_papers_algorithm1_dwells() {
        let p = plan(5, 6.5, 1.0, &[6.2893, 18.8439, 1.4031], 2.343).unwrap();
        let dwells: Vec<f64> = p.steps.iter().map(|s| round4(s.dwell.unwrap())).collect();
        assert_eq!(dwells, vec![0.0245, 0.0020, 0.3750]);
        assert_eq!(round4(p.final_start), 2.7445);
    }

    /// Algorithm 2: u3 pruned, so u4 takes step s = 1 (17).
    #[test]
    fn eq17_reproduces_the_papers_algorithm2_dwells() {
        let p = plan(5, 6.5, 1.0, &[6.2893, 1.4031], 2.343).unwrap();
        let dwells: Vec<f64> = p.steps.iter().map(|s| round4(s.dwell.unwrap())).collect();
        assert_eq!(dwells, vec![0.0245, 0.0269]);
        assert_eq!(round4(p.final_start), 2.3944);
    }

    #[test]
    fn budget_recursion_uses_the_whole_budget() {
        // With every dwell used in full, S_s = B_s.
        let p = plan(6, 30.0, 1.0, &[1.0, 2.0, 3.0, 4.0], 0.0).unwrap();
        let mut sum = 0.0;
        for st in &p.steps {
            sum = (st.rate * st.dwell.unwrap()).exp() * (1.0 + sum);
            assert!((sum - st.budget.unwrap()).abs() < 1e-12);
        }
    }

    #[test]
    fn last_step_is_unbounded() {
        let p = plan(5, 6.5, 1.0, &[1.0, 1.0, 1.0, 1.0], 0.0).unwrap();
        assert_eq!(p.steps.len(), 4);
        assert_eq!(p.steps[3].budget, None);
        assert_eq!(p.steps[3].dwell, None);
    }

    #[test]
    fn bad_parameters_are_rejected_with_their_values() {
        assert_eq!(
            plan(2, 6.5, 1.0, &[1.0], 0.0),
            Err(DwellError::TooFewControllers(2))
        );
        assert_eq!(
            plan(5, 6.0, 1.0, &[1.0], 0.0),
            Err(DwellError::BetaInadmissible {
                beta: 6.0,
                bound: 6.0
            })
        );
        assert_eq!(plan(5, 6.5, 1.0, &[], 0.0), Err(DwellError::NoCandidates));
        assert_eq!(
            plan(5, 6.5, 1.0, &[1.0, -2.0], 0.0),
            Err(DwellError::BadRate {
                index: 1,
                rate: -2.0
            })
        );
        assert_eq!(
            plan(5, 6.5, 0.5, &[1.0], 0.0),
            Err(DwellError::ChiBelowOne(0.5))
        );
        assert!(matches!(
            plan(5, 6.5, 1.0, &[1.0; 5], 0.0),
            Err(DwellError::TooManyCandidates { .. })
        ));
    }

    /// Section 3.4 with M = 5: M* holds 5 candidates, so beta = 6.5 is refused and the bound
    /// is max[4 x 2, 4 x 3] = 12; the last-candidate rule comes at s = 4, not s = 3.
    #[test]
    fn keep_current_needs_the_bound_of_m_candidates() {
        assert_eq!(beta_lower_bound_for(5, 1.0), 12.0);
        assert_eq!(beta_lower_bound_for(4, 1.0), beta_lower_bound(5, 1.0));
        assert_eq!(
            check_parameters_for(5, 5, 6.5, 1.0),
            Err(DwellError::BetaInadmissibleKeepCurrent {
                beta: 6.5,
                bound: 12.0,
                candidates: 5
            })
        );
        let msg = check_parameters_for(5, 5, 12.0, 1.0)
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("= 12") && msg.contains("keep_current"),
            "{msg}"
        );
        assert!(check_parameters_for(5, 5, 12.5, 1.0).is_ok());
        assert!(budget_for(5, 12.5, 1.0, 3).is_some());
        assert_eq!(budget_for(5, 12.5, 1.0, 4), None);
        assert_eq!(budget(5, 6.5, 1.0, 3), None);
        // Every dwell of the 5-candidate search is positive with beta = 12.5.
        let (tau, _) = shortest_dwell_for(5, 12.5, 1.0, 1.0).unwrap();
        assert!(tau > 0.0);
    }

    #[test]
    fn shortest_dwell_matches_the_paper_step_with_the_fastest_rate() {
        let (tau, s) = shortest_dwell(5, 6.5, 1.0, 18.8439).unwrap();
        assert_eq!(s, 1);
        assert_eq!(round4(tau), 0.0020);
    }
}
