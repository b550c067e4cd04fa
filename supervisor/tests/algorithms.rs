//! Algorithms 1 and 2 on scripted V sequences: the supervisor is fed `V_i(x_k)` directly
//! (`Supervisor::step_values`), so every decision is checked against (6), (14), (16), (17).

use nalgebra::{Matrix4, RowVector4};
use supervisor::design::DesignSettings;
use supervisor::{
    dwell, Algorithm, Bank, Certificate, Controller, Event, GlobalCertificate, Policy, Reference,
    Supervisor, SupervisorConfig, Why,
};

const RATE: f64 = 1000.0;
const DT: f64 = 1.0 / RATE;

/// A bank with the paper's growth rates under fault 1 for u2, u3, u4 (section 5).
fn paper_bank() -> Bank {
    let growth = [1.0, 6.2893, 18.8439, 1.4031, 2.0];
    let controllers = (0..5)
        .map(|i| {
            let certificate = Certificate {
                decay: 1.0,
                growth: growth[i],
                prune: 2.0,
                gamma: 0.0,
                gamma_growth: 0.0,
                gamma_prune: 0.0,
            };
            Controller {
                name: format!("u{}", i + 1),
                mode: format!("mode{}", i + 1),
                gain: RowVector4::zeros(),
                h: Matrix4::identity(),
                certificate,
                rates: vec![0.0; 5],
                prune_rates: vec![0.0; 5],
                global: GlobalCertificate {
                    certificate,
                    rates: vec![0.0; 5],
                    prune_rates: vec![0.0; 5],
                },
            }
        })
        .collect();
    Bank {
        controllers,
        healthy: 4,
        chi: 1.0,
        beta: 6.5,
        dbar: 0.0,
        premise: None,
        design: DesignSettings {
            method: DesignSettings::METHOD.into(),
            alpha: 1.0,
            q: vec![1.0; 4],
            r: 1.0,
            disturbance_split: 0.1,
            growth_floor: 0.1,
            beta: 6.5,
            region_theta_l_max: None,
            premise_guard: 0.0,
            global_decay_fraction: 0.5,
            growth_cap: 20.0,
            prune_cap: 100.0,
        },
        plant: "test".into(),
    }
}

fn config(algorithm: Algorithm) -> SupervisorConfig {
    SupervisorConfig {
        algorithm,
        policy: Policy::Pessimistic,
        rate_hz: RATE,
        reference: Reference::Activation,
        cost_input_weight: 1.0,
        initial: 4,
        keep_current: false,
        beta: None,
        quiet_s: 2.0,
    }
}

/// Candidate torques that make J2 > J3 > J4 > J1 > J5, so the pessimistic order is
/// u2 -> u3 -> u4 -> u1, as in the paper.
const TORQUES: [f64; 5] = [1.0, 4.0, 3.0, 2.0, 0.0];

/// A recorded event with its tick.
#[derive(Debug, Clone, Copy)]
struct At {
    tick: u64,
    event: Event,
}

/// Runs `ticks` ticks with V given by `script(tick, active)`.
fn drive(
    sup: &mut Supervisor,
    ticks: u64,
    mut script: impl FnMut(u64, usize, &mut [f64; 5]),
) -> Vec<At> {
    let mut log = Vec::new();
    let mut active = sup.active();
    for k in 0..ticks {
        let mut v = [1.0; 5];
        script(k, active, &mut v);
        let d = sup.step_values(&v);
        active = d.active;
        log.extend(d.events.iter().map(|&event| At { tick: k, event }));
        sup.add_cost_sample(1.0, &TORQUES);
    }
    log
}

fn switches(log: &[At]) -> Vec<(u64, usize, Why, Option<u64>)> {
    log.iter()
        .filter_map(|a| match a.event {
            Event::Switched {
                to,
                why,
                dwell_ticks,
                ..
            } => Some((a.tick, to, why, dwell_ticks)),
            _ => None,
        })
        .collect()
}

/// Expected dwell ticks of step s for rate m after the realized gains so far.
fn ticks_for(s: usize, sum_prev: f64, m: f64) -> u64 {
    let b = dwell::budget(5, 6.5, 1.0, s).unwrap();
    (dwell::longest_dwell(b, sum_prev, m) / DT).floor() as u64
}

