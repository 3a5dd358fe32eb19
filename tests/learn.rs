//! Learning, piece by piece: the update on a fixed batch, gradients, the
//! terminal mask, and the policy file round trip.

use std::collections::HashMap;

use candle_core::Tensor;
use navbridge::env::Outcome;
use navbridge::learn::agent::{ActorCritic, UpdateConfig};
use navbridge::learn::replay::{Episode, Replay};
use navbridge::observation::{Observation, OBS_DIM};
use navbridge::policy::file::{self, PolicyCard, TrainingCard};
use navbridge::policy::net::NetConfig;
use navbridge::policy::reference::ReferenceActor;
use navbridge::policy::Policy;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn tiny(recurrent: bool) -> NetConfig {
    NetConfig {
        preset: "custom".into(),
        fc1: 24,
        fc2: 20,
        core: 16,
        ..NetConfig::preset("small", recurrent).unwrap()
    }
}

fn synthetic_replay(seed: u64) -> Replay {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut r = Replay::new(100_000);
    for e in 0..12 {
        let len = 5 + e * 3;
        let mut ep = Episode::start([0.5; OBS_DIM]);
        for t in 0..len {
            let o: [f32; OBS_DIM] = std::array::from_fn(|_| rng.random::<f32>());
            let a = [
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ];
            let out = if t + 1 == len {
                if e % 2 == 0 {
                    Outcome::Collision
                } else {
                    Outcome::Trapped
                }
            } else {
                Outcome::Running
            };
            ep.push(a, o[0] - 0.5 + a[0], o, out);
        }
        r.push(ep);
    }
    r
}

#[test]
fn critic_loss_decreases_on_a_fixed_batch() {
    let replay = synthetic_replay(1);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let batch = replay.sample_windows(16, 6, 3, &mut rng).unwrap();
    let cfg = UpdateConfig {
        critic_lr: 3e-3,
        ..UpdateConfig::default()
    };
    let mut ac = ActorCritic::new(&tiny(true), true, cfg, 3).unwrap();
    let before = ac
        .critic_loss(&batch, &mut ChaCha8Rng::seed_from_u64(9))
        .unwrap();
    for _ in 0..60 {
        ac.update(&batch, &mut ChaCha8Rng::seed_from_u64(9))
            .unwrap();
    }
    let after = ac
        .critic_loss(&batch, &mut ChaCha8Rng::seed_from_u64(9))
        .unwrap();
    assert!(after < 0.5 * before, "critic loss {before} -> {after}");
}

#[test]
fn gradients_reach_every_parameter() {
    for recurrent in [true, false] {
        let replay = synthetic_replay(4);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let batch = if recurrent {
            replay.sample_windows(8, 6, 4, &mut rng).unwrap()
        } else {
            replay.sample_windows(8, 1, 0, &mut rng).unwrap()
        };
        let ac = ActorCritic::new(&tiny(recurrent), recurrent, UpdateConfig::default(), 6).unwrap();
        let cg = ac.critic_grads(&batch, &mut rng).unwrap();
        let ag = ac.actor_grads(&batch, &mut rng).unwrap();
        assert!(cg.len() >= 8 && ag.len() >= 8);
        for (name, g) in cg.iter().chain(ag.iter()) {
            if !recurrent && name.starts_with("log_std") {
                // DDPG's actor is deterministic: its log-std head is unused.
                assert!(g.is_none_or(|g| g == 0.0), "{name}");
                continue;
            }
            let g =
                g.unwrap_or_else(|| panic!("no gradient reaches {name} (recurrent {recurrent})"));
            assert!(g > 0.0 && g.is_finite(), "gradient of {name} is {g}");
        }
    }
}

