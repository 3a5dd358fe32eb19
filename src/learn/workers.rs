//! The acting side of training: `workers` environment slots stepped in
//! lockstep on a thread pool, with one batched actor step for all of them.
//!
//! Determinism: episode k of a run has seed `training_episode_seed(seed, k)`
//! (even; evaluation seeds are odd); finished slots take the next episode
//! numbers in slot order, so the numbering does not depend on threads; the
//! action noise of an episode comes from a generator seeded by the episode.

use candle_core::{Device, Tensor};
use rayon::prelude::*;

use crate::controller::Controller;
use crate::env::{Env, EnvError, Outcome, StepResult};
use crate::eval::row_name;
use crate::governor::Governor;
use crate::learn::agent::{normal, ActorCritic};
use crate::learn::error::LearnError;
use crate::learn::replay::Episode;
use crate::learn::{Demonstrator, Demos, Stage, TrainConfig};
use crate::mapper::Mapper;
use crate::observation::{Observation, OBS_DIM};
use crate::oracle::{Band, Follower};
use crate::policy::memory::Memory;
use crate::policy::net::ACT_DIM;
use crate::policy::Policy;
use crate::reactive::Reactive;
use crate::realism::RealismSpec;
use crate::seed;
use crate::vehicle::Action;
use crate::world::generate::Knobs;
use crate::world::Scenario;

/// The curriculum stage while `episodes` episodes have finished
/// (`stages.len()` is the full task).
pub(crate) fn stage_of(stages: &[Stage], episodes: u64) -> usize {
    stages
        .iter()
        .position(|s| episodes < s.until_episode)
        .unwrap_or(stages.len())
}

/// An environment for a curriculum stage: its density, scale and time limit.
fn make_env(cfg: &TrainConfig, scenarios: &[Scenario], stage: usize) -> Result<Env, LearnError> {
    let mut env_cfg = cfg.env.clone();
    let knobs = match cfg.curriculum.get(stage) {
        Some(s) => {
            if let Some(t) = s.max_time_s {
                env_cfg.max_time_s = t;
            }
            Knobs {
                density: s.density,
                scale: s.scale,
            }
        }
        None => Knobs::default(),
    };
    let env = Env::new(env_cfg, scenarios.to_vec(), knobs)?;
    Ok(if cfg.randomise_realism {
        env.with_randomised_realism()
    } else {
        env
    })
}

/// One environment slot and the episode it is flying.
struct Slot {
    env: Env,
    stage: usize,
    index: u64,
    episode: Episode,
    obs: Observation,
    prev: Action,
    ret: f32,
    noise: rand_chacha::ChaCha8Rng,
    /// No step taken yet: the recurrent state starts from zero.
    fresh: bool,
    /// The demonstrator flying this episode instead of the actor
    /// (`[demos]`).
    demonstrator: Option<Box<dyn Controller>>,
    /// The labeller of the actor's flight (`demos.label_by`): it sees every
    /// state the actor reaches and says what it would do there.
    labeller: Option<Box<dyn Controller>>,
    /// The speed governor every flown action passes (`governor = true`).
    governor: Option<Governor>,
}

impl Slot {
    fn new(env: Env, stage: usize, governed: bool) -> Self {
        let governor = governed.then(|| Governor::for_env(env.config()));
        Slot {
            governor,
            env,
            stage,
            index: 0,
            episode: Episode::start([0.0; OBS_DIM]),
            obs: Observation([0.0; OBS_DIM]),
            prev: [0.0; ACT_DIM],
            ret: 0.0,
            noise: seed::training_action_noise(0),
            fresh: true,
            demonstrator: None,
            labeller: None,
        }
    }

    fn start(
        &mut self,
        index: u64,
        train_seed: u64,
        demos: &Demos,
        teacher: Option<&Policy>,
    ) -> Result<(), EnvError> {
        let s = seed::training_episode_seed(train_seed, index);
        self.obs = self.env.reset(s)?;
        let flies = demos.flies(index);
        self.demonstrator = flies.then(|| self.demonstrator_for(demos.by, demos, teacher));
        let on_truth = self
            .demonstrator
            .as_ref()
            .is_some_and(|d| d.flies_on_true_pose());
        self.env.judge_arrival_on_truth(on_truth);
        let scenario = &self.env.scenarios()[self.env.spec().scenario].name;
        self.labeller = match demos.labeller_in(scenario) {
            Some(by) if !flies => Some(self.demonstrator_for(by, demos, teacher)),
            _ => None,
        };
        self.index = index;
        self.episode = Episode::start(self.obs.0);
        self.prev = [0.0; ACT_DIM];
        self.ret = 0.0;
        self.noise = seed::training_action_noise(s);
        self.fresh = true;
        if let Some(g) = self.governor.as_mut() {
            g.reset();
        }
        Ok(())
    }