/// V5 decays at 2/s (faster than its certified 1/s) until the fault at tick 1000, then stalls.
fn fault_at_1000(k: u64, v: &mut [f64; 5]) {
    let t = k.min(1000) as f64 * DT;
    v[4] = (-2.0 * t).exp();
}

#[test]
fn law6_is_silent_while_v_decays_and_fires_once_it_stalls() {
    let mut sup = Supervisor::new(&paper_bank(), config(Algorithm::One)).unwrap();
    let log = drive(&mut sup, 2100, |k, _, v| fault_at_1000(k, v));
    let first = log
        .iter()
        .find(|a| matches!(a.event, Event::Detected { .. }))
        .expect("detection");
    // From activation at tick 0 the bound is e^{-t} V(0) = e^{-t}; V stalls at e^{-2} from
    // t = 1 s, so (6) fires at the first tick with e^{-t} < e^{-2}: t = 2.001 s.
    assert_eq!(first.tick, 2001);
    assert!(log.iter().all(|a| a.tick >= 2001));
}

#[test]
fn algorithm1_reproduces_the_papers_sequence_and_eq14_dwells_on_the_tick_grid() {
    let mut sup = Supervisor::new(&paper_bank(), config(Algorithm::One)).unwrap();
    // Every candidate's V stays constant: each fails its acceptance test (decay 1/s, gamma 0).
    let log = drive(&mut sup, 3000, |k, _, v| fault_at_1000(k, v));
    let sw = switches(&log);
    let order: Vec<usize> = sw.iter().map(|s| s.1 + 1).collect();
    assert_eq!(
        order[..4],
        [2, 3, 4, 1],
        "non-repeated pessimistic order u2 -> u3 -> u4 -> u1"
    );
    assert_eq!(sw[0].2, Why::Detected);
    assert_eq!(sw[1].2, Why::DwellExpired);
    assert_eq!(sw[2].2, Why::DwellExpired);
    assert_eq!(sw[3].2, Why::LastCandidate);
    assert_eq!(
        sw[3].3, None,
        "the last candidate has no dwell limit (s = M - 2)"
    );

    // Dwells: floor(tau_s / dt) with S realized from the rounded dwells.
    let m = [6.2893, 18.8439, 1.4031];
    let mut sum = 0.0;
    for (s, &rate) in m.iter().enumerate() {
        let expected = ticks_for(s, sum, rate);
        assert_eq!(sw[s].3, Some(expected), "step {s}");
        assert_eq!(
            sw[s + 1].0 - sw[s].0,
            expected,
            "switching instant of step {}",
            s + 1
        );
        sum = (rate * expected as f64 * DT).exp() * (1.0 + sum);
        assert!(
            sum <= dwell::budget(5, 6.5, 1.0, s).unwrap() + 1e-12,
            "(14) holds at step {s}"
        );
    }
    // Close to the paper's continuous dwells 0.0245 / 0.0020 / 0.3750 s (within one tick).
    for (got, paper) in sw[..3]
        .iter()
        .map(|s| s.3.unwrap())
        .zip([0.0245, 0.0020, 0.3750])
    {
        assert!(
            (got as f64 * DT - paper).abs() <= DT + 1e-4,
            "{got} ticks vs {paper} s"
        );
    }
    // Rejections precede each dwell-expired switch at the same tick.
    for s in &sw[1..4] {
        assert!(log
            .iter()
            .any(|a| a.tick == s.0 && matches!(a.event, Event::Rejected { .. })));
    }
}

