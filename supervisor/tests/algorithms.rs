//! Algorithms 1 and 2 on scripted V sequences: the supervisor is fed `V_i(x_k)` directly
//! (`Supervisor::step_values`), so every decision is checked against (6), (14), (16), (17).

use nalgebra::{Matrix4, RowVector4};
use supervisor::design::DesignSettings;
use supervisor::{
    dwell, Algorithm, Bank, Certificate, Controller, Event, Policy, Reference, Supervisor,
    SupervisorConfig, Why,
};

const RATE: f64 = 1000.0;
const DT: f64 = 1.0 / RATE;

/// A bank with the paper's growth rates under fault 1 for u2, u3, u4 (section 5).
fn paper_bank() -> Bank {
    let growth = [1.0, 6.2893, 18.8439, 1.4031, 2.0];
    let controllers = (0..5)
        .map(|i| Controller {
            name: format!("u{}", i + 1),
            mode: format!("mode{}", i + 1),
            gain: RowVector4::zeros(),
            h: Matrix4::identity(),
            certificate: Certificate {
                decay: 1.0,
                growth: growth[i],
                prune: 2.0,
                gamma: 0.0,
                gamma_growth: 0.0,
                gamma_prune: 0.0,
            },
            rates: vec![0.0; 5],
            prune_rates: vec![0.0; 5],
        })
        .collect();
    Bank {
        controllers,
        healthy: 4,
        chi: 1.0,
        beta: 6.5,
        dbar: 0.0,
        design: DesignSettings {
            method: DesignSettings::METHOD.into(),
            alpha: 1.0,
            q: [1.0; 4],
            r: 1.0,
            disturbance_split: 0.1,
            growth_floor: 0.1,
            beta: 6.5,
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
        ..config(Algorithm::One)
    };
    let mut sup = Supervisor::new(&bank, cfg).unwrap();
    let log = drive(&mut sup, 2100, |k, _, v| fault_at_1000(k, v));
    // Optimistic = argmin J: u5 (zero torque) is the cheapest, so it is tried first again.
    assert_eq!(switches(&log)[0].1, 4);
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
