//! A short FRSVG(0) run on an easy world must clearly beat a random policy
//! on evaluation seeds (disjoint from the training seeds).

use navbridge::controller::Controller;
use navbridge::env::EnvConfig;
use navbridge::eval::{evaluate, summarize, EvalConfig};
use navbridge::learn::{Stage, TrainConfig};
use navbridge::observation::Observation;
use navbridge::policy::Policy;
use navbridge::vehicle::Action;
use navbridge::world::generate::Knobs;
use navbridge::world::EnvKind;
use rand::{Rng, SeedableRng};

struct Random(rand_chacha::ChaCha8Rng);

impl Controller for Random {
    fn reset(&mut self) {}
    fn act(&mut self, _: &Observation) -> Action {
        std::array::from_fn(|_| self.0.random_range(-1.0..1.0))
    }
    fn name(&self) -> String {
        "random".into()
    }
}

#[test]
fn a_short_run_on_an_easy_world_beats_a_random_policy() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    // An empty 224 m x 224 m world (scale 0.05), missions of 34-89 m, a
    // 4 m goal radius and 60 s to get there (1.5 m/s on average at most).
    let (density, scale, max_time_s, goal_radius_m) = (0.0, 0.05, 60.0, 4.0);
    let env = EnvConfig {
        goal_radius_m,
        ..EnvConfig::default()
    };
    let mut cfg = TrainConfig {
        envs: "I".into(),
        preset: "small".into(),
        episodes: SMOKE_EPISODES,
        workers: 8,
        threads: 2,
        seed: 1,
        env: env.clone(),
        warmup_steps: 500,
        checkpoint_every_episodes: 1_000_000,
        curriculum: vec![Stage {
            until_episode: u64::MAX,
            density,
            scale,
            max_time_s: Some(max_time_s),
        }],
        ..TrainConfig::default()
    };
    cfg.frsvg0.batch = 16;
    cfg.frsvg0.window = 8;
    cfg.frsvg0.burn_in = 4;
    cfg.frsvg0.update_every = 2;
    cfg.update.actor_lr = 1e-3;
    cfg.update.tau = 0.01;
    cfg.update.critic_weight_decay = 0.0;
    cfg.update.entropy_coef = 0.2;
    // The native engine: the candle path's update costs twice its time
    // (docs/benchmarks.md), and this is CI's longest test; the candle path
    // learns in tests/learn.rs and the native one matches its gradients.
    cfg.update.engine = navbridge::learn::agent::Engine::Native;
    let dir = tempfile::tempdir().unwrap();
    let summary = navbridge::learn::train(cfg, dir.path(), false, &mut |_| {}).unwrap();
    let policy = Policy::load(&summary.policy).unwrap();
    let ecfg = EvalConfig {
        scenarios: vec![EnvKind::I.scenario()],
        episodes: 40,
        seed: 3,
        knobs: Knobs { density, scale },
        env: EnvConfig { max_time_s, ..env },
        keep_trajectories: 0,
        prior: None,
    };
    let learned = summarize(
        &ecfg,
        "p",
        "frsvg0",
        &evaluate(&ecfg, || Box::new(policy.clone()), &|| {}).unwrap(),
    );
    let random = summarize(
        &ecfg,
        "r",
        "random",
        &evaluate(
            &ecfg,
            || Box::new(Random(rand_chacha::ChaCha8Rng::seed_from_u64(4))),
            &|| {},
        )
        .unwrap(),
    );
    eprintln!(
        "learned: success {:.2} return {:.1}; random: success {:.2} return {:.1}",
        learned.average.success_rate,
        learned.average.mean_return,
        random.average.success_rate,
        random.average.mean_return
    );
    // Measured (2026-12-17, the release CLI reproduces this test bit for
    // bit: `train` with the same config, then `eval --envs I --episodes
    // 40 --seed 3 --density 0 --scale 0.05`): seed 1 after 200 / 250 / 300
    // episodes, success 0.00 / 0.225 / 1.00 and return -4.7 / 30.2 / 142.2;
    // random 0.00 and -74.3. At this budget learning is seed-sensitive:
    // seeds 2 and 3 still hover at 300 episodes (success 0, return above
    // random's), and the LSTM's faster tanh (1e1a3bc), equal to 2e-7, moved
    // seed 1 at 200 episodes from 0.53 to 0.00. So this guards seed 1's
    // run, not every seed's (docs/learning.md, "The smoke test").
    assert!(
        learned.average.success_rate >= random.average.success_rate + 0.1,
        "learned {:?} vs random {:?}",
        learned.average,
        random.average
    );
    assert!(learned.average.mean_return > random.average.mean_return + 30.0);
}

const SMOKE_EPISODES: u64 = 250;