#[test]
fn acceptance_stops_switching_when_the_candidate_decays_as_certified() {
    let mut sup = Supervisor::new(&paper_bank(), config(Algorithm::One)).unwrap();
    // u3 (index 2) is the right controller: its V decays at 3/s once applied.
    let mut since: Option<u64> = None;
    let log = drive(&mut sup, 4000, |k, active, v| {
        fault_at_1000(k, v);
        if active == 2 {
            let s = *since.get_or_insert(k);
            v[2] = (-3.0 * (k - s) as f64 * DT).exp();
        }
    });
    let sw = switches(&log);
    assert_eq!(sw.iter().map(|s| s.1 + 1).collect::<Vec<_>>(), vec![2, 3]);
    let accepted: Vec<_> = log
        .iter()
        .filter(|a| matches!(a.event, Event::Accepted { .. }))
        .collect();
    assert_eq!(accepted.len(), 1);
    let Event::Accepted {
        controller,
        held_ticks,
        v,
        bound,
    } = accepted[0].event
    else {
        unreachable!()
    };
    assert_eq!(controller, 2);
    assert_eq!(accepted[0].tick, sw[1].0 + held_ticks);
    assert!(v <= bound);
    assert_eq!(sup.active(), 2);
    assert!(!sup.is_dwelling());
    // Nothing happens after acceptance: u3 keeps decaying inside its certificate.
    assert!(log.iter().all(|a| a.tick <= accepted[0].tick));
}

#[test]
fn algorithm2_prunes_an_inconsistent_candidate_and_gives_its_step_to_the_next() {
    let mut sup = Supervisor::new(&paper_bank(), config(Algorithm::Two)).unwrap();
    // While u2 runs, V3 grows ten times: faster than its xi rate (2/s), so (16) prunes u3.
    let mut u2_start: Option<u64> = None;
    let log = drive(&mut sup, 3000, |k, active, v| {
        fault_at_1000(k, v);
        if active == 1 {
            u2_start.get_or_insert(k);
        }
        if u2_start.is_some() {
            v[2] = 10.0;
        }
    });
    let sw = switches(&log);
    let pruned: Vec<_> = log
        .iter()
        .filter_map(|a| match a.event {
            Event::Pruned { controller, .. } => Some((a.tick, controller)),
            _ => None,
        })
        .collect();
    assert_eq!(
        pruned,
        vec![(sw[1].0, 2)],
        "u3 pruned at the second switching instant"
    );
    assert_eq!(
        sw.iter().map(|s| s.1 + 1).collect::<Vec<_>>()[..3],
        [2, 4, 1]
    );
    // u4 takes step s = 1: dwell from (17) with u4's rate, ~0.0269 s in the paper.
    let s0 = sw[0].3.unwrap();
    let sum0 = (6.2893 * s0 as f64 * DT).exp();
    assert_eq!(sw[1].3, Some(ticks_for(1, sum0, 1.4031)));
    // Rounding u2's dwell down (24 ticks, not 24.5) leaves more budget: u4 holds 28 ticks,
    // a little longer than the paper's continuous 0.0269 s.
    assert_eq!(sw[1].3, Some(28));
    // u1 is then the only candidate left: applied with no dwell limit.
    assert_eq!(sw[2].2, Why::LastCandidate);
    // Corollary 1 in miniature: fewer switches than Algorithm 1 on the same script.
    let mut a1 = Supervisor::new(&paper_bank(), config(Algorithm::One)).unwrap();
    let mut started = false;
    let log1 = drive(&mut a1, 3000, |k, active, v| {
        fault_at_1000(k, v);
        started |= active == 1;
        if started {
            v[2] = 10.0;
        }
    });
    let first_round = |sw: &[(u64, usize, Why, Option<u64>)]| {
        sw.iter().position(|s| s.2 == Why::LastCandidate).unwrap() + 1
    };
    let sw1 = switches(&log1);
    assert_eq!(first_round(&sw), 3);
    assert_eq!(first_round(&sw1), 4);
    assert!(
        sw[2].0 <= sw1[3].0,
        "the final candidate is reached no later"
    );
}

#[test]
fn algorithm1_never_prunes() {
    let mut sup = Supervisor::new(&paper_bank(), config(Algorithm::One)).unwrap();
    let log = drive(&mut sup, 3000, |k, _, v| {
        fault_at_1000(k, v);
        if k > 2001 {
            v[2] = 10.0;
        }
    });
    assert!(!log.iter().any(|a| matches!(a.event, Event::Pruned { .. })));
}

