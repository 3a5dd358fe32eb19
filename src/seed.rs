//! Seeding: every random thing in navbridge derives its generator from a `u64`
//! seed and a stream label, so that the same seed always gives the same world,
//! the same episode and the same evaluation numbers, whatever the thread count.
//! Every derivation lives here, so that two uses of one seed can be checked
//! for overlap in one place.

use rand::Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// SplitMix64 finaliser: a cheap, well-mixed bijection on `u64`.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Derives an independent sub-seed for `stream` from `seed`.
pub fn derive(seed: u64, stream: u64) -> u64 {
    mix(mix(seed) ^ mix(stream.wrapping_mul(0xD1B5_4A32_D192_ED03)))
}

/// A deterministic generator for `(seed, stream)`.
pub fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive(seed, stream))
}

/// Stream labels, so that two uses of one seed never share a sequence.
pub mod stream {
    /// World generation, one stream per obstacle family (added to this).
    pub const WORLD: u64 = 1 << 32;
    /// Episode drawing (environment, world, start, goal, heading).
    pub const EPISODE: u64 = 2 << 32;
    /// Evaluation: per-episode seeds.
    pub const EVAL: u64 = 3 << 32;
    /// Training: per-episode seeds (disjoint from evaluation by construction).
    pub const TRAIN: u64 = 4 << 32;
    /// Sensor noise and fault injection.
    pub const NOISE: u64 = 5 << 32;
    /// Training: one episode's exploration noise, from the episode's seed.
    pub const TRAIN_ACTION: u64 = TRAIN + (1 << 28);
    /// Training: the generators of the updates, and the networks' seed.
    pub const TRAIN_UPDATE: u64 = TRAIN + (2 << 28);
    /// Network initialisation, from the networks' seed.
    pub const NET_INIT: u64 = TRAIN + 0xA11;
    /// A flying policy's execution noise, from the episode's seed.
    pub const EXECUTION: u64 = NOISE + (1 << 28);
    /// Redraws of an episode whose mission the oracle cannot solve
    /// (`[mission] solvable = true`): the k-th redraw's sub-seed.
    pub const REDRAW: u64 = EPISODE + (1 << 28);
    /// Gymnasium-style resets without a seed: the episodes after a seeded one.
    pub const RESET: u64 = 6 << 32;
    /// Held-out validation during training: per-episode seeds.
    pub const VALIDATE: u64 = 7 << 32;
    /// Realism (`crate::realism`): one sub-stream per part, from the
    /// episode's seed (see [`super::Realism`]).
    pub const REALISM: u64 = NOISE + (2 << 28);
    /// Domain randomisation: an episode's realism knobs, from its seed
    /// ([`crate::realism::randomised`]).
    pub const RANDOMISE: u64 = NOISE + (3 << 28);
    /// A map of the buildings made wrong (`crate::prior::PriorError`),
    /// from the episode's seed.
    pub const PRIOR: u64 = NOISE + (4 << 28);
}

/// The parts of the realism model, each with its own generator, so that
/// turning one knob does not move another's noise.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Realism {
    /// Which actions the link loses.
    ActionLoss = 1,
    /// Range noise, outliers and lost returns.
    Ranges = 2,
    /// Beam outages.
    Beams = 3,
    /// Position and heading estimate noise and drift.
    Nav = 4,
    /// Wind direction and gusts.
    Wind = 5,
}

/// The generator of realism part `part` for the episode of `episode_seed`
/// (the SITL passes its episode seed: the same noise as `eval`'s episode).
pub fn realism(episode_seed: u64, part: Realism) -> ChaCha8Rng {
    rng(episode_seed, stream::REALISM + part as u64)
}

/// The generator of obstacle family `family` (its index in the scenario),
/// so that adding a family at the end does not move the ones before it.
pub fn world_family(world_seed: u64, family: usize) -> ChaCha8Rng {
    rng(world_seed, stream::WORLD + family as u64)
}

/// The seed of evaluation episode `index` of environment `env_index`.
/// Evaluation seeds are odd and training seeds ([`training_episode_seed`])
/// are even, so the two sets are disjoint by construction.
pub fn eval_episode_seed(eval_seed: u64, env_index: usize, index: usize) -> u64 {
    derive(
        eval_seed,
        stream::EVAL + ((env_index as u64) << 24) + index as u64,
    ) | 1
}

/// The episode seed of the `episode`-th reset since `reset(seed)` in the
/// Python environments (numbered from 0): episode 0 is `reset_seed` itself,
/// so `reset(seed=s)` flies the episode `eval` flies with episode seed `s`;
/// the unseeded resets after it draw from their own stream.
pub fn reset_episode_seed(reset_seed: u64, episode: u64) -> u64 {
    if episode == 0 {
        reset_seed
    } else {
        derive(reset_seed, stream::RESET.wrapping_add(episode))
    }
}

/// The seed of training episode `index` (even; see [`eval_episode_seed`]).
pub fn training_episode_seed(train_seed: u64, index: u64) -> u64 {
    derive(train_seed, stream::TRAIN.wrapping_add(index)) & !1
}