    /// Demonstrator `by` for the episode just started, to fly it or to
    /// label the actor's flight: under the realism it flies (the oracle's
    /// tracker models the vehicle it flies), shown the map (only the
    /// oracle looks).
    fn demonstrator_for(
        &self,
        by: Demonstrator,
        demos: &Demos,
        teacher: Option<&Policy>,
    ) -> Box<dyn Controller> {
        let env = &self.env;
        let mut cfg = env.config().clone();
        if let Some(r) = env.episode_realism() {
            cfg.realism = RealismSpec::pinned(&r);
        }
        let mut d: Box<dyn Controller> = match by {
            Demonstrator::Oracle => Box::new(Follower::for_env(&cfg, demos.oracle())),
            Demonstrator::Reactive => Box::new(Reactive::for_env(&cfg)),
            Demonstrator::Mapper => Box::new(Mapper::for_env(&cfg)),
            Demonstrator::MapperLoop => Box::new(Mapper::braking_through_loop(&cfg)),
            Demonstrator::Policy => Box::new(
                teacher
                    .expect("Workers::start refuses a policy demonstrator without its policy")
                    .clone(),
            ),
        };
        let spec = env.spec();
        d.reset();
        d.seed_episode(spec.seed);
        d.plan_episode(env.world(), spec, Band::of(&env.scenarios()[spec.scenario]));
        d
    }

    /// The demonstrator's action for this step, when it flies the episode.
    fn demonstration(&mut self) -> Option<Action> {
        ask(&mut self.demonstrator, &self.env, &self.obs)
    }

    /// Flies `a` for this step, governed when the run is and labelled
    /// when a labeller follows: the action flown, the label, the step.
    fn step(&mut self, a: Action) -> (Action, Option<Action>, Result<StepResult, EnvError>) {
        let a = match self.governor.as_mut() {
            Some(g) => g.limit(&self.obs, a),
            None => a,
        };
        let label = ask(&mut self.labeller, &self.env, &self.obs);
        if let Some(l) = self.labeller.as_mut() {
            l.flown(&a);
        }
        (a, label, self.env.step(a))
    }

    fn record(&mut self, a: Action, label: Option<Action>, r: &StepResult) {
        self.episode.push(a, r.reward, r.observation.0, r.outcome);
        if let Some(l) = label {
            self.episode.labels.push(l);
        }
        self.ret += r.reward;
        self.obs = r.observation;
        self.prev = a;
        self.fresh = false;
    }
}

/// What `who` (a demonstrator or a labeller, when there is one) would do
/// in this step's state: shown the true state and the estimate, then the
/// observation.
fn ask(who: &mut Option<Box<dyn Controller>>, env: &Env, obs: &Observation) -> Option<Action> {
    let c = who.as_mut()?;
    crate::controller::show_step(c.as_mut(), env);
    Some(c.act(obs))
}

/// A finished episode handed to the learner.
pub(crate) struct Finished {
    /// The slot that flew it.
    pub slot: usize,
    /// How it ended.
    pub outcome: Outcome,
}

/// What the metrics row of a finished episode needs.
pub(crate) struct Flown {
    pub steps: usize,
    pub ret: f32,
    pub stage: usize,
    /// Environment row ("I".."IV").
    pub env: String,
    /// The demonstrator that flew it (a demonstration), or none: the actor.
    pub demo: Option<Demonstrator>,
}

/// The environment slots, their thread pool and the actor's carried state.
pub(crate) struct Workers<'a> {
    cfg: &'a TrainConfig,
    scenarios: &'a [Scenario],
    pool: &'a rayon::ThreadPool,
    slots: Vec<Slot>,
    memory: Memory,
    /// The policy that demonstrates or labels (`demos.policy`).
    teacher: Option<&'a Policy>,
}

impl<'a> Workers<'a> {
    /// `cfg.workers` slots in the stage for `episodes` finished episodes,
    /// flying the episodes `first` names in slot order (a resumed run's
    /// in-flight ones), then new ones numbered from `*next_episode`.
    pub fn start(
        cfg: &'a TrainConfig,
        scenarios: &'a [Scenario],
        pool: &'a rayon::ThreadPool,
        episodes: u64,
        first: &[u64],
        next_episode: &mut u64,
        teacher: Option<&'a Policy>,
    ) -> Result<Self, LearnError> {
        if cfg.demos.uses_policy() && teacher.is_none() {
            return Err(crate::error::InputError::invalid(
                "demos.policy",
                "the policy that demonstrates or labels was not loaded",
            )
            .into());
        }
        let stage = stage_of(&cfg.curriculum, episodes);
        let mut slots = (0..cfg.workers)
            .map(|_| {
                Ok(Slot::new(
                    make_env(cfg, scenarios, stage)?,
                    stage,
                    cfg.governor,
                ))
            })
            .collect::<Result<Vec<_>, LearnError>>()?;
        for (i, s) in slots.iter_mut().enumerate() {
            let index = first.get(i).copied().unwrap_or_else(|| {
                *next_episode += 1;
                *next_episode - 1
            });
            s.start(index, cfg.seed, &cfg.demos, teacher)?;
        }
        Ok(Workers {
            cfg,
            scenarios,
            pool,
            slots,
            memory: Memory::new(cfg.memory_steps),
            teacher,
        })
    }