#[test]
fn a_round_never_repeats_a_candidate_and_exhausts_mstar_to_the_last_one() {
    for policy in [
        Policy::Pessimistic,
        Policy::Optimistic,
        Policy::Random { seed: 1 },
        Policy::Random { seed: 99 },
    ] {
        let mut sup = Supervisor::new(
            &paper_bank(),
            SupervisorConfig {
                policy,
                ..config(Algorithm::One)
            },
        )
        .unwrap();
        // Every candidate fails; the fourth one (the last of M*) decays once applied.
        let mut tried: Vec<usize> = Vec::new();
        let mut last_from: Option<u64> = None;
        let log = drive(&mut sup, 4000, |k, active, v| {
            fault_at_1000(k, v);
            if active != 4 && !tried.contains(&active) {
                tried.push(active);
            }
            if tried.len() == 4 {
                // The closure sees the active controller one tick after its activation tick.
                let s = *last_from.get_or_insert(k - 1);
                v[active] = (-3.0 * (k - s) as f64 * DT).exp();
            }
        });
        let sw = switches(&log);
        assert_eq!(
            sw.len(),
            4,
            "{policy:?}: M - 1 candidates, each once, then nothing"
        );
        assert_eq!(sw[3].2, Why::LastCandidate, "{policy:?}");
        let mut order: Vec<usize> = sw.iter().map(|s| s.1).collect();
        order.sort();
        assert_eq!(
            order,
            vec![0, 1, 2, 3],
            "{policy:?}: never the faulty u5, never twice"
        );
        assert_eq!(
            log.iter()
                .filter(|a| matches!(a.event, Event::Detected { .. }))
                .count(),
            1
        );
    }
}

#[test]
fn keep_current_puts_the_active_controller_back_into_mstar() {
    // Section 3.4: under possible false alarms the current mode stays a candidate.
    let bank = paper_bank();
    let cfg = SupervisorConfig {
        keep_current: true,
        policy: Policy::Optimistic,
        beta: Some(14.0),
        ..config(Algorithm::One)
    };
    let mut sup = Supervisor::new(&bank, cfg).unwrap();
    let log = drive(&mut sup, 2100, |k, _, v| fault_at_1000(k, v));
    // Optimistic = argmin J: u5 (zero torque) is the cheapest, so it is tried first again.
    assert_eq!(switches(&log)[0].1, 4);
}

/// With sigma(t_f) kept in M*, M* holds all M controllers, so Theorem 1 needs beta > max[(M-1)
/// (1+chi)chi^(M-1), (M-1)(M-2)chi^(M-2)] = 12 for M = 5: the paper's 6.5 is refused, naming the
/// bound; without keep_current 6.5 is admissible.
#[test]
fn keep_current_refuses_a_beta_theorem1_does_not_admit() {
    let bank = paper_bank();
    for beta in [None, Some(12.0)] {
        let err = Supervisor::new(
            &bank,
            SupervisorConfig {
                keep_current: true,
                beta,
                ..config(Algorithm::One)
            },
        )
        .unwrap_err();
        assert_eq!(
            err,
            supervisor::algorithm::SupervisorError::Parameters(
                dwell::DwellError::BetaInadmissibleKeepCurrent {
                    beta: beta.unwrap_or(6.5),
                    bound: 12.0,
                    candidates: 5
                }
            )
        );
        let msg = err.to_string();
        assert!(
            msg.contains("= 12") && msg.contains("keep_current"),
            "{msg}"
        );
    }
    assert!(Supervisor::new(&bank, config(Algorithm::One)).is_ok());
    assert!(Supervisor::new(
        &bank,
        SupervisorConfig {
            keep_current: true,
            beta: Some(14.0),
            ..config(Algorithm::One)
        }
    )
    .is_ok());
    // A beta override below the paper's bound is refused too.
    assert!(matches!(
        Supervisor::new(
            &bank,
            SupervisorConfig {
                beta: Some(6.0),
                ..config(Algorithm::One)
            }
        ),
        Err(supervisor::algorithm::SupervisorError::Parameters(
            dwell::DwellError::BetaInadmissible { bound, .. }
        )) if bound == 6.0
    ));
}

