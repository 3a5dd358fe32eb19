//! Learning benchmarks: the policy's batch-1 step (LSTM state carried) for
//! the default and paper presets against a hand-written matrix-vector
//! forward of the same weights (the floor); one training update with
//! candle's LSTM, the fused one and the native engine (on 1 and 2
//! threads), its phases, and its hand-written floor (`mod floor`);
//! steady-state environment steps per second in the training loop.
//! docs/benchmarks.md, "Where training time goes".
//!
//! `cargo bench --bench learn` (candle on one thread, as `navbridge` runs it).

use std::cell::RefCell;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use navbridge::env::Outcome;
use navbridge::learn::agent::{ActorCritic, Engine, UpdateConfig};
use navbridge::learn::replay::{Episode, Replay};
use navbridge::learn::TrainConfig;
use navbridge::observation::{Observation, OBS_DIM};
use navbridge::policy::file::{PolicyCard, TrainingCard};
use navbridge::policy::net::{LstmKernel, NetConfig};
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

/// An actor-critic with `lstm` and the update knobs of configs/frsvg0.toml.
fn agent(preset: &str, lstm: LstmKernel) -> ActorCritic {
    engine_agent(preset, lstm, Engine::Candle)
}

/// The same with the update run by `engine`.
fn engine_agent(preset: &str, lstm: LstmKernel, engine: Engine) -> ActorCritic {
    let net = NetConfig::preset(preset, true).unwrap();
    let update = UpdateConfig {
        lstm,
        engine,
        ..TrainConfig::default().update
    };
    ActorCritic::new(&net, true, update, 0).unwrap()
}

/// How one `training_update` case runs: candle's graph with either LSTM,
/// or the native engine on 1 or 2 threads.
#[derive(Debug, Clone, Copy)]
enum Way {
    Candle,
    Fused,
    Native,
    Native1,
}

impl Way {
    fn agent(self, preset: &str) -> ActorCritic {
        let mut ac = match self {
            Way::Candle => agent(preset, LstmKernel::Candle),
            Way::Fused => agent(preset, LstmKernel::Fused),
            Way::Native | Way::Native1 => engine_agent(preset, LstmKernel::Candle, Engine::Native),
        };
        if let Way::Native1 = self {
            ac.set_native_threads(1);
        }
        ac
    }
}