#[test]
fn burn_in_gets_no_gradient_but_the_window_backpropagates_through_time() {
    // A loss at the window's last step reaches the input of its first step
    // (BPTT), and nothing before the detach point.
    let replay = synthetic_replay(7);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let batch = replay.sample_windows(4, 5, 3, &mut rng).unwrap();
    let net = tiny(true);
    let ac = ActorCritic::new(&net, true, UpdateConfig::default(), 1).unwrap();
    let x = candle_core::Var::from_tensor(
        &navbridge::policy::net::inputs(&net, &batch.obs, &batch.prev).unwrap(),
    )
    .unwrap();
    let s = batch.mask.dim(1).unwrap();
    let out = ac
        .actor
        .seq(&x.as_tensor().narrow(1, 0, s).unwrap(), None, batch.burn_in)
        .unwrap();
    let last = out.mu.narrow(1, s - 1, 1).unwrap().sum_all().unwrap();
    let g = last.backward().unwrap();
    let gx = g
        .get(x.as_tensor())
        .unwrap()
        .abs()
        .unwrap()
        .sum(2)
        .unwrap()
        .sum(0)
        .unwrap();
    let gx: Vec<f32> = gx.to_vec1().unwrap();
    if batch.burn_in > 0 {
        assert!(
            gx[..batch.burn_in].iter().all(|v| *v == 0.0),
            "burn-in got gradient: {gx:?}"
        );
    }
    assert!(
        gx[batch.burn_in] > 0.0,
        "no BPTT to the window's first step: {gx:?}"
    );
}

#[test]
fn terminal_stops_bootstrapping_and_truncation_does_not() {
    let mut ep_term = Episode::start([0.3; OBS_DIM]);
    ep_term.push([0.1, 0.2, 0.3], 2.0, [0.7; OBS_DIM], Outcome::Collision);
    assert!(ep_term.terminal);
    let mut ep_trunc = Episode::start([0.3; OBS_DIM]);
    ep_trunc.push([0.1, 0.2, 0.3], 2.0, [0.7; OBS_DIM], Outcome::Trapped);
    assert!(!ep_trunc.terminal, "a time limit is not a terminal state");
    let mut ep_succ = Episode::start([0.3; OBS_DIM]);
    ep_succ.push([0.1, 0.2, 0.3], 2.0, [0.7; OBS_DIM], Outcome::Success);
    assert!(ep_succ.terminal);
    let ac = ActorCritic::new(&tiny(true), true, UpdateConfig::default(), 11).unwrap();
    let target = |ep: &Episode| -> f32 {
        let mut r = Replay::new(100);
        r.push(ep.clone());
        let b = r
            .sample_episodes(1, &mut ChaCha8Rng::seed_from_u64(0))
            .unwrap();
        let y: Vec<Vec<f32>> = ac
            .td_targets(&b, &mut ChaCha8Rng::seed_from_u64(0))
            .unwrap()
            .to_vec2()
            .unwrap();
        y[0][0]
    };
    assert_eq!(target(&ep_term), 2.0);
    assert_eq!(target(&ep_succ), 2.0);
    let y = target(&ep_trunc);
    assert!(
        (y - 2.0).abs() > 1e-6,
        "truncated step must bootstrap: y = {y}"
    );
}

fn card(net: &NetConfig) -> PolicyCard {
    PolicyCard::new(
        "frsvg0",
        net,
        &navbridge::env::EnvConfig::default(),
        TrainingCard::default(),
        "test".into(),
    )
}

#[test]
fn policy_file_round_trip_gives_bit_identical_actions() {
    let dir = tempfile::tempdir().unwrap();
    for recurrent in [true, false] {
        let net = tiny(recurrent);
        let ac = ActorCritic::new(&net, recurrent, UpdateConfig::default(), 21).unwrap();
        // Perturb the heads so that actions are far from zero.
        let mut t: HashMap<String, Tensor> = ac.actor_tensors().unwrap();
        for k in ["mu.weight", "mu.bias"] {
            let v = t[k].clone();
            t.insert(k.into(), (v * 300.0).unwrap());
        }
        let path = dir.path().join(format!("p{recurrent}.safetensors"));
        let c = file::save(&path, &t, &card(&net)).unwrap();
        let mut a = Policy::from_tensors(c, t.clone()).unwrap();
        let mut b = Policy::load(&path).unwrap();
        let mut r = ReferenceActor::new(&net, &t).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut prev = [0.0f32; 3];
        let mut moved = false;
        for _ in 0..40 {
            let o = Observation(std::array::from_fn(|_| rng.random::<f32>()));
            let x = a.try_act(&o).unwrap();
            let y = b.try_act(&o).unwrap();
            assert_eq!(
                x.map(f32::to_bits),
                y.map(f32::to_bits),
                "loaded policy differs"
            );
            let mut inp = o.0[..net.obs_dim].to_vec();
            if recurrent {
                inp.extend_from_slice(&prev);
            }
            let z = r.step(&inp);
            for k in 0..3 {
                assert!(
                    (x[k] - z[k]).abs() < 1e-4,
                    "candle {x:?} vs hand-written {z:?}"
                );
            }
            moved |= x.iter().any(|v| v.abs() > 0.05);
            prev = x;
        }
        assert!(
            moved,
            "actions stayed near zero; the test would prove nothing"
        );
        // Reset clears the memory: the first action repeats.
        use navbridge::controller::Controller;
        let o = Observation([0.5; OBS_DIM]);
        a.reset();
        let first = a.act(&o);
        a.act(&o);
        a.reset();
        assert_eq!(first, a.act(&o));
    }
}