/// keep_current with every candidate failing its acceptance test: all five controllers are
/// reached, each once, the first four with the dwell of (14) for n = 5 candidates, and only the
/// fifth by the last-candidate rule (the bug: the fourth was "last" while u2 was untried).
#[test]
fn keep_current_reaches_every_candidate_before_the_last_candidate_rule() {
    for algorithm in [Algorithm::One, Algorithm::Two] {
        let cfg = SupervisorConfig {
            keep_current: true,
            policy: Policy::Optimistic,
            beta: Some(14.0),
            ..config(algorithm)
        };
        let mut sup = Supervisor::new(&paper_bank(), cfg).unwrap();
        // V stalls at 1 for every candidate: each dwell ends above e^{-t} V(t_s).
        let log = drive(&mut sup, 4000, |k, _, v| fault_at_1000(k, v));
        // The search (the exhausted fallback after the last candidate failed is not part of it).
        let sw: Vec<_> = switches(&log)
            .into_iter()
            .filter(|s| s.2 != Why::Exhausted)
            .collect();
        let order: Vec<usize> = sw.iter().map(|s| s.1).collect();
        let mut sorted = order.clone();
        sorted.sort();
        assert_eq!(sorted, vec![0, 1, 2, 3, 4], "{algorithm:?}: {order:?}");
        for (n, s) in sw.iter().enumerate() {
            if n < 4 {
                assert_ne!(s.2, Why::LastCandidate, "{algorithm:?} switch {n}: {sw:?}");
                let steps = log
                    .iter()
                    .filter_map(|a| match a.event {
                        Event::Switched { step, .. } if a.tick == s.0 => Some(step),
                        _ => None,
                    })
                    .next()
                    .unwrap();
                assert_eq!(steps, n);
                let b = dwell::budget_for(5, 14.0, 1.0, n).unwrap();
                assert!(s.3.is_some() && b > 0.0);
            } else {
                assert_eq!((s.2, s.3), (Why::LastCandidate, None), "{sw:?}");
            }
        }
        // u5 first (optimistic, zero torque), with the n = 5 budget: B_0 = 14/4 - 1.
        let b0 = dwell::budget_for(5, 14.0, 1.0, 0).unwrap();
        assert_eq!(
            sw[0].3,
            Some((dwell::longest_dwell(b0, 0.0, 2.0) / DT).floor() as u64)
        );
    }
}

/// The V of the active candidate: decays at 2/s (faster than certified) for `good` seconds
/// after its activation, then stalls; the others stay at 1.
fn accepted_then_failing(good: f64) -> impl FnMut(u64, usize, &mut [f64; 5]) {
    let mut last = usize::MAX;
    let mut since = 0u64;
    move |k, active, v| {
        if k < 1000 {
            v[4] = (-2.0 * k as f64 * DT).exp();
            return;
        }
        if active != last {
            last = active;
            since = k;
            return; // the activation tick: V = 1, as the supervisor saw it
        }
        let tau = ((k - since) as f64 * DT).min(good);
        v[active] = (-2.0 * tau).exp();
    }
}

/// The fault episode: candidates pass their acceptance test and are caught again by (6); the
/// search continues over the untried ones, never tries one twice, makes at most M - 1 switches,
/// and ends in the documented outcome (Exhausted, the candidate of smallest J held, no more
/// switches while its alarms go on).
#[test]
fn an_episode_never_tries_a_candidate_twice_and_switches_at_most_m_minus_1_times() {
    for algorithm in [Algorithm::One, Algorithm::Two] {
        for policy in [
            Policy::Pessimistic,
            Policy::Optimistic,
            Policy::Random { seed: 3 },
        ] {
            let cfg = SupervisorConfig {
                policy,
                ..config(algorithm)
            };
            let mut sup = Supervisor::new(&paper_bank(), cfg).unwrap();
            let log = drive(&mut sup, 8000, accepted_then_failing(0.03));
            let sw = switches(&log);
            let search: Vec<usize> = sw
                .iter()
                .filter(|s| s.2 != Why::Exhausted)
                .map(|s| s.1)
                .collect();
            let mut uniq = search.clone();
            uniq.sort();
            uniq.dedup();
            assert_eq!(
                uniq.len(),
                search.len(),
                "{policy:?}: tried twice: {search:?}"
            );
            assert!(search.len() <= 4, "{policy:?}: {search:?}");
            assert!(!search.contains(&4), "sigma(t_f) = u5 never comes back");
            let pruned = log
                .iter()
                .filter(|a| matches!(a.event, Event::Pruned { .. }))
                .count();
            assert_eq!(
                search.len() + pruned,
                4,
                "{policy:?}: every candidate reached"
            );
            assert!(
                log.iter()
                    .any(|a| matches!(a.event, Event::Accepted { .. })),
                "{policy:?}: candidates pass their test and fail later"
            );
            // Out of candidates: the event, then the cheapest candidate other than u5 (J1).
            let ex: Vec<&At> = log
                .iter()
                .filter(|a| matches!(a.event, Event::Exhausted { .. }))
                .collect();
            assert_eq!(ex.len(), 1, "{policy:?}");
            assert!(matches!(
                ex[0].event,
                Event::Exhausted {
                    sigma_f: 4,
                    held: 0,
                    ..
                }
            ));
            assert!(
                sw.iter().all(|s| s.0 <= ex[0].tick),
                "no switch after exhaustion"
            );
            assert_eq!(sup.active(), 0);
            assert!(
                sup.in_episode(),
                "the held candidate keeps failing: the episode stays open"
            );
        }
    }
}

