//! The native update against candle's: gradients, one whole update's new
//! parameters (all four nets and Adam's moments), a broken gradient term
//! caught, RSVG(0)'s whole-episode update, thread-count independence,
//! checkpoint round trip, and the config's bad inputs. Small shapes (B 6,
//! T 5 + burn-in 3) keep it fast.

use std::collections::HashMap;

use candle_core::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::learn::agent::{ActorCritic, Engine, UpdateConfig};
use crate::learn::replay::{Batch, Replay};
use crate::learn::TrainConfig;
use crate::policy::net::NetConfig;

/// Its middle episode is an expert's, and the anchor covers experts alone,
/// so that the anchor's positions differ from the loss mask's.
fn replay() -> Replay {
    let mut r =
        crate::learn::replay::random_replay(&[6, 20, 30], |rng| rng.random_range(-1.0..1.0));
    r.anchor_experts_only(true);
    r
}

fn batch(seed: u64) -> Batch {
    replay()
        .sample_windows(6, 5, 3, &mut ChaCha8Rng::seed_from_u64(seed))
        .unwrap()
}

/// A small-preset agent with an entropy term and the behaviour-cloning
/// anchor (so every path is used).
fn agent(engine: Engine) -> ActorCritic {
    let net = NetConfig::preset("small", true).unwrap();
    let cfg = UpdateConfig {
        engine,
        entropy_coef: 0.2,
        bc_coef: 1.5,
        ..UpdateConfig::default()
    };
    ActorCritic::new(&net, true, cfg, 4).unwrap()
}

/// The largest element-wise difference of two flat buffers relative to
/// the largest magnitude of `a` (at least 1e-3, so all-but-zero
/// gradients compare absolutely).
fn rel_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "buffers of different lengths");
    let scale = a.iter().fold(1e-3f32, |m, v| m.max(v.abs()));
    let d = a
        .iter()
        .zip(b)
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    d / scale
}

/// The worst relative difference, tensor by tensor, of two named maps.
fn worst(a: &HashMap<String, Tensor>, b: &HashMap<String, Tensor>) -> (f32, String) {
    assert_eq!(a.len(), b.len(), "different tensor sets");
    let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    a.iter()
        .map(|(k, t)| (rel_diff(&flat(t), &flat(&b[k])), k.clone()))
        .fold((0.0, String::new()), |m, x| if x.0 > m.0 { x } else { m })
}

/// The native engine's critic and actor gradients against candle's.
fn gradient_errors(native: &mut ActorCritic, candle: &ActorCritic, b: &Batch) -> (f32, f32) {
    let rng = || ChaCha8Rng::seed_from_u64(3);
    let (cc, ca) = candle.candle_grads(b, &mut rng()).unwrap();
    let n = native.native_mut().unwrap();
    let (nc, na) = n.grads(b, &mut rng()).unwrap();
    assert!(cc.iter().any(|v| *v != 0.0) && ca.iter().any(|v| *v != 0.0));
    (rel_diff(&cc, &nc), rel_diff(&ca, &na))
}

/// Every element of both nets' gradients equals candle's to 1e-5 of the
/// largest, burn-in and the entropy term included.
#[test]
fn native_gradients_match_candles() {
    let (mut native, candle) = (agent(Engine::Native), agent(Engine::Candle));
    for seed in [2, 7] {
        let (c, a) = gradient_errors(&mut native, &candle, &batch(seed));
        eprintln!("batch {seed}: gradient differences critic {c:.2e}, actor {a:.2e}");
        assert!(c <= 1e-5, "critic gradient off by {c} (batch {seed})");
        assert!(a <= 1e-5, "actor gradient off by {a} (batch {seed})");
    }
}

/// The mutation check: dropping one term of the actor's gradient (the
/// entropy term's path through the action) is caught by the comparison.
#[test]
fn a_broken_gradient_term_fails_the_comparison() {
    let (mut native, candle) = (agent(Engine::Native), agent(Engine::Candle));
    native.native_mut().unwrap().break_gradient = true;
    let (c, a) = gradient_errors(&mut native, &candle, &batch(2));
    assert!(c <= 1e-5, "the critic's gradient is not broken: {c}");
    assert!(a > 1e-3, "the broken actor gradient passed: {a}");
    // ... and by the whole-update comparison (which runs the native path).
    let mut candle = candle;
    let rng = || ChaCha8Rng::seed_from_u64(12);
    native.update(&batch(2), &mut rng()).unwrap();
    candle.update(&batch(2), &mut rng()).unwrap();
    let (d, name) = worst(&candle.state().unwrap(), &native.state().unwrap());
    assert!(d > 1e-3, "the broken update passed: {name} off by {d}");
}