#[test]
fn sampled_execution_is_seeded_per_episode_and_differs_from_the_mean() {
    use navbridge::controller::Controller;
    use navbridge::policy::Execution;
    let net = tiny(true);
    let ac = ActorCritic::new(&net, true, UpdateConfig::default(), 5).unwrap();
    let t = ac.actor_tensors().unwrap();
    let base = Policy::from_tensors(card(&net), t).unwrap();
    let fly = |p: &mut Policy, seed: u64| -> Vec<[u32; 3]> {
        p.reset();
        p.seed_episode(seed);
        (0..20)
            .map(|i| {
                let o = Observation([0.1 * (i % 7) as f32; OBS_DIM]);
                p.try_act(&o).unwrap().map(f32::to_bits)
            })
            .collect()
    };
    let mut mean = base.clone();
    let mut sampled = base.with_execution(Execution::Sample);
    assert_eq!(sampled.name(), "frsvg0 (sampled)");
    let a = fly(&mut sampled, 11);
    let b = fly(&mut sampled, 11);
    let c = fly(&mut sampled, 12);
    assert_eq!(a, b, "the same episode seed must give the same actions");
    assert_ne!(a, c, "another episode seed must give other actions");
    assert_ne!(a, fly(&mut mean, 11), "sampling must move the actions");
    assert_eq!(
        fly(&mut mean, 11),
        fly(&mut mean, 12),
        "the mean ignores the seed"
    );
    assert_eq!("sample".parse::<Execution>().unwrap(), Execution::Sample);
    assert!("median".parse::<Execution>().is_err());
}

/// metrics.csv without its wall-time column.
fn curve_without_wall_time(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut f: Vec<&str> = l.split(',').collect();
            f.remove(3);
            f.join(",")
        })
        .collect()
}

/// A training run small enough for a test: ENV-I shrunk to 5 % of its
/// area with no obstacles, the small network, one thread, short windows.
fn small_run() -> navbridge::learn::TrainConfig {
    use navbridge::learn::{Stage, TrainConfig};
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let mut cfg = TrainConfig {
        envs: "I".into(),
        preset: "small".into(),
        threads: 1,
        warmup_steps: 16,
        checkpoint_every_episodes: 1_000,
        curriculum: vec![Stage {
            until_episode: u64::MAX,
            density: 0.0,
            scale: 0.05,
            max_time_s: Some(15.0),
        }],
        ..TrainConfig::default()
    };
    cfg.frsvg0.batch = 4;
    cfg.frsvg0.window = 4;
    cfg.frsvg0.burn_in = 2;
    cfg.frsvg0.update_every = 4;
    cfg
}