/// One whole update on batches drawn before the clock starts
/// (`iter_batched`: sampling is not timed; `update_phases` times it).
fn update(c: &mut Criterion) {
    let mut g = c.benchmark_group("training_update");
    g.sample_size(10);
    let r = replay(120);
    for (preset, window, burn, batch, way) in [
        ("small", 8, 8, 32, Way::Candle),
        ("small", 8, 8, 32, Way::Fused),
        ("small", 8, 8, 32, Way::Native),
        ("small", 8, 8, 32, Way::Native1),
        ("default", 8, 8, 32, Way::Candle),
        ("default", 8, 8, 32, Way::Fused),
        ("default", 8, 8, 32, Way::Native),
        ("default", 16, 8, 32, Way::Candle),
        ("paper", 16, 8, 32, Way::Candle),
    ] {
        let mut ac = way.agent(preset);
        let mut draw = ChaCha8Rng::seed_from_u64(2);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        g.bench_function(
            format!("frsvg0/{preset}/B{batch}_T{window}_burn{burn}/{way:?}"),
            |b| {
                b.iter_batched(
                    || r.sample_windows(batch, window, burn, &mut draw).unwrap(),
                    |batch| ac.update(&batch, &mut rng).unwrap(),
                    BatchSize::SmallInput,
                )
            },
        );
    }
    let net = NetConfig::preset("default", false).unwrap();
    let mut ac = ActorCritic::new(&net, false, TrainConfig::default().update, 0).unwrap();
    let mut draw = ChaCha8Rng::seed_from_u64(2);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    g.bench_function("ddpg/default/B64", |b| {
        b.iter_batched(
            || r.sample_windows(64, 1, 0, &mut draw).unwrap(),
            |batch| ac.update(&batch, &mut rng).unwrap(),
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

/// The phases of one FRSVG(0) update at configs/frsvg0.toml's sizes
/// (small, B 32, T 8 + burn-in 8), each timed alone with its inputs made
/// before the clock starts: batch assembly, the TD target (forward of
/// the target actor and critic over 17 steps), the critic loss (that
/// forward plus the online critic's, so the difference is the online
/// forward), the critic step (its forward, backward and Adam), the actor
/// step (forward through the critic's head, backward, Adam) and the soft
/// target update; for both LSTM kernels.
fn update_phases(c: &mut Criterion) {
    let mut g = c.benchmark_group("update_phases");
    g.sample_size(20);
    let r = replay(120);
    let (n, t, burn) = (32, 8, 8);
    let mut draw = ChaCha8Rng::seed_from_u64(2);
    g.bench_function("sample_windows", |b| {
        b.iter(|| r.sample_windows(n, t, burn, &mut draw).unwrap())
    });
    for lstm in [LstmKernel::Candle, LstmKernel::Fused] {
        let ac = RefCell::new(agent("small", lstm));
        let batch = r.sample_windows(n, t, burn, &mut draw).unwrap();
        let rng = || ChaCha8Rng::seed_from_u64(4);
        g.bench_function(format!("td_targets/{lstm:?}"), |b| {
            b.iter(|| ac.borrow().td_targets(&batch, &mut rng()).unwrap())
        });
        g.bench_function(format!("critic_loss_forward/{lstm:?}"), |b| {
            b.iter(|| ac.borrow().critic_loss(&batch, &mut rng()).unwrap())
        });
        g.bench_function(format!("critic_step/{lstm:?}"), |b| {
            b.iter_batched(
                || ac.borrow().td_targets(&batch, &mut rng()).unwrap(),
                |y| ac.borrow_mut().critic_step(&batch, &y).unwrap(),
                BatchSize::SmallInput,
            )
        });
        g.bench_function(format!("actor_step/{lstm:?}"), |b| {
            b.iter_batched(
                || {
                    let y = ac.borrow().td_targets(&batch, &mut rng()).unwrap();
                    ac.borrow_mut().critic_step(&batch, &y).unwrap()
                },
                |cs| ac.borrow_mut().actor_step(&batch, &cs, &mut rng()).unwrap(),
                BatchSize::SmallInput,
            )
        });
        g.bench_function(format!("track_targets/{lstm:?}"), |b| {
            b.iter(|| ac.borrow_mut().track_targets().unwrap())
        });
    }
    g.finish();
}

/// The hand-written floor of one update at configs/frsvg0.toml's sizes:
/// the same matrix products as the update (every dense layer forward,
/// and backward where the update backpropagates; the LSTM recurrence by
/// `lstm_kernel`) and an Adam pass over both nets' parameters, in plain
/// loops and `matrixmultiply`, without candle. Relus, the action sample
/// and the losses (elementwise, a few thousand values) are left out, so
/// this is a lower bound.
fn update_floor(c: &mut Criterion) {
    let mut g = c.benchmark_group("update_floor");
    g.sample_size(20);
    let net = NetConfig::preset("small", true).unwrap();
    let mut f = floor::Floor::new(&net, 32, 8 + 8);
    g.bench_function("hand/small/B32_T8_burn8", |b| b.iter(|| f.update()));
    g.finish();
}

/// Steady-state cost per 1000 environment steps of the whole training
/// loop (acting, stepping, world generation, storing, updating) on an
/// FRSVG(0) run of ENV-I..IV with configs/frsvg0.toml's sizes (small
/// preset, B 32, T 8 + burn-in 8, an update every 4 steps). The clock
/// runs from the first progress report after the warm-up (updates
/// running) to the last one, so setup (networks, worlds, config.toml)
/// and the end (checkpoint, PNGs, the git subprocess, policy file) are
/// not timed.
fn train_throughput(c: &mut Criterion) {
    let mut g = c.benchmark_group("train_loop");
    g.sample_size(10);
    let dir = tempfile::tempdir().unwrap();
    for (name, warmup, lstm, engine) in [
        (
            "acting_only",
            usize::MAX,
            LstmKernel::Candle,
            Engine::Candle,
        ),
        (
            "acting_and_updates",
            200,
            LstmKernel::Candle,
            Engine::Candle,
        ),
        (
            "acting_and_updates_fused",
            200,
            LstmKernel::Fused,
            Engine::Candle,
        ),
        (
            "acting_and_updates_native",
            200,
            LstmKernel::Candle,
            Engine::Native,
        ),
    ] {
        g.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut total = std::time::Duration::ZERO;
                for _ in 0..iters {
                    let mut cfg = TrainConfig {
                        episodes: 24,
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
                    cfg.update.lstm = lstm;
                    cfg.update.engine = engine;
                    let mut first: Option<(std::time::Instant, u64)> = None;
                    let mut last = None;
                    let acting_only = warmup == usize::MAX;
                    navbridge::learn::train(cfg, dir.path(), false, &mut |p| {
                        if p.updates > 0 || acting_only {
                            let now = (std::time::Instant::now(), p.env_steps);
                            first.get_or_insert(now);
                            last = Some(now);
                        }
                    })
                    .unwrap();
                    let ((t0, s0), (t1, s1)) = (first.unwrap(), last.unwrap());
                    assert!(s1 > s0, "too few progress reports to time");
                    total += (t1 - t0).mul_f64(1000.0 / (s1 - s0) as f64);
                }
                total
            })
        });
    }
    g.finish();
}

/// The hand-written floor of `update_floor`: the update's matrix
/// products and its Adam passes, on fixed data (the values do not matter
/// for the time; nothing here is checked).
mod floor {
    use navbridge::policy::lstm_kernel::{self, Dims};
    use navbridge::policy::net::NetConfig;

    /// `c = a b + beta c`, `a` `m x k` and `b` `k x n` by strides, `c` row-major.
    fn gemm(
        m: usize,
        k: usize,
        n: usize,
        a: (&[f32], usize, usize),
        b: (&[f32], usize, usize),
        c: &mut [f32],
    ) {
        assert!(
            (m - 1) * a.1 + (k - 1) * a.2 < a.0.len() && (k - 1) * b.1 + (n - 1) * b.2 < b.0.len()
        );
        assert!(m * n <= c.len());
        // SAFETY: bounds asserted above; `c` is borrowed mutably.
        unsafe {
            matrixmultiply::sgemm(
                m,
                k,
                n,
                1.0,
                a.0.as_ptr(),
                a.1 as isize,
                a.2 as isize,
                b.0.as_ptr(),
                b.1 as isize,
                b.2 as isize,
                0.0,
                c.as_mut_ptr(),
                n as isize,
                1,
            )
        }
    }

    /// y = x W^T + b, and its backward.
    struct Dense {
        w: Vec<f32>,
        b: Vec<f32>,
        dw: Vec<f32>,
        inp: usize,
        out: usize,
    }

    impl Dense {
        fn new(inp: usize, out: usize) -> Self {
            let w = (0..inp * out)
                .map(|i| ((i % 7) as f32 - 3.0) * 0.01)
                .collect();
            Dense {
                w,
                b: vec![0.01; out],
                dw: vec![0.0; inp * out],
                inp,
                out,
            }
        }

        fn forward(&self, x: &[f32], rows: usize, y: &mut Vec<f32>) {
            y.resize(rows * self.out, 0.0);
            gemm(
                rows,
                self.inp,
                self.out,
                (x, self.inp, 1),
                (&self.w, 1, self.inp),
                y,
            );
            for r in y.chunks_exact_mut(self.out) {
                r.iter_mut().zip(&self.b).for_each(|(v, b)| *v += b);
            }
        }

        /// dW = dy^T x; dx = dy W when asked.
        fn backward(&mut self, x: &[f32], dy: &[f32], rows: usize, dx: Option<&mut Vec<f32>>) {
            gemm(
                self.out,
                rows,
                self.inp,
                (dy, 1, self.out),
                (x, self.inp, 1),
                &mut self.dw,
            );
            if let Some(dx) = dx {
                dx.resize(rows * self.inp, 0.0);
                gemm(
                    rows,
                    self.out,
                    self.inp,
                    (dy, self.out, 1),
                    (&self.w, self.inp, 1),
                    dx,
                );
            }
        }
    }

    /// Both nets' layers at one size, scratch buffers and Adam moments.
    pub struct Floor {
        fc1: Dense,
        fc2: Dense,
        w_ih: Dense,
        q1: Dense,
        heads: Dense,
        w_hh: Vec<f32>,
        batch: usize,
        steps: usize,
        hidden: usize,
        x: Vec<f32>,
        bufs: [Vec<f32>; 6],
        adam: [Vec<f32>; 4],
    }

    impl Floor {
        pub fn new(net: &NetConfig, batch: usize, steps: usize) -> Self {
            let h = net.core;
            let rows = batch * (steps + 1);
            let params = 2 * net.actor_parameters() + 3 * h * (h + net.act_dim);
            Floor {
                fc1: Dense::new(net.input_dim(), net.fc1),
                fc2: Dense::new(net.fc1, net.fc2),
                w_ih: Dense::new(net.fc2, 4 * h),
                q1: Dense::new(h + net.act_dim, h),
                heads: Dense::new(h, 2 * net.act_dim),
                w_hh: vec![0.01; 4 * h * h],
                batch,
                steps,
                hidden: h,
                x: (0..rows * net.input_dim())
                    .map(|i| (i % 13) as f32 * 0.05)
                    .collect(),
                bufs: Default::default(),
                adam: std::array::from_fn(|_| vec![0.1; params]),
            }
        }

        /// One net over `steps` steps: trunk, then the head, and back when
        /// `backward` (the critic's head is q1, the actor's mu/log_std).
        fn pass(&mut self, steps: usize, critic: bool, backward: bool) {
            let (rows, h) = (self.batch * steps, self.hidden);
            let [h1, h2, xw, z, dz, dh] = &mut self.bufs;
            let x = &self.x[..rows * self.fc1.inp];
            self.fc1.forward(x, rows, h1);
            self.fc2.forward(h1, rows, h2);
            self.w_ih.forward(h2, rows, xw);
            let d = Dims {
                batch: self.batch,
                steps,
                hidden: h,
            };
            let tape = lstm_kernel::forward(d, xw, &self.w_hh);
            let out = tape.output();
            z.clear();
            out.chunks_exact(2 * h)
                .for_each(|r| z.extend_from_slice(&r[..h]));
            let head = if critic {
                &mut self.q1
            } else {
                &mut self.heads
            };
            let zin = if critic {
                // [z, a]: the action columns are the head's extra inputs.
                let mut za = Vec::with_capacity(rows * head.inp);
                z.chunks_exact(h).for_each(|r| {
                    za.extend_from_slice(r);
                    za.extend_from_slice(&[0.1; 3]);
                });
                za
            } else {
                z.clone()
            };
            head.forward(&zin, rows, dz);
            if !backward {
                return;
            }
            let dy = vec![0.01; rows * head.out];
            head.backward(&zin, &dy, rows, Some(dh));
            let mut go = vec![0.0; rows * 2 * h];
            for (g, d) in go.chunks_exact_mut(2 * h).zip(dh.chunks_exact(head.inp)) {
                g[..h].copy_from_slice(&d[..h]);
            }
            let (d_xw, _dw_hh) = tape.backward(&self.w_hh, &go, 8);
            self.w_ih.backward(h2, &d_xw, rows, Some(dz));
            self.fc2.backward(h1, dz, rows, Some(dh));
            self.fc1.backward(x, dh, rows, None);
        }

        /// The critic's head q1 forward and backward to its input (the
        /// actor's loss on the critic's detached features).
        fn critic_head(&mut self, steps: usize) {
            let rows = self.batch * steps;
            let za = vec![0.1; rows * self.q1.inp];
            let [_, _, _, _, dz, dh] = &mut self.bufs;
            self.q1.forward(&za, rows, dz);
            let dy = vec![0.01; rows * self.q1.out];
            self.q1.backward(&za, &dy, rows, Some(dh));
        }

        /// The update's passes, then Adam over both nets.
        pub fn update(&mut self) -> f32 {
            let s = self.steps;
            self.pass(s + 1, false, false); // target actor
            self.pass(s + 1, true, false); // target critic
            self.pass(s, true, true); // critic
            self.pass(s, false, true); // actor ...
            self.critic_head(s); // ... through the critic's head
            let [p, g, m, v] = &mut self.adam;
            for i in 0..p.len() {
                m[i] = 0.9 * m[i] + 0.1 * g[i];
                v[i] = 0.999 * v[i] + 0.001 * g[i] * g[i];
                p[i] -= 1e-3 * m[i] / (v[i].sqrt() + 1e-8);
            }
            p[0]
        }
    }
}

/// The LSTM kernel's tanh against `f32::tanh` (glibc's `tanhf`) on one
/// update's worth of gate values for one pass (B 32, 16 steps, 64 wide, two
/// tanh per unit), side by side in one run.
fn lstm_activation(c: &mut Criterion) {
    let mut g = c.benchmark_group("lstm_activation");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let x: Vec<f32> = (0..32 * 16 * 64 * 2)
        .map(|_| rng.random_range(-4.0f32..4.0))
        .collect();
    let mut y = vec![0.0f32; x.len()];
    g.bench_function("std_tanhf", |b| {
        b.iter(|| {
            y.iter_mut().zip(&x).for_each(|(y, x)| *y = x.tanh());
            std::hint::black_box(&y);
        })
    });
    g.bench_function("lstm_kernel_tanh", |b| {
        b.iter(|| {
            (y.iter_mut().zip(&x)).for_each(|(y, x)| *y = navbridge::policy::lstm_kernel::tanh(*x));
            std::hint::black_box(&y);
        })
    });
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
    targets = policy_step, update, update_phases, update_floor, train_throughput, lstm_activation
}
criterion_main!(benches);
