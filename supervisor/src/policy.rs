//! Cost policies that order the candidates (Remark 4, (13) and (15)).
//!
//! `J_i(t) = int_0^t |x|^2 + w u_i^2 ds` is integrated by the supervisor from every
//! candidate torque `u_i` (what controller i *would* apply), with the rectangle rule on the
//! tick grid. Ties go to the lowest index.

use rand_xoshiro::rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Which candidate of M* is tried next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Policy {
    /// `argmax J_i`, the paper's choice (13): the most expensive candidate first.
    Pessimistic,
    /// `argmin J_i`.
    Optimistic,
    /// Most likely fault mode first, from prior probabilities (indexed by controller).
    Probability {
        priors: [f64; crate::bank::MAX_CONTROLLERS],
    },
    /// Uniform over M*, reproducible: the choices draw from the stream
    /// `Xoshiro256PlusPlus::seed_from_u64(seed)`, one `next_u64` per choice, in the order the
    /// supervisor makes them (see [`draw_below`]).
    Random { seed: u64 },
}

/// The random policy's generator, seeded from [`Policy::Random`]'s seed (any generator for
/// the other policies: they never draw).
pub(crate) fn generator(policy: &Policy) -> Xoshiro256PlusPlus {
    match *policy {
        Policy::Random { seed } => Xoshiro256PlusPlus::seed_from_u64(seed),
        _ => Xoshiro256PlusPlus::seed_from_u64(0),
    }
}

/// A uniform index in `0..n` from one draw `r` of the stream: `floor(r n / 2^64)` (the
/// multiply-shift map; its bias, at most `n / 2^64`, is far below anything a campaign sees).
pub(crate) fn draw_below(r: u64, n: u64) -> u64 {
    ((u128::from(r) * u128::from(n)) >> 64) as u64
}

/// Chooses among the set bits of `mstar`. `rng` is the policy's generator (drawn from only
/// by [`Policy::Random`]).
pub(crate) fn choose(
    policy: &Policy,
    mstar: u32,
    cost: &[f64],
    rng: &mut Xoshiro256PlusPlus,
) -> Option<usize> {
    if mstar == 0 {
        return None;
    }
    let members = || (0..32usize).filter(move |i| mstar & (1 << i) != 0);
    let best_by = |score: &dyn Fn(usize) -> f64| {
        let mut best: Option<(usize, f64)> = None;
        for i in members() {
            let v = score(i);
            if best.is_none_or(|(_, b)| v > b) {
                best = Some((i, v));
            }
        }
        best.map(|(i, _)| i)
    };
    match policy {
        Policy::Pessimistic => best_by(&|i| cost[i]),
        Policy::Optimistic => best_by(&|i| -cost[i]),
        Policy::Probability { priors } => best_by(&|i| priors[i]),
        Policy::Random { .. } => {
            let n = mstar.count_ones() as u64;
            let pick = draw_below(rng.next_u64(), n);
            members().nth(pick as usize)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pessimistic_and_optimistic_pick_extremes_within_mstar() {
        let cost = [5.0, 9.0, 1.0, 7.0];
        let mut rng = generator(&Policy::Pessimistic);
        let mstar = 0b1101; // {0, 2, 3}
        assert_eq!(
            choose(&Policy::Pessimistic, mstar, &cost, &mut rng),
            Some(3)
        );
        assert_eq!(choose(&Policy::Optimistic, mstar, &cost, &mut rng), Some(2));
        assert_eq!(choose(&Policy::Pessimistic, 0, &cost, &mut rng), None);
    }

    #[test]
    fn ties_go_to_the_lowest_index() {
        let cost = [1.0; 4];
        let mut rng = generator(&Policy::Pessimistic);
        assert_eq!(
            choose(&Policy::Pessimistic, 0b1110, &cost, &mut rng),
            Some(1)
        );
        assert_eq!(
            choose(&Policy::Optimistic, 0b1100, &cost, &mut rng),
            Some(2)
        );
    }

    #[test]
    fn probability_policy_follows_priors() {
        let mut priors = [0.0; crate::bank::MAX_CONTROLLERS];
        priors[..4].copy_from_slice(&[0.1, 0.4, 0.2, 0.3]);
        let mut rng = generator(&Policy::Pessimistic);
        let p = Policy::Probability { priors };
        assert_eq!(choose(&p, 0b1111, &[0.0; 4], &mut rng), Some(1));
        assert_eq!(choose(&p, 0b1101, &[0.0; 4], &mut rng), Some(3));
    }

    #[test]
    fn random_policy_is_reproducible_and_stays_in_mstar() {
        let draw = |seed: u64| {
            let mut rng = generator(&Policy::Random { seed });
            (0..64)
                .map(|_| {
                    choose(&Policy::Random { seed }, 0b1011_0110, &[0.0; 8], &mut rng).unwrap()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(draw(7), draw(7));
        assert_ne!(draw(7), draw(8));
        let picks = draw(7);
        assert!(picks.iter().all(|i| [1, 2, 4, 5, 7].contains(i)));
        for i in [1, 2, 4, 5, 7] {
            assert!(picks.contains(&i), "candidate {i} never drawn");
        }
    }

    #[test]
    fn the_random_stream_is_xoshiro256plusplus_seeded_from_the_seed() {
        // The documented stream: draw j of the policy is output j of
        // Xoshiro256PlusPlus::seed_from_u64(seed), mapped to 0..n by multiply-shift.
        let mut reference = Xoshiro256PlusPlus::seed_from_u64(42);
        let mut rng = generator(&Policy::Random { seed: 42 });
        for _ in 0..32 {
            let want = draw_below(reference.next_u64(), 3) as usize;
            let got = choose(&Policy::Random { seed: 42 }, 0b111, &[0.0; 3], &mut rng);
            assert_eq!(got, Some(want));
        }
        assert_eq!(draw_below(u64::MAX, 5), 4);
        assert_eq!(draw_below(0, 5), 0);
    }
}