#[test]
fn a_resumed_run_repeats_the_uninterrupted_one() {
    use navbridge::learn::{Algo, TrainConfig};
    for algo in [Algo::Frsvg0, Algo::Ddpg] {
        // One worker, so that the checkpoint falls on an episode start;
        // update periods that leave steps pending at the checkpoint.
        let mut cfg = TrainConfig {
            algo,
            workers: 1,
            seed: 7,
            ..small_run()
        };
        cfg.ddpg.batch = 8;
        cfg.ddpg.update_every = 7;
        let tmp = tempfile::tempdir().unwrap();
        let (straight, split) = (tmp.path().join("straight"), tmp.path().join("split"));
        let run = |dir: &std::path::Path, episodes: u64, resume: bool| {
            let cfg = TrainConfig {
                episodes,
                ..cfg.clone()
            };
            navbridge::learn::train(cfg, dir, resume, &mut |_| {}).unwrap()
        };
        let a = run(&straight, 8, false);
        run(&split, 4, false);
        let counters: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(split.join("checkpoint/counters.json")).unwrap(),
        )
        .unwrap();
        assert_ne!(
            counters["pending_steps"], 0,
            "{algo:?}: the test needs pending steps"
        );
        let b = run(&split, 8, true);
        let curve = curve_without_wall_time(&straight);
        assert_eq!(curve.len(), 9);
        assert!(a.card.training.updates > 5, "{algo:?}: too few updates");
        assert_eq!(curve, curve_without_wall_time(&split), "{algo:?}");
        assert_eq!(a.card.training.updates, b.card.training.updates);
        assert_eq!(a.card.training.env_steps, b.card.training.env_steps);
    }
}

/// `[update] lstm = "fused"` keeps a run reproducible from its seed: two
/// runs give the same metrics (wall time aside), the same update count
/// and the same policy bytes; and the config written records the kernel.
#[test]
fn a_fused_lstm_run_is_reproducible_from_its_seed() {
    use navbridge::learn::TrainConfig;
    use navbridge::policy::net::LstmKernel;
    let mut cfg = TrainConfig {
        episodes: 8,
        workers: 4,
        threads: 2,
        seed: 11,
        warmup_steps: 32,
        ..small_run()
    };
    cfg.frsvg0.batch = 8;
    cfg.frsvg0.update_every = 2;
    cfg.update.lstm = LstmKernel::Fused;
    let tmp = tempfile::tempdir().unwrap();
    let runs: Vec<_> = ["a", "b"]
        .iter()
        .map(|d| {
            let dir = tmp.path().join(d);
            let s = navbridge::learn::train(cfg.clone(), &dir, false, &mut |_| {}).unwrap();
            (dir, s)
        })
        .collect();
    let ((da, a), (db, b)) = (&runs[0], &runs[1]);
    assert!(a.card.training.updates > 10, "too few updates");
    assert_eq!(a.card.training.updates, b.card.training.updates);
    assert_eq!(curve_without_wall_time(da), curve_without_wall_time(db));
    assert_eq!(
        std::fs::read(&a.policy).unwrap(),
        std::fs::read(&b.policy).unwrap()
    );
    let written = std::fs::read_to_string(da.join("config.toml")).unwrap();
    assert!(written.contains("lstm = \"fused\""), "{written}");
}

/// `init_policy` starts the actor from a policy file: with the actor held
/// (`actor_delay_updates` beyond the run) the shipped weights are the
/// parent's, by either engine, while the critic updates; the card names
/// the parent; a parent of another network size is refused, naming the
/// field.
#[test]
fn a_fine_tuning_run_starts_from_its_parent() {
    use navbridge::learn::agent::Engine;
    use navbridge::learn::TrainConfig;
    let base = TrainConfig {
        workers: 2,
        episodes: 4,
        ..small_run()
    };
    let tmp = tempfile::tempdir().unwrap();
    let parent =
        navbridge::learn::train(base.clone(), &tmp.path().join("p"), false, &mut |_| {}).unwrap();
    let child = |name: &str, engine: Engine, delay: u64| {
        let mut cfg = TrainConfig {
            seed: 9,
            init_policy: Some(parent.policy.clone()),
            ..base.clone()
        };
        cfg.update.engine = engine;
        cfg.update.actor_delay_updates = delay;
        navbridge::learn::train(cfg, &tmp.path().join(name), false, &mut |_| {})
    };
    for engine in [Engine::Candle, Engine::Native] {
        let held = child(&format!("held-{engine:?}"), engine, u64::MAX).unwrap();
        assert!(
            held.card.training.updates > 5,
            "{engine:?}: too few updates"
        );
        assert_eq!(
            held.card.weights_fnv1a64, parent.card.weights_fnv1a64,
            "{engine:?}"
        );
        let p = held.card.lineage.as_ref().unwrap().parent.as_ref().unwrap();
        assert_eq!(p.weights_fnv1a64, parent.card.weights_fnv1a64);
        assert_eq!(p.card["training"]["seed"], 0);
    }
    let moved = child("moved", Engine::Native, 0).unwrap();
    assert_ne!(moved.card.weights_fnv1a64, parent.card.weights_fnv1a64);
    let wrong = TrainConfig {
        preset: "default".into(),
        init_policy: Some(parent.policy.clone()),
        ..base.clone()
    };
    let e = navbridge::learn::train(wrong, &tmp.path().join("w"), false, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("init_policy"), "{e}");
    assert!(navbridge::error::Blame::is_input(&e), "{e}");
}

