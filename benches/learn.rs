//! Learning benchmarks: the policy's batch-1 step (LSTM state carried) for
//! the default and paper presets against a hand-written matrix-vector
//! forward of the same weights (the floor), one training update, and
//! environment steps per second in the training loop.
//!
//! `cargo bench --bench learn` (candle on one thread, as `navbridge` runs it).

use criterion::{criterion_group, criterion_main, Criterion};
use navbridge::env::Outcome;
use navbridge::learn::agent::{ActorCritic, UpdateConfig};
use navbridge::learn::replay::{Episode, Replay};
use navbridge::learn::TrainConfig;
use navbridge::observation::{Observation, OBS_DIM};
use navbridge::policy::file::{PolicyCard, TrainingCard};
use navbridge::policy::net::NetConfig;
use navbridge::policy::reference::ReferenceActor;
use navbridge::policy::Policy;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn card(net: &NetConfig) -> PolicyCard {
    PolicyCard::new(
        "frsvg0",
        net,
        &navbridge::env::EnvConfig::default(),
        TrainingCard::default(),
        "bench".into(),
    )
}

fn replay(len: usize) -> Replay {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut r = Replay::new(1_000_000);
    for _ in 0..50 {
        let mut ep = Episode::start([0.5; OBS_DIM]);
        for t in 0..len {
            let o: [f32; OBS_DIM] = std::array::from_fn(|_| rng.random::<f32>());
            let out = if t + 1 == len {
                Outcome::Collision
            } else {
                Outcome::Running
            };
            ep.push(
                [rng.random(), rng.random(), rng.random()],
                rng.random(),
                o,
                out,
            );
        }
        r.push(ep);
    }
    r
}

fn policy_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("policy_step_batch1");
    for preset in ["small", "default", "paper"] {
        let net = NetConfig::preset(preset, true).unwrap();
        let ac = ActorCritic::new(&net, true, UpdateConfig::default(), 0).unwrap();
        let t = ac.actor_tensors().unwrap();
        let mut p = Policy::from_tensors(card(&net), t.clone()).unwrap();
        let mut r = ReferenceActor::new(&net, &t).unwrap();
        let o = Observation([0.4; OBS_DIM]);
        g.bench_function(format!("candle/{preset}"), |b| {
            b.iter(|| p.try_act(&o).unwrap())
        });
        let x = [0.4f32; OBS_DIM + 3];
        g.bench_function(format!("hand_loops/{preset}"), |b| b.iter(|| r.step(&x)));
    }
    g.finish();
}

fn update(c: &mut Criterion) {
    let mut g = c.benchmark_group("training_update");
    g.sample_size(10);
    let r = replay(120);
    let d = TrainConfig::default();
    for (preset, window, burn, batch) in [
        ("small", 8, 8, 32),
        ("default", 8, 8, 32),
        ("default", 16, 8, 32),
        ("paper", 16, 8, 32),
    ] {
        let net = NetConfig::preset(preset, true).unwrap();
        let mut ac = ActorCritic::new(&net, true, d.update.clone(), 0).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        g.bench_function(
            format!("frsvg0/{preset}/B{batch}_T{window}_burn{burn}"),
            |b| {
                b.iter(|| {
                    let batch = r.sample_windows(batch, window, burn, &mut rng).unwrap();
                    navbridge::learn::frsvg0::update(&mut ac, &batch, &mut rng).unwrap()
                })
            },
        );
    }
    let net = NetConfig::preset("default", false).unwrap();
    let mut ac = ActorCritic::new(&net, false, d.update.clone(), 0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    g.bench_function("ddpg/default/B64", |b| {
        b.iter(|| {
            let batch = r.sample_windows(64, 1, 0, &mut rng).unwrap();
            navbridge::learn::ddpg::update(&mut ac, &batch, &mut rng).unwrap()
        })
    });
    g.finish();
}

/// Time per 1000 environment steps of the whole training loop (acting,
/// stepping, world generation, storing, updating) on a short FRSVG(0) run
/// of ENV-I..IV with configs/frsvg0.toml's sizes (small preset, B 32,
/// T 8 + burn-in 8, an update every 4 steps).
fn train_throughput(c: &mut Criterion) {
    let mut g = c.benchmark_group("train_loop");
    g.sample_size(10);
    let dir = tempfile::tempdir().unwrap();
    for (name, warmup) in [("acting_only", usize::MAX), ("acting_and_updates", 200)] {
        g.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut total = std::time::Duration::ZERO;
                for _ in 0..iters {
                    let mut cfg = TrainConfig {
                        episodes: 8,
                        workers: 8,
                        threads: 2,
                        preset: "small".into(),
                        warmup_steps: warmup,
                        checkpoint_every_episodes: 1_000,
                        ..TrainConfig::default()
                    };
                    cfg.frsvg0.window = 8;
                    cfg.frsvg0.burn_in = 8;
                    cfg.frsvg0.update_every = 4;
                    let t = std::time::Instant::now();
                    let s = navbridge::learn::train(cfg, dir.path(), false, &mut |_| {}).unwrap();
                    let el = t.elapsed();
                    // Report time per 1000 env steps.
                    total += el.mul_f64(1000.0 / s.card.training.env_steps as f64);
                }
                total
            })
        });
    }
    g.finish();
}

fn config() -> Criterion {
    // candle follows RAYON_NUM_THREADS; navbridge runs it on one thread.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    Criterion::default()
        .warm_up_time(std::time::Duration::from_secs(1))
        .measurement_time(std::time::Duration::from_secs(3))
}

criterion_group! {
    name = benches;
    config = config();
    targets = policy_step, update, train_throughput
}
criterion_main!(benches);