/// A new episode starts only after the held candidate passed its acceptance test and the quiet
/// time went by without an alarm; a detection inside the quiet time continues the episode.
#[test]
fn a_new_episode_starts_only_after_acceptance_and_the_quiet_time() {
    // u2 (first, pessimistic) holds after its acceptance; a second fault at tick 3500, 2.5 s
    // later, is a new episode with sigma(t_f) = u2.
    let cfg = SupervisorConfig {
        quiet_s: 1.0,
        ..config(Algorithm::One)
    };
    let mut sup = Supervisor::new(&paper_bank(), cfg).unwrap();
    let mut since = 0;
    let log = drive(&mut sup, 6000, |k, active, v| {
        if k < 1000 {
            v[4] = (-2.0 * k as f64 * DT).exp();
        } else if active == 1 {
            if since == 0 {
                since = k;
                return;
            }
            // A second fault at tick 3500 kicks V2 back to 1.
            let tau = ((k - since) as f64) * DT;
            v[1] = if k >= 3500 { 1.0 } else { (-2.0 * tau).exp() };
        }
    });
    let acc = log
        .iter()
        .find(|a| matches!(a.event, Event::Accepted { controller: 1, .. }))
        .unwrap()
        .tick;
    let det: Vec<u64> = log
        .iter()
        .filter(|a| matches!(a.event, Event::Detected { .. }))
        .map(|a| a.tick)
        .collect();
    assert!(det.len() >= 2, "{log:?}");
    assert_eq!(det[1], 3500);
    assert!(det[1] > acc + 1000);
    // The second detection opened a new episode: u2 is sigma(t_f), so every other controller,
    // u5 included, is a candidate again; the pessimistic order starts over at u3 (J3 > J4 > J1 > J5).
    let sw = switches(&log);
    let after: Vec<usize> = sw.iter().filter(|s| s.0 >= det[1]).map(|s| s.1).collect();
    assert_eq!(after[0], 2, "{sw:?}");
    assert!(!after.contains(&1));
    assert_eq!(sup.episode().unwrap().0, 1);

    // The same fault, but the quiet time is 5 s: the second detection continues the first
    // episode, so u5 (its sigma(t_f)) and u2 (accepted, then failed) are both excluded.
    let cfg = SupervisorConfig {
        quiet_s: 5.0,
        ..config(Algorithm::One)
    };
    let mut sup = Supervisor::new(&paper_bank(), cfg).unwrap();
    let mut since = 0;
    let log = drive(&mut sup, 6000, |k, active, v| {
        if k < 1000 {
            v[4] = (-2.0 * k as f64 * DT).exp();
        } else if active == 1 {
            if since == 0 {
                since = k;
                return;
            }
            // A second fault at tick 3500 kicks V2 back to 1.
            let tau = ((k - since) as f64) * DT;
            v[1] = if k >= 3500 { 1.0 } else { (-2.0 * tau).exp() };
        }
    });
    let (sigma_f, tried, _) = sup.episode().unwrap();
    assert_eq!(sigma_f, 4);
    assert!(tried & (1 << 1) != 0 && tried & (1 << 4) != 0);
    let sw = switches(&log);
    assert!(sw.iter().filter(|s| s.1 == 1).count() == 1, "{sw:?}");
    assert!(!sw.iter().any(|s| s.1 == 4), "{sw:?}");
}