#[test]
fn demonstrations_alternate_with_the_actor_and_reach_the_goal() {
    use navbridge::learn::Demonstrator;
    for by in [
        Demonstrator::Oracle,
        Demonstrator::Reactive,
        Demonstrator::Mapper,
    ] {
        demonstrations_by(by);
    }
}

fn demonstrations_by(by: navbridge::learn::Demonstrator) {
    use navbridge::learn::{Demos, TrainConfig};
    // One worker: episodes finish in their numbered order, so rows
    // alternate demonstrator (even episode numbers), actor (odd). An empty
    // world with 60 s to fly 34-89 m: both demonstrators fly it straight.
    let mut cfg = TrainConfig {
        workers: 1,
        episodes: 8,
        seed: 3,
        demos: Demos {
            every: 2,
            by,
            ..Demos::default()
        },
        ..small_run()
    };
    cfg.curriculum[0].max_time_s = Some(60.0);
    cfg.update.bc_coef = 5.0;
    let tmp = tempfile::tempdir().unwrap();
    let run = |name: &str| curve_without_wall_time(&trained(&cfg, tmp.path(), name));
    let rows = run("a");
    assert!(rows[0].ends_with(",flier"), "{}", rows[0]);
    let fields: Vec<Vec<&str>> = rows[1..].iter().map(|l| l.split(',').collect()).collect();
    assert_eq!(fields.len(), 8);
    for (i, f) in fields.iter().enumerate() {
        let want = if i % 2 == 0 { by.name() } else { "actor" };
        assert_eq!(f[12], want, "row {i}: {f:?}");
    }
    let arrived = fields
        .iter()
        .filter(|f| f[12] == by.name() && f[5] == "success")
        .count();
    assert_eq!(arrived, 4, "{by:?}: {rows:?}");
    assert_eq!(
        run("b"),
        rows,
        "the same seed flies the same demonstrations"
    );
}

/// Trains `cfg` into `dir/name` and returns that run directory.
fn trained(
    cfg: &navbridge::learn::TrainConfig,
    dir: &std::path::Path,
    name: &str,
) -> std::path::PathBuf {
    let out = dir.join(name);
    navbridge::learn::train(cfg.clone(), &out, false, &mut |_| {}).unwrap();
    out
}

/// The replay of a finished run's last checkpoint.
fn final_replay(out: &std::path::Path) -> Replay {
    let dir = out.join("checkpoint");
    let file = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "bin"))
        .expect("a replay file");
    let bytes = std::fs::read(file).unwrap();
    Replay::read_from(&mut bytes.as_slice(), bytes.len() as u64, OBS_DIM).unwrap()
}