/// Two whole updates (TD target, both Adam steps with clipping and decay,
/// the soft target update) leave all four nets and both optimisers'
/// moments where candle's leave them, to 1e-5 relative per tensor, and
/// report the same losses.
#[test]
fn native_updates_leave_candles_parameters() {
    let (mut native, mut candle) = (agent(Engine::Native), agent(Engine::Candle));
    for (i, seed) in [2u64, 7].into_iter().enumerate() {
        let b = batch(seed);
        let rng = || ChaCha8Rng::seed_from_u64(10 + seed);
        let ln = native.update(&b, &mut rng()).unwrap();
        let lc = candle.update(&b, &mut rng()).unwrap();
        for (what, x, y) in [
            ("critic", ln.critic, lc.critic),
            ("actor", ln.actor, lc.actor),
            ("q_mean", ln.q_mean, lc.q_mean),
            ("log_std", ln.log_std, lc.log_std),
        ] {
            assert!(
                (x - y).abs() <= 1e-5 * y.abs().max(1.0),
                "{what}: {x} vs {y}"
            );
        }
        let (d, name) = worst(&candle.state().unwrap(), &native.state().unwrap());
        eprintln!("update {i}: worst tensor {name}, {d:.2e}");
        assert!(d <= 1e-5, "update {i}: {name} off by {d}");
    }
    assert_eq!(native.updates, 2);
}

/// RSVG(0) reuses the engine: on whole episodes (no burn-in, shorter
/// episodes masked at the end, BPTT over 30 steps) the gradients are
/// candle's to 1e-5, and one update moves every parameter as candle's
/// does to 1e-7 (1 + the tensor's largest magnitude): a ten-thousandth
/// of the critic's Adam step, or an ulp at 1 (not relative:
/// Adam's first step is about lr sign(g), so elements with |g| near its
/// eps 1e-8 amplify rounding, and a relative measure on tensors that
/// start at zero, as the LSTM biases, would read that as an error).
#[test]
fn a_native_rsvg0_update_matches_candles() {
    let (mut native, mut candle) = (agent(Engine::Native), agent(Engine::Candle));
    let b = replay()
        .sample_episodes(3, &mut ChaCha8Rng::seed_from_u64(4))
        .unwrap();
    let (c, a) = gradient_errors(&mut native, &candle, &b);
    assert!(c <= 1e-5 && a <= 1e-5, "gradients off by {c} / {a}");
    for ac in [&mut native, &mut candle] {
        ac.update(&b, &mut ChaCha8Rng::seed_from_u64(6)).unwrap();
    }
    let (sn, sc) = (native.state().unwrap(), candle.state().unwrap());
    let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    for k in ["actor.", "critic.", "target_actor.", "target_critic."] {
        for (name, t) in sc.iter().filter(|(n, _)| n.starts_with(k)) {
            let (x, y) = (flat(t), flat(&sn[name]));
            let d = x
                .iter()
                .zip(&y)
                .fold(0.0f32, |m, (p, q)| m.max((p - q).abs()));
            let tol = 1e-7 * (1.0 + x.iter().fold(0.0f32, |m, v| m.max(v.abs())));
            assert!(d <= tol, "{name} off by {d}");
        }
    }
}

/// One thread or two: the same bits.
#[test]
fn the_native_update_does_not_depend_on_the_thread_count() {
    let mut runs = Vec::new();
    for threads in [1, 2] {
        let mut ac = agent(Engine::Native);
        ac.set_native_threads(threads);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for seed in [2, 7] {
            ac.update(&batch(seed), &mut rng).unwrap();
        }
        runs.push(ac.state().unwrap());
    }
    for (k, t) in &runs[0] {
        let (a, b) = (t.flatten_all().unwrap(), runs[1][k].flatten_all().unwrap());
        let (a, b) = (a.to_vec1::<f32>().unwrap(), b.to_vec1::<f32>().unwrap());
        assert!(a == b, "{k} differs between 1 and 2 threads");
    }
}