#[test]
fn a_dwell_below_one_tick_is_an_error_naming_the_minimum_rate() {
    let err = Supervisor::new(
        &paper_bank(),
        SupervisorConfig {
            rate_hz: 400.0,
            ..config(Algorithm::One)
        },
    )
    .unwrap_err();
    let msg = err.to_string();
    // Shortest dwell: step 1 with u3's 18.8439/s, 0.0020 s -> at least 500 Hz.
    assert!(msg.contains("u3") && msg.contains("500 Hz"), "{msg}");
    assert!(Supervisor::new(
        &paper_bank(),
        SupervisorConfig {
            rate_hz: 500.0,
            ..config(Algorithm::One)
        }
    )
    .is_ok());
}

#[test]
fn missing_samples_never_alarm_and_a_dwell_ending_on_one_is_rejected_on_time() {
    let mut sup = Supervisor::new(&paper_bank(), config(Algorithm::Two)).unwrap();
    // 500 ticks of a decaying V5, then 300 missing samples: no alarm while nothing is seen.
    for k in 0..500u64 {
        let mut v = [1.0; 5];
        v[4] = (-2.0 * k as f64 * DT).exp();
        assert!(sup.tick_values(&v, 1.0, &TORQUES).events.is_empty());
    }
    for _ in 0..300 {
        assert!(sup.skip_tick().events.is_empty());
    }
    // Detection, then u2's 24-tick dwell ends on a missing sample.
    let mut v = [1.0; 5];
    let d = sup.tick_values(&v, 1.0, &TORQUES);
    assert!(
        matches!(d.events[0], Event::Detected { controller: 4, .. }),
        "{:?}",
        d.events
    );
    let Event::Switched {
        to: 1,
        dwell_ticks: Some(n),
        ..
    } = d.events[1]
    else {
        panic!("{:?}", d.events)
    };
    for _ in 1..n {
        v[1] = 1.0;
        assert!(sup.tick_values(&v, 1.0, &TORQUES).events.is_empty());
    }
    let d = sup.skip_tick();
    assert!(
        matches!(d.events[0], Event::Rejected { controller: 1, v, .. } if v.is_nan()),
        "{:?}",
        d.events
    );
    // The next candidate is applied on the same tick, without pruning on stale data.
    assert!(
        matches!(
            d.events[1],
            Event::Switched {
                to: 2,
                why: Why::DwellExpired,
                step: 1,
                ..
            }
        ),
        "{:?}",
        d.events
    );
    assert_eq!(d.events.len(), 2);
}

/// A bank whose certificates hold on |theta_l| <= 1 (regional: decay 1, growth as in the
/// paper) with global ones of the same V (decay 0.5, growth doubled).
fn regional_bank() -> Bank {
    let mut bank = paper_bank();
    bank.premise = Some(supervisor::Premise {
        theta_l_max: 1.0,
        guard: 0.01,
        state_index: supervisor::Premise::STATE_INDEX,
    });
    for c in &mut bank.controllers {
        c.global.certificate.decay = 0.5;
        c.global.certificate.growth = 2.0 * c.certificate.growth;
    }
    bank
}