/// `demos.label_by`: every episode the actor flies carries the labeller's
/// action for each of its steps, and only those: the demonstrations stay
/// unlabelled. The labels are the reactive rule's own choices, not the
/// actor's (an untrained actor flies otherwise), and the same seed gives
/// the same labels.
#[test]
fn a_labeller_labels_every_step_of_the_actor_s_flights() {
    use navbridge::learn::{Demonstrator, Demos, TrainConfig};
    let cfg = TrainConfig {
        workers: 1,
        episodes: 6,
        seed: 4,
        demos: Demos {
            every: 3,
            by: Demonstrator::Reactive,
            label_by: Some(Demonstrator::Reactive),
            ..Demos::default()
        },
        ..small_run()
    };
    let tmp = tempfile::tempdir().unwrap();
    let run = |name: &str| final_replay(&trained(&cfg, tmp.path(), name));
    let replay = run("a");
    let eps: Vec<&Episode> = replay.episodes().collect();
    assert_eq!(eps.len(), 6);
    let mut differ = 0;
    for (i, ep) in eps.iter().enumerate() {
        if i % 3 == 0 {
            assert!(ep.labels.is_empty(), "demonstration {i} is labelled");
            continue;
        }
        assert_eq!(ep.labels.len(), ep.len(), "episode {i}");
        for (l, a) in ep.labels.iter().zip(&ep.actions) {
            assert!(l.iter().all(|v| (-1.0..=1.0).contains(v)), "label {l:?}");
            differ += usize::from(l != a);
        }
    }
    assert!(differ > 0, "the labels are the actor's own actions");
    let again = run("b");
    assert!(
        eps.iter().zip(again.episodes()).all(|(a, b)| *a == b),
        "the same seed gives the same labels"
    );
}

/// `demos.policy`: a trained policy flies the demonstrations and labels
/// the actor's flights, the rows say `policy`, and the card's lineage
/// names the teacher by its weights. A resume whose teacher file now
/// holds other weights is refused, naming the field.
#[test]
fn a_policy_demonstrates_and_labels_and_the_card_names_it() {
    use navbridge::learn::{Demonstrator, Demos, TrainConfig};
    let tmp = tempfile::tempdir().unwrap();
    let teacher_run = TrainConfig {
        workers: 1,
        episodes: 4,
        seed: 5,
        ..small_run()
    };
    let taught =
        navbridge::learn::train(teacher_run, &tmp.path().join("t"), false, &mut |_| {}).unwrap();
    let cfg = TrainConfig {
        workers: 1,
        episodes: 6,
        seed: 4,
        demos: Demos {
            every: 3,
            by: Demonstrator::Policy,
            label_by: Some(Demonstrator::Policy),
            policy: Some(taught.policy.clone()),
            ..Demos::default()
        },
        ..small_run()
    };
    let out = tmp.path().join("s");
    let student = navbridge::learn::train(cfg.clone(), &out, false, &mut |_| {}).unwrap();
    let rows = curve_without_wall_time(&out);
    for (i, row) in rows[1..].iter().enumerate() {
        let want = if i % 3 == 0 { "policy" } else { "actor" };
        assert!(row.ends_with(&format!(",{want}")), "row {i}: {row}");
    }
    let replay = final_replay(&out);
    for (i, ep) in replay.episodes().enumerate() {
        let want = if i % 3 == 0 { 0 } else { ep.len() };
        assert_eq!(ep.labels.len(), want, "episode {i}");
    }
    let lineage = student.card.lineage.as_ref().unwrap();
    let teacher = lineage
        .teacher
        .as_ref()
        .expect("the card names its teacher");
    assert_eq!(teacher.weights_fnv1a64, taught.card.weights_fnv1a64);
    // Other weights under the teacher's name: the resume is refused.
    let other = tmp.path().join("other");
    let retaught = TrainConfig {
        workers: 1,
        episodes: 4,
        seed: 6,
        ..small_run()
    };
    let other = navbridge::learn::train(retaught, &other, false, &mut |_| {}).unwrap();
    std::fs::copy(&other.policy, &taught.policy).unwrap();
    std::fs::copy(
        other.policy.with_extension("json"),
        taught.policy.with_extension("json"),
    )
    .unwrap();
    let more = TrainConfig { episodes: 8, ..cfg };
    let e = navbridge::learn::train(more, &out, true, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("demos.policy"), "{e}");
    assert!(navbridge::error::Blame::is_input(&e), "{e}");
}