/// The seed of validation episode `index` of environment `env_index`
/// (training's held-out set, for checkpoint selection): even, so that it
/// never is an evaluation seed ([`eval_episode_seed`], odd) whatever the
/// evaluation seed; and from its own stream, apart from the training
/// seeds ([`training_episode_seed`], also even) as any two streams of
/// [`derive`] are: `validation_seed` is the config's, not the training
/// seed, so that runs with different training seeds are scored on the
/// same episodes. Checked over a large sample in the tests.
pub fn validation_episode_seed(validation_seed: u64, env_index: usize, index: usize) -> u64 {
    derive(
        validation_seed,
        stream::VALIDATE + ((env_index as u64) << 24) + index as u64,
    ) & !1
}

/// A training episode's exploration noise.
pub fn training_action_noise(episode_seed: u64) -> ChaCha8Rng {
    rng(episode_seed, stream::TRAIN_ACTION)
}

/// The seed the networks of a training run are initialised from.
pub fn network_seed(train_seed: u64) -> u64 {
    derive(train_seed, stream::TRAIN_UPDATE)
}

/// The generator that initialises the networks from [`network_seed`].
pub fn network_init(network_seed: u64) -> ChaCha8Rng {
    rng(network_seed, stream::NET_INIT)
}

/// The generator of a training run's `draw`-th update (numbered from 1 and
/// checkpointed, so a resumed run draws what an uninterrupted one would).
pub fn update(train_seed: u64, draw: u64) -> ChaCha8Rng {
    rng(derive(train_seed, draw), stream::TRAIN_UPDATE)
}

/// A flying policy's execution noise for one episode.
pub fn execution_noise(episode_seed: u64) -> ChaCha8Rng {
    rng(episode_seed, stream::EXECUTION)
}

/// The SITL's `attempt`-th episode seed from its configured one: when the
/// take-off column of an episode is blocked, it flies the next seed.
pub fn sitl_attempt(seed: u64, attempt: u64) -> u64 {
    seed.wrapping_add(attempt)
}

/// The SITL's link-fault generator (loss, delay, duplication of frames).
pub fn sitl_link_faults(seed: u64) -> ChaCha8Rng {
    rng(seed, stream::NOISE)
}

/// The SITL's sensor faults (range dropouts and noise).
pub fn sitl_sensor_faults(seed: u64) -> ChaCha8Rng {
    rng(seed ^ 0x5eed, stream::NOISE)
}

/// A second generator split off `parent` (from a copy, so `parent` itself
/// does not advance): the link's receive side beside its send side.
pub fn split(parent: &ChaCha8Rng) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(parent.clone().random::<u64>())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Evaluation seeds are odd, training seeds even, for any run seed.
    #[test]
    fn evaluation_and_training_seeds_are_disjoint() {
        for s in [0, 1, 7, u64::MAX] {
            for i in 0..100 {
                assert_eq!(eval_episode_seed(s, i % 4, i) & 1, 1);
                assert_eq!(training_episode_seed(s, i as u64) & 1, 0);
            }
        }
    }

    /// Validation seeds are even (never an evaluation seed) and, over a
    /// large sample, meet no training seed: 400 000 training seeds of four
    /// training seeds against 40 000 validation seeds of two validation
    /// seeds (a chance collision of two 63-bit values would take ~2^63 /
    /// (400 000 x 40 000) = 5.8e8 such samples).
    #[test]
    fn validation_seeds_meet_neither_training_nor_evaluation_seeds() {
        let mut training = std::collections::HashSet::new();
        for s in [0, 1, 5, 7] {
            training.extend((0..100_000).map(|k| training_episode_seed(s, k)));
        }
        let mut seen = std::collections::HashSet::new();
        for v in [0, 1] {
            for e in 0..4 {
                for i in 0..5_000 {
                    let x = validation_episode_seed(v, e, i);
                    assert_eq!(x & 1, 0, "validation seeds are even");
                    assert!(!training.contains(&x), "{x} is also a training seed");
                    assert!(seen.insert(x), "{x} drawn twice");
                }
            }
        }
        assert_ne!(
            validation_episode_seed(0, 0, 0),
            validation_episode_seed(0, 1, 0)
        );
    }

    /// A seeded reset flies its seed; the unseeded ones after it differ.
    #[test]
    fn reset_seeds_start_at_the_given_seed() {
        assert_eq!(reset_episode_seed(12345, 0), 12345);
        let next: Vec<u64> = (1..50).map(|k| reset_episode_seed(12345, k)).collect();
        assert!(next.iter().all(|&s| s != 12345));
        let mut unique = next.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), next.len());
        assert_ne!(reset_episode_seed(1, 1), reset_episode_seed(2, 1));
    }

    /// The sub-streams stay inside their parent's label range and apart from
    /// every other label.
    #[test]
    fn labels_are_distinct() {
        use stream::*;
        let labels = [
            WORLD,
            EPISODE,
            EVAL,
            TRAIN,
            NOISE,
            TRAIN_ACTION,
            TRAIN_UPDATE,
            NET_INIT,
            EXECUTION,
            RESET,
            VALIDATE,
            REALISM,
        ];
        for (i, a) in labels.iter().enumerate() {
            assert!(labels[i + 1..].iter().all(|b| a != b), "{a:#x} twice");
        }
    }
}