    /// Slots.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// The episode numbers being flown, in slot order.
    pub fn in_flight(&self) -> Vec<u64> {
        self.slots.iter().map(|s| s.index).collect()
    }

    /// One vector step: the batched actor step with exploration, then every
    /// environment steps on the pool. Returns the episodes that ended.
    pub fn step(
        &mut self,
        ac: &ActorCritic,
        stochastic: bool,
        noise_std: f32,
    ) -> Result<Vec<Finished>, LearnError> {
        let actions = act(ac, stochastic, noise_std, &mut self.slots, &mut self.memory)?;
        type Stepped = (Action, Option<Action>, Result<StepResult, EnvError>);
        let results: Vec<Stepped> = self.pool.install(|| {
            self.slots
                .par_iter_mut()
                .zip(actions.par_iter())
                .map(|(s, a)| {
                    let a = s.demonstration().unwrap_or(*a);
                    s.step(a)
                })
                .collect()
        });
        let mut finished = Vec::new();
        for (i, (s, (a, label, r))) in self.slots.iter_mut().zip(results).enumerate() {
            let r = r?;
            s.record(a, label, &r);
            if r.outcome.is_done() {
                finished.push(Finished {
                    slot: i,
                    outcome: r.outcome,
                });
            }
        }
        Ok(finished)
    }

    /// Takes the finished episode out of `slot`.
    pub fn take(&mut self, slot: usize) -> (Episode, Flown) {
        let s = &mut self.slots[slot];
        let mut episode = std::mem::replace(&mut s.episode, Episode::start(s.obs.0));
        let demo = s.demonstrator.is_some().then_some(self.cfg.demos.by);
        episode.expert = demo.is_some() && s.env.outcome() == Outcome::Success;
        let flown = Flown {
            steps: episode.len(),
            ret: s.ret,
            stage: s.stage,
            env: row_name(&s.env.scenarios()[s.env.spec().scenario]),
            demo,
        };
        (episode, flown)
    }

    /// Starts new episodes in the finished slots, numbered from
    /// `*next_episode` in slot order; a new curriculum `stage` brings new
    /// environments.
    pub fn restart(
        &mut self,
        finished: &[Finished],
        stage: usize,
        next_episode: &mut u64,
    ) -> Result<(), LearnError> {
        for f in finished {
            let s = &mut self.slots[f.slot];
            if s.stage != stage {
                s.env = make_env(self.cfg, self.scenarios, stage)?;
                s.stage = stage;
            }
            s.index = *next_episode;
            *next_episode += 1;
        }
        let (train_seed, demos, teacher) = (self.cfg.seed, &self.cfg.demos, self.teacher);
        let restarted: Vec<usize> = finished.iter().map(|f| f.slot).collect();
        self.pool.install(|| {
            self.slots
                .par_iter_mut()
                .enumerate()
                .filter(|(i, _)| restarted.contains(i))
                .try_for_each(|(_, s)| {
                    let idx = s.index;
                    s.start(idx, train_seed, demos, teacher)
                })
        })?;
        Ok(())
    }
}

/// The batched actor step for all slots: actions (with exploration), the
/// recurrent state carried in `memory`, cleared for slots that start an
/// episode.
fn act(
    ac: &ActorCritic,
    stochastic: bool,
    noise_std: f32,
    slots: &mut [Slot],
    memory: &mut Memory,
) -> candle_core::Result<Vec<Action>> {
    let n = slots.len();
    let net = &ac.net;
    let mut x = Vec::with_capacity(n * net.input_dim());
    let mut fresh = Vec::with_capacity(n);
    for s in slots.iter() {
        x.extend_from_slice(&s.obs.0[..net.obs_dim]);
        if net.prev_action_input {
            x.extend_from_slice(&s.prev);
        }
        fresh.push(s.fresh);
    }
    let x = Tensor::from_vec(x, (n, net.input_dim()), &Device::Cpu)?;
    let out = memory.step(&ac.actor, &x, &fresh)?;
    let mut nu = Vec::with_capacity(n * ACT_DIM);
    for s in slots.iter_mut() {
        let t = normal(&mut s.noise, &[ACT_DIM])?.to_vec1::<f32>()?;
        nu.extend_from_slice(&t);
    }
    let nu = Tensor::from_vec(nu, (n, 1, ACT_DIM), &Device::Cpu)?;
    let a = if stochastic {
        out.sample(&nu, false)?.0
    } else {
        (out.mean_action()? + (nu * noise_std as f64)?)?.clamp(-1.0, 1.0)?
    };
    let a: Vec<f32> = a.flatten_all()?.to_vec1()?;
    Ok(a.chunks_exact(ACT_DIM)
        .map(|c| [c[0], c[1], c[2]])
        .collect())
}