/// `env.observation_layout = 2` trains a network that reads the velocity:
/// the card says layout 2 and 41 floats, the loaded policy's action moves
/// with the velocity alone, and a layout-1 parent cannot start such a run.
#[test]
fn a_layout_2_run_reads_the_velocity_and_refuses_a_layout_1_parent() {
    use navbridge::controller::Controller;
    use navbridge::learn::TrainConfig;
    use navbridge::observation::Layout;
    let mut cfg = TrainConfig {
        workers: 2,
        episodes: 4,
        ..small_run()
    };
    let tmp = tempfile::tempdir().unwrap();
    let parent =
        navbridge::learn::train(cfg.clone(), &tmp.path().join("l1"), false, &mut |_| {}).unwrap();
    assert_eq!(parent.card.observation.layout_version, 1);
    cfg.env.observation_layout = Layout::Velocity;
    let run =
        navbridge::learn::train(cfg.clone(), &tmp.path().join("l2"), false, &mut |_| {}).unwrap();
    let card = &run.card;
    assert_eq!(
        (
            card.observation.layout_version,
            card.observation.obs_dim,
            card.network.obs_dim
        ),
        (2, Layout::Velocity.width(), Layout::Velocity.width())
    );
    let written = std::fs::read_to_string(tmp.path().join("l2/config.toml")).unwrap();
    assert!(written.contains("observation_layout = 2"), "{written}");
    let mut p = Policy::load(&run.policy).unwrap();
    let act = |p: &mut Policy, v: f32| {
        let mut o = Observation([0.5; OBS_DIM]);
        o.0[Layout::Goal.width()..].fill(v);
        p.reset();
        p.act(&o)
    };
    assert_ne!(
        act(&mut p, 0.0),
        act(&mut p, 1.5),
        "layout 2 ignores the velocity"
    );
    let mut old = Policy::load(&parent.policy).unwrap();
    assert_eq!(
        act(&mut old, 0.0),
        act(&mut old, 1.5),
        "layout 1 reads only its prefix"
    );
    cfg.init_policy = Some(parent.policy.clone());
    let e =
        navbridge::learn::train(cfg, &tmp.path().join("mixed"), false, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("init_policy"), "{e}");
    assert!(e.to_string().contains("observation_layout"), "{e}");
}

#[test]
fn a_run_with_a_memory_horizon_ships_it_and_flies_with_it() {
    use navbridge::controller::Controller;
    use navbridge::learn::{Algo, TrainConfig};
    let cfg = TrainConfig {
        workers: 2,
        episodes: 4,
        memory_steps: Some(4),
        ..small_run()
    };
    let tmp = tempfile::tempdir().unwrap();
    let run =
        navbridge::learn::train(cfg.clone(), &tmp.path().join("m4"), false, &mut |_| {}).unwrap();
    assert_eq!(run.card.memory_steps, Some(4));
    let card_text = std::fs::read_to_string(file::card_path(&run.policy)).unwrap();
    assert!(card_text.contains("\"memory_steps\": 4"), "{card_text}");
    // The loaded policy forgets what lies further back than its horizon
    // (all but the trace the previous action, never cleared, carries);
    // the same weights without one remember it.
    let fly = |p: &mut Policy, first: f32| -> [f32; 3] {
        p.reset();
        let mut a = [0.0; 3];
        for t in 0..12 {
            let v = if t == 0 { first } else { 0.3 };
            a = p.act(&Observation([v; OBS_DIM]));
        }
        a
    };
    let mut bounded = Policy::load(&run.policy).unwrap();
    let mut whole = Policy::load(&run.policy).unwrap().with_memory_steps(None);
    assert_eq!(
        (bounded.name().as_str(), whole.name().as_str()),
        ("frsvg0 (memory 4 steps)", "frsvg0")
    );
    let gap = |p: &mut Policy| {
        let (a, b) = (fly(p, -1.0), fly(p, 1.0));
        (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f32::max)
    };
    let (kept, forgot) = (gap(&mut whole), gap(&mut bounded));
    assert!(kept > 1e-5 && forgot < kept / 10.0, "{forgot} vs {kept}");
    // A feedforward run has no state to bound: the field is named.
    let ddpg = TrainConfig {
        algo: Algo::Ddpg,
        ..cfg.clone()
    };
    let e = navbridge::learn::train(ddpg, &tmp.path().join("d"), false, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("memory_steps"), "{e}");
    let short = TrainConfig {
        memory_steps: Some(1),
        ..cfg
    };
    let e = navbridge::learn::train(short, &tmp.path().join("s"), false, &mut |_| {}).unwrap_err();
    assert!(
        e.to_string().contains("memory_steps") && e.to_string().contains("at least 2"),
        "{e}"
    );
}