/// The premise is checked on every sample: leaving the region is an event and law (6) then
/// uses the global certificate from a fresh reference (a V that the regional bound would flag
/// is within the global one); back inside while monitoring, the regional one returns.
#[test]
fn leaving_the_region_is_an_event_and_switches_to_the_global_certificates() {
    // V5 decays at 2/s, then, from tick 200 on, at 0.7/s: slower than the regional 1/s (from
    // the activation reference the regional bound is crossed near tick 867), faster than the
    // global 0.5/s.
    let v5 = |k: u64| {
        let t = k as f64 * DT;
        if t < 0.2 {
            (-2.0 * t).exp()
        } else {
            (-0.4 - 0.7 * (t - 0.2)).exp()
        }
    };
    let mut sup = Supervisor::new(&regional_bank(), config(Algorithm::One)).unwrap();
    let mut v = [1.0; 5];
    let mut events = Vec::new();
    for k in 0..3000u64 {
        v[4] = v5(k);
        let theta = if k < 200 { 0.5 } else { 1.2 };
        let d = sup.step_values_at(&v, theta);
        events.extend(d.events.iter().map(|e| (k, *e)));
        sup.add_cost_sample(1.0, &TORQUES);
    }
    assert!(
        matches!(events[0], (200, Event::Premise { inside: false, theta_l, limit }) if theta_l == 1.2 && (limit - 0.99).abs() < 1e-12),
        "{events:?}"
    );
    assert_eq!(
        events.len(),
        1,
        "no alarm under the global bound: {events:?}"
    );
    assert!(!sup.regional());
    assert_eq!(sup.certificate(4).decay, 0.5);

    // The same V inside the region all along: the regional bound (decay 1) fires.
    let mut sup = Supervisor::new(&regional_bank(), config(Algorithm::One)).unwrap();
    let mut detected = None;
    for k in 0..3000u64 {
        v[4] = v5(k);
        let d = sup.step_values_at(&v, 0.5);
        if d.events.iter().any(|e| matches!(e, Event::Detected { .. })) {
            detected = Some(k);
            break;
        }
        sup.add_cost_sample(1.0, &TORQUES);
    }
    let k = detected.unwrap();
    assert!((860..=870).contains(&k), "{k}");

    // Back inside while monitoring: the regional certificates return, with an event.
    let mut sup = Supervisor::new(&regional_bank(), config(Algorithm::One)).unwrap();
    let mut seen = Vec::new();
    for k in 0..400u64 {
        v[4] = (-2.0 * k as f64 * DT).exp();
        let theta = if (100..200).contains(&k) { -1.5 } else { 0.2 };
        let d = sup.step_values_at(&v, theta);
        seen.extend(d.events.iter().map(|e| (k, *e)));
        sup.add_cost_sample(1.0, &TORQUES);
    }
    assert!(
        matches!(
            seen[..],
            [
                (100, Event::Premise { inside: false, .. }),
                (200, Event::Premise { inside: true, .. })
            ]
        ),
        "{seen:?}"
    );
    assert!(sup.regional());
}

/// A dwell that began on the region and continues outside it: the rest of the dwell is
/// re-planned under the global growth rate, so the realized gain of the whole dwell stays within
/// the budget of (14).
#[test]
fn a_dwell_crossing_the_premise_keeps_the_budget_of_eq14() {
    let bank = regional_bank();
    let mut sup = Supervisor::new(&bank, config(Algorithm::One)).unwrap();
    let mut v = [1.0; 5];
    let mut log = Vec::new();
    for k in 0..1100u64 {
        // V5 decays, then a fault kicks it back to 1 at tick 1000: detection there.
        v[4] = if k < 1000 {
            (-2.0 * k as f64 * DT).exp()
        } else {
            1.0
        };
        // u2's regional dwell is 24 ticks from tick 1000; the state leaves at tick 1010.
        let theta = if k < 1010 { 0.5 } else { 1.5 };
        let d = sup.step_values_at(&v, theta);
        log.extend(d.events.iter().map(|e| (k, *e)));
        sup.add_cost_sample(1.0, &TORQUES);
    }
    let ends: Vec<u64> = log
        .iter()
        .filter(|(_, e)| matches!(e, Event::Rejected { controller: 1, .. }))
        .map(|(k, _)| *k)
        .collect();
    assert_eq!(ends.len(), 1, "{log:?}");
    // 10 ticks at 6.2893/s, then the rest at 2 x 6.2893/s: floor((ln B0 - 10 dt m) / (2 m dt)).
    let b0 = dwell::budget(5, 6.5, 1.0, 0).unwrap();
    let m = 6.2893;
    let rest = ((b0.ln() - 10.0 * DT * m) / (2.0 * m) / DT).floor() as u64;
    assert_eq!(ends[0], 1010 + rest, "{log:?}");
    assert!(10.0 * DT * m + rest as f64 * DT * 2.0 * m <= b0.ln());
}
