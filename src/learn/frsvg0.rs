//! FRSVG(0), the paper's Algorithm 1: a recurrent stochastic actor and a
//! recurrent critic, updated online while episodes run. Read top to
//! bottom: its knobs, its networks, and when it updates on what (the
//! update itself, the same for the three algorithms, is
//! [`ActorCritic::update`]).
//! The harness around it (workers, replay, checkpoints, metrics) is in
//! [`train`](super::train) and shared with the other algorithms.

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::learn::agent::{ActorCritic, Losses};
use crate::learn::replay::Replay;
use crate::learn::{Algorithm, StepSchedule};

/// FRSVG(0)'s own knobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Windows per minibatch (N).
    pub batch: usize,
    /// Steps per window that carry a loss (T).
    pub window: usize,
    /// Steps before each window that only rebuild the recurrent state.
    pub burn_in: usize,
    /// Environment steps between updates (k).
    pub update_every: usize,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            batch: 32,
            window: 16,
            burn_in: 8,
            update_every: 16,
        }
    }
}

/// Networks: actor pi(h, nu) = tanh(mu(h) + sigma(h) nu) and critic
/// Q(h, a), both with an LSTM over the history h_t = (o_0, a_0, .., o_t);
/// target copies pi' and Q' (built by [`ActorCritic::new`]).
#[derive(Debug, Clone)]
pub struct Frsvg0 {
    cfg: Config,
    schedule: StepSchedule,
}

impl Frsvg0 {
    /// From its config.
    pub fn new(cfg: Config) -> Self {
        Frsvg0 {
            schedule: StepSchedule::new(cfg.update_every),
            cfg,
        }
    }
}

impl Algorithm for Frsvg0 {
    fn name(&self) -> &'static str {
        "frsvg0"
    }

    fn recurrent(&self) -> bool {
        true
    }

    fn stochastic(&self) -> bool {
        true
    }

    /// Every k environment steps (counted over all workers), one update
    /// from windows drawn uniformly from the replay.
    fn after_steps(
        &mut self,
        ac: &mut ActorCritic,
        replay: &Replay,
        steps: usize,
        rng: &mut dyn FnMut() -> ChaCha8Rng,
    ) -> candle_core::Result<Vec<Losses>> {
        let c = &self.cfg;
        (0..self.schedule.due(steps))
            .map(|_| {
                let mut r = rng();
                let batch = replay.sample_windows(c.batch, c.window, c.burn_in, &mut r)?;
                ac.update(&batch, &mut r)
            })
            .collect()
    }

    fn pending_steps(&self) -> usize {
        self.schedule.pending()
    }

    fn set_pending_steps(&mut self, steps: usize) {
        self.schedule.set_pending(steps);
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::learn::agent::UpdateConfig;
    use crate::learn::TrainConfig;
    use crate::policy::net::{LstmKernel, NetConfig};

    fn replay() -> Replay {
        crate::learn::replay::random_replay(&[30, 45, 60], |rng| rng.random())
    }

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() <= 1e-5 * a.abs().max(1.0)
    }

    /// Whole-update check of `[update] lstm = "fused"` against candle on
    /// configs/frsvg0.toml's sizes: the same critic loss and, for every
    /// parameter of both nets, the same gradient (sum of magnitudes) to
    /// 1e-5 relative, burn-in included.
    #[test]
    fn fused_update_has_candles_losses_and_gradients() {
        let net = NetConfig::preset("small", true).unwrap();
        let ac = |lstm| {
            let cfg = UpdateConfig {
                lstm,
                entropy_coef: 0.2,
                ..UpdateConfig::default()
            };
            ActorCritic::new(&net, true, cfg, 4).unwrap()
        };
        let (old, new) = (ac(LstmKernel::Candle), ac(LstmKernel::Fused));
        let batch = replay()
            .sample_windows(8, 8, 8, &mut ChaCha8Rng::seed_from_u64(2))
            .unwrap();
        let rng = || ChaCha8Rng::seed_from_u64(3);
        let (lo, ln) = (
            old.critic_loss(&batch, &mut rng()).unwrap(),
            new.critic_loss(&batch, &mut rng()).unwrap(),
        );
        assert!(close(lo, ln), "critic loss {lo} vs {ln}");
        let pairs = [
            (
                old.critic_grads(&batch, &mut rng()),
                new.critic_grads(&batch, &mut rng()),
            ),
            (
                old.actor_grads(&batch, &mut rng()),
                new.actor_grads(&batch, &mut rng()),
            ),
        ];
        for (a, b) in pairs {
            let (a, b) = (a.unwrap(), b.unwrap());
            assert_eq!(a.len(), b.len());
            for (name, ga) in &a {
                let (ga, gb) = (ga.unwrap_or(0.0), b[name].unwrap_or(0.0));
                assert!(close(ga, gb), "{name}: |grad| sums {ga} vs {gb}");
                if name.starts_with("lstm.weight") {
                    assert!(ga > 0.0, "{name} gets no gradient");
                }
            }
        }
    }

    /// An unknown kernel name is bad input that names the field and the
    /// choices.
    #[test]
    fn an_unknown_lstm_kernel_is_rejected_with_the_choices() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        std::fs::write(&p, "[update]\nlstm = \"cuda\"\n").unwrap();
        let err = crate::fsutil::read_toml::<TrainConfig>(&p).unwrap_err();
        let msg = err.to_string();
        assert!(crate::is_input_error(&err), "{msg}");
        for w in ["lstm", "cuda", "candle", "fused", "c.toml"] {
            assert!(msg.contains(w), "{w} missing from: {msg}");
        }
    }

    #[test]
    fn the_default_kernel_stays_out_of_a_written_config() {
        let text = toml::to_string(&TrainConfig::default()).unwrap();
        assert!(!text.contains("lstm"), "{text}");
        let mut cfg = TrainConfig::default();
        cfg.update.lstm = LstmKernel::Fused;
        let text = toml::to_string(&cfg).unwrap();
        let back: TrainConfig = toml::from_str(&text).unwrap();
        assert_eq!(back.update.lstm, LstmKernel::Fused, "{text}");
    }
}