/// A checkpoint of a native run restores into a fresh agent that then
/// makes the same update as the original.
#[test]
fn a_native_checkpoint_restores_the_update_state() {
    let mut a = agent(Engine::Native);
    a.update(&batch(2), &mut ChaCha8Rng::seed_from_u64(1))
        .unwrap();
    let mut b = agent(Engine::Native);
    b.restore(&a.state().unwrap(), a.updates).unwrap();
    for ac in [&mut a, &mut b] {
        ac.update(&batch(7), &mut ChaCha8Rng::seed_from_u64(5))
            .unwrap();
    }
    let (d, name) = worst(&a.state().unwrap(), &b.state().unwrap());
    assert!(d == 0.0, "{name} differs after a restore by {d}");
}

/// An unknown engine is bad input naming the field and the choices; ddpg
/// with the native engine is refused by validation; the default engine
/// stays out of a written config.
#[test]
fn the_engine_knob_rejects_bad_values_and_stays_out_by_default() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.toml");
    std::fs::write(&p, "[update]\nengine = \"cuda\"\n").unwrap();
    let err = crate::fsutil::read_toml::<TrainConfig>(&p).unwrap_err();
    let msg = err.to_string();
    assert!(crate::is_input_error(&err), "{msg}");
    for w in ["engine", "cuda", "candle", "native", "c.toml"] {
        assert!(msg.contains(w), "{w} missing from: {msg}");
    }
    let mut cfg = TrainConfig {
        algo: crate::learn::Algo::Ddpg,
        ..TrainConfig::default()
    };
    cfg.update.engine = Engine::Native;
    let err = cfg.validated().unwrap_err();
    assert!(err.to_string().contains("update.engine"), "{err}");
    assert!(crate::is_input_error(&err), "{err}");
    assert!(!toml::to_string(&TrainConfig::default())
        .unwrap()
        .contains("engine"));
}

/// The actor's Polyak average, on both engines: training is the same as
/// without it (the online nets bit for bit), after one update the average
/// is rate * online + (1 - rate) * the start, it is what a run ships, and
/// a checkpoint restores it.
#[test]
fn the_averaged_actor_follows_the_online_one_without_changing_training() {
    for engine in [Engine::Native, Engine::Candle] {
        let rate = 0.25;
        let averaged = |seed| {
            let mut a = agent(engine);
            a.cfg.actor_average_rate = rate;
            let cfg = a.cfg.clone();
            let mut a = ActorCritic::new(&a.net, true, cfg, seed).unwrap();
            a.set_native_threads(1);
            a
        };
        let (mut plain, mut avg) = (agent(engine), averaged(4));
        let start = avg.actor_tensors().unwrap();
        assert_eq!(worst(&start, &avg.shipped_actor_tensors().unwrap()).0, 0.0);
        for ac in [&mut plain, &mut avg] {
            ac.update(&batch(2), &mut ChaCha8Rng::seed_from_u64(1))
                .unwrap();
        }
        let online = avg.actor_tensors().unwrap();
        assert_eq!(worst(&plain.actor_tensors().unwrap(), &online).0, 0.0);
        let expected: HashMap<String, Tensor> = online
            .iter()
            .map(|(k, o)| {
                let s = &start[k];
                (
                    k.clone(),
                    ((o * rate).unwrap() + (s * (1.0 - rate)).unwrap()).unwrap(),
                )
            })
            .collect();
        let shipped = avg.shipped_actor_tensors().unwrap();
        let (d, name) = worst(&expected, &shipped);
        assert!(d <= 1e-6, "{engine:?}: {name} off by {d}");
        assert!(
            worst(&online, &shipped).0 > 0.0,
            "{engine:?}: the average is the online actor"
        );
        let state = avg.state().unwrap();
        assert!(state.keys().any(|k| k.starts_with("average_actor.")));
        let mut back = averaged(9);
        back.restore(&state, avg.updates).unwrap();
        assert_eq!(
            worst(&shipped, &back.shipped_actor_tensors().unwrap()).0,
            0.0
        );
    }
}
