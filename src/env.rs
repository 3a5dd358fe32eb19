//! The POMDP episode: reset draws a world, a start and a target from a seed;
//! step flies one action and returns the observation, the reward and the
//! outcome. The world is immutable and shared; an episode owns only its
//! vehicle state, its counters and its scratch buffers.

use std::sync::Arc;

use nalgebra::Point3;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::InputError;
use crate::observation::{BodyVelocity, GoalVector, Layout, Normalisation, Observation, RangeScan};
use crate::realism::flight::{Arrival, Realistic};
use crate::realism::{Preset, Realism, RealismSpec};
use crate::reward::{RewardConfig, RewardTerms, StepFacts};
use crate::seed;
use crate::sensing::{SensorConfig, FORWARD_BEAM};
use crate::vehicle::{sanitize, Action, VehicleConfig, VehicleState};
use crate::world::generate::Knobs;
use crate::world::{generate, Contact, EnvKind, Scenario, Scratch, World};

/// Default of [`EnvConfig::arrival_margin_m`] and of `fly`'s
/// `--arrival-margin`, m. px4-like's position estimate (σ 0.1 m plus a
/// drift of 0.02 m/√s) is off by about 0.27 m along any line after 150 s of
/// flight, so an estimate 0.5 m inside the radius is inside it in truth
/// about 97 % of the time (docs/deploy.md).
pub const ARRIVAL_MARGIN_M: f32 = 0.5;

/// Episode rules and every constant of the environment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// Time step, s (paper: 1).
    pub dt_s: f32,
    /// Episode time limit, s (paper: 300); reaching it is "trapped".
    pub max_time_s: f32,
    /// The step's segment must pass this close to the target, m.
    pub goal_radius_m: f32,
    /// Where the position estimate is not exact (realism's position noise
    /// or drift), the vehicle believes it has arrived only when its
    /// estimate is this far inside `goal_radius_m`, as `fly` does
    /// (`--arrival-margin`); an arrival so believed with the true position
    /// outside the radius is [`Outcome::Short`]. Unused where the estimate
    /// is the truth. m; absent: [`ARRIVAL_MARGIN_M`], or half the goal
    /// radius where that is smaller ([`EnvConfig::arrival_margin`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub arrival_margin_m: Option<f32>,
    /// Speed, acceleration and turn limits, and the collision radius.
    pub vehicle: VehicleConfig,
    /// Beam layout, range and footprint of the rangefinders.
    pub sensor: SensorConfig,
    /// How ranges and the goal vector are scaled into the policy's input.
    pub normalisation: Normalisation,
    /// Which prefix of the observation a network trained here reads (1:
    /// ranges and goal, 2: and the velocity, 3: and the headroom below the
    /// operating ceiling; `observation.rs`). Layout 1
    /// unless asked, so that every committed config trains what it did.
    #[serde(skip_serializing_if = "is_layout_1")]
    pub observation_layout: Layout,
    /// Weights of the reward's terms (paper, eq. 8-11; docs/reward.md).
    pub reward: RewardConfig,
    /// The `[realism]` table: a preset and overrides (docs/realism.md);
    /// absent = ideal, and then not written out either.
    #[serde(skip_serializing_if = "RealismSpec::is_empty")]
    pub realism: RealismSpec,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            dt_s: 1.0,
            max_time_s: 300.0,
            goal_radius_m: 2.0,
            arrival_margin_m: None,
            vehicle: VehicleConfig::default(),
            sensor: SensorConfig::default(),
            normalisation: Normalisation::default(),
            observation_layout: Layout::default(),
            reward: RewardConfig::default(),
            realism: RealismSpec::default(),
        }
    }
}

impl EnvConfig {
    /// How far inside the goal radius the estimate must be for an arrival
    /// ([`EnvConfig::arrival_margin_m`]): the one set, else the default, at
    /// most half the radius so that a small goal keeps a reachable one.
    pub fn arrival_margin(&self) -> f32 {
        self.arrival_margin_m
            .unwrap_or(ARRIVAL_MARGIN_M.min(0.5 * self.goal_radius_m))
    }

    /// The constants in a TOML file (the defaults without one), checked:
    /// what `--env-config FILE` and the Python `config=` argument read.
    pub fn load(path: Option<&std::path::Path>) -> Result<Self, InputError> {
        match path {
            None => EnvConfig::default().validated(),
            Some(p) => crate::fsutil::read_toml::<EnvConfig>(p)?
                .validated()
                .map_err(|e| InputError::Parse {
                    path: p.to_path_buf(),
                    message: e.to_string(),
                }),
        }
    }

    /// The realism knobs: the table's preset and overrides, resolved.
    pub fn realism(&self) -> Realism {
        self.realism.resolve()
    }

    /// The same constants with `preset` as the realism base (`--realism`):
    /// the file's overrides still apply on top of it.
    pub fn with_realism_preset(mut self, preset: Option<Preset>) -> Result<Self, InputError> {
        if let Some(p) = preset {
            self.realism.preset = Some(p);
        }
        self.validated()
    }

    /// Checks the values that would make episodes meaningless.
    pub fn validated(self) -> Result<Self, InputError> {
        let pos = |name: &str, v: f32| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(InputError::invalid(
                    name,
                    format!("must be positive, got {v}"),
                ))
            }
        };
        pos("env.dt_s", self.dt_s)?;
        pos("env.max_time_s", self.max_time_s)?;
        pos("env.goal_radius_m", self.goal_radius_m)?;
        if let Some(m) = self
            .arrival_margin_m
            .filter(|m| !(m.is_finite() && *m >= 0.0 && *m < self.goal_radius_m))
        {
            return Err(InputError::invalid(
                "env.arrival_margin_m",
                format!(
                    "{m} m is not a margin in [0, goal_radius_m = {} m)",
                    self.goal_radius_m
                ),
            ));
        }
        pos("env.vehicle.max_speed_mps", self.vehicle.max_speed_mps)?;
        pos("env.vehicle.radius_m", self.vehicle.radius_m)?;
        pos("env.sensor.range_m", self.sensor.range_m)?;
        pos(
            "env.normalisation.range_max_m",
            self.normalisation.range_max_m,
        )?;
        pos(
            "env.normalisation.distance_scale_m",
            self.normalisation.distance_scale_m,
        )?;
        pos(
            "env.normalisation.velocity_scale_mps",
            self.normalisation.velocity_scale_mps,
        )?;
        pos(
            "env.normalisation.headroom_scale_m",
            self.normalisation.headroom_scale_m,
        )?;
        self.realism()
            .validated(self.vehicle.max_speed_mps, self.dt_s)?;
        if self.max_time_s / self.dt_s > 1e6 {
            return Err(InputError::invalid(
                "env.max_time_s",
                "more than a million steps per episode",
            ));
        }
        Ok(self)
    }
}

fn is_layout_1(l: &Layout) -> bool {
    *l == Layout::Goal
}

/// How an episode stands after a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Still flying.
    Running,
    /// Reached the target.
    Success,
    /// Touched an obstacle, the ground, the ceiling or the boundary.
    Collision,
    /// The time limit came first.
    Trapped,
    /// Declared arrival on its position estimate while the true position
    /// was outside the goal radius: the vehicle stops short, believing it
    /// is there (only under realism's estimate noise and drift; `fly`
    /// cannot tell this from a success, the SITL's truth can).
    Short,
}

impl Outcome {
    /// Its lower-case word, as serialised.
    pub fn word(self) -> &'static str {
        match self {
            Outcome::Running => "running",
            Outcome::Success => "success",
            Outcome::Collision => "collision",
            Outcome::Trapped => "trapped",
            Outcome::Short => "short",
        }
    }

    /// Whether the episode is over.
    pub fn is_done(self) -> bool {
        self != Outcome::Running
    }

    /// Whether the episode ended in a true terminal state (no bootstrapping
    /// past it); the time limit is a truncation, not a termination.
    pub fn is_terminal(self) -> bool {
        matches!(self, Outcome::Success | Outcome::Collision | Outcome::Short)
    }
}

/// Everything an episode is, drawn from its seed.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSpec {
    /// The seed it was drawn from.
    pub seed: u64,
    /// Index into the environment's scenario list.
    pub scenario: usize,
    /// Seed of the world's obstacles.
    pub world_seed: u64,
    /// Start position.
    pub start: Point3<f32>,
    /// Start heading, rad.
    pub heading: f32,
    /// Target position.
    pub goal: Point3<f32>,
}

impl Default for EpisodeSpec {
    /// A placeholder (before the first reset, and for records read back
    /// from JSON, which do not carry their spec).
    fn default() -> Self {
        EpisodeSpec {
            seed: 0,
            scenario: 0,
            world_seed: 0,
            start: Point3::new(0.0, 0.0, 10.0),
            heading: 0.0,
            goal: Point3::new(0.0, 0.0, 10.0),
        }
    }
}

/// The result of one step.
#[derive(Debug, Clone, Copy)]
pub struct StepResult {
    /// The observation after the step.
    pub observation: Observation,
    /// The total reward of the step.
    pub reward: f32,
    /// The reward split into its terms, for metrics.
    pub terms: RewardTerms,
    /// How the episode stands.
    pub outcome: Outcome,
}

/// Errors an environment can report.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// No free start/target pair could be found (the world is too dense).
    #[error(
        "no free start and target found in {world} after {attempts} attempts (density too high?)"
    )]
    NoFreeSpace {
        /// World name.
        world: String,
        /// Attempts made.
        attempts: usize,
    },
    /// The action has a NaN or infinite channel.
    #[error("action {0:?} is not finite")]
    BadAction(Action),
    /// `step` was called on a finished episode.
    #[error("step after the episode ended ({0:?})")]
    Finished(Outcome),
    /// An environment needs at least one scenario.
    #[error("no scenario given")]
    NoScenario,
    /// `[mission] solvable = true`, but no draw gave a mission the oracle
    /// can solve (the scenario file is at fault).
    #[error(
        "field `mission.solvable`: the oracle solved none of {attempts} missions drawn in {world} (goals sealed off, or the band too narrow?)"
    )]
    Unsolvable {
        /// World (scenario) name.
        world: String,
        /// Draws tried.
        attempts: usize,
    },
}

impl crate::error::Blame for EnvError {
    fn is_input(&self) -> bool {
        matches!(self, EnvError::Unsolvable { .. })
    }
}

/// Draws tried per episode when its scenario asks for solvable missions,
/// before the scenario is declared unsolvable.
pub const MAX_DRAWS: usize = 20;

/// A navigation environment over a set of scenarios.
pub struct Env {
    config: EnvConfig,
    scenarios: Arc<Vec<Scenario>>,
    knobs: Knobs,
    world: Arc<World>,
    world_key: Option<(usize, u64)>,
    spec: EpisodeSpec,
    state: VehicleState,
    /// The vehicle's own estimate of `state` at the latest observation:
    /// what the observation was built from, and what `fly` reads from
    /// telemetry.
    believed: VehicleState,
    step_count: usize,
    outcome: Outcome,
    goal_distance: f32,
    path_length: f32,
    last_scan: RangeScan,
    last_contact: Option<Contact>,
    scratch: Scratch,
    redraws: usize,
    realism: Option<Realism>,
    /// Domain randomisation: each episode draws its own realism.
    randomise: bool,
    realistic: Option<Box<Realistic>>,
    /// The controller flies on the true pose: judge its arrival on it.
    arrival_on_truth: bool,
}

impl Env {
    /// An environment that draws among `scenarios` (e.g. ENV-I..IV).
    pub fn new(
        config: EnvConfig,
        scenarios: Vec<Scenario>,
        knobs: Knobs,
    ) -> Result<Self, EnvError> {
        if scenarios.is_empty() {
            return Err(EnvError::NoScenario);
        }
        let spec = EpisodeSpec::default();
        let world = Arc::new(World::empty([10.0, 10.0], 100.0));
        let state = VehicleState::at_rest(spec.start, 0.0);
        let realism = Some(config.realism()).filter(|r| !r.is_ideal());
        let last_scan = RangeScan::from_simulation(
            [config.sensor.range_m; crate::observation::NUM_BEAMS],
            config.sensor.range_m,
        );
        Ok(Env {
            config,
            scenarios: Arc::new(scenarios),
            knobs,
            world,
            world_key: None,
            spec,
            state,
            believed: state,
            step_count: 0,
            outcome: Outcome::Running,
            goal_distance: 0.0,
            path_length: 0.0,
            last_scan,
            last_contact: None,
            scratch: Scratch::default(),
            redraws: 0,
            realism,
            randomise: false,
            realistic: None,
            arrival_on_truth: false,
        })
    }

    /// The same environment with every episode's realism drawn from its
    /// seed ([`crate::realism::randomised`]) instead of the config's.
    pub fn with_randomised_realism(mut self) -> Self {
        self.randomise = true;
        self
    }

    /// The four paper environments.
    pub fn paper(config: EnvConfig, envs: &[EnvKind], knobs: Knobs) -> Result<Self, EnvError> {
        Env::new(config, envs.iter().map(|e| e.scenario()).collect(), knobs)
    }

    /// The environment's constants.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    /// The density and scale multipliers its worlds are built with.
    pub fn knobs(&self) -> Knobs {
        self.knobs
    }

    /// The scenarios this environment draws from.
    pub fn scenarios(&self) -> &[Scenario] {
        &self.scenarios
    }

    /// The world of the current episode (shared, reloaded only when an
    /// episode needs another).
    pub fn world(&self) -> &Arc<World> {
        &self.world
    }

    /// What the current episode was drawn as.
    pub fn spec(&self) -> &EpisodeSpec {
        &self.spec
    }

    /// The vehicle's state after the latest step.
    pub fn state(&self) -> &VehicleState {
        &self.state
    }

    /// The vehicle's estimate of its state at the latest observation
    /// (under realism the noisy, drifting pose and the velocity the loop
    /// flies; without it the true state): what `fly` builds from the
    /// autopilot's telemetry, shown to controllers through
    /// [`crate::controller::Controller::see_estimate`].
    pub fn believed_state(&self) -> &VehicleState {
        &self.believed
    }

    /// The episode's time limit, s: the config's `max_time_s`, longer in a
    /// scaled-up world ([`Knobs::time_limit_s`]).
    pub fn time_limit_s(&self) -> f32 {
        self.knobs.time_limit_s(self.config.max_time_s)
    }

    /// [`Env::time_limit_s`] in control steps.
    pub fn max_steps(&self) -> usize {
        (self.time_limit_s() / self.config.dt_s).round().max(1.0) as usize
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.step_count
    }

    /// Distance flown in this episode, m.
    pub fn path_length_m(&self) -> f32 {
        self.path_length
    }

    /// Straight-line distance from the vehicle to the target, m.
    pub fn goal_distance_m(&self) -> f32 {
        self.goal_distance
    }

    /// The ranges the latest observation was built from.
    pub fn last_scan(&self) -> &RangeScan {
        &self.last_scan
    }

    /// How the episode stands.
    pub fn outcome(&self) -> Outcome {
        self.outcome
    }

    /// How many times the latest [`Env::draw`] redrew a mission the oracle
    /// could not solve (0 unless the scenario asks for solvable missions).
    pub fn redraws(&self) -> usize {
        self.redraws
    }

    /// Draws the episode of `seed`: scenario, world, start, heading, target.
    /// Where the drawn scenario says `[mission] solvable = true`, a mission
    /// the oracle cannot solve is drawn again from the next sub-seed
    /// ([`seed::stream::REDRAW`]), at most [`MAX_DRAWS`] times in all.
    pub fn draw(&mut self, seed: u64) -> Result<EpisodeSpec, EnvError> {
        self.redraws = 0;
        let mut spec = self.draw_from(seed, seed)?;
        while self.scenarios[spec.scenario].mission.solvable && !self.oracle_solves(&spec) {
            self.redraws += 1;
            if self.redraws >= MAX_DRAWS {
                return Err(EnvError::Unsolvable {
                    world: self.world.name.clone(),
                    attempts: MAX_DRAWS,
                });
            }
            let sub = seed::derive(seed, seed::stream::REDRAW + self.redraws as u64);
            spec = self.draw_from(seed, sub)?;
        }
        Ok(spec)
    }

    /// Whether the oracle finds a path for the mission of `spec` (whose
    /// world is loaded).
    fn oracle_solves(&self, spec: &EpisodeSpec) -> bool {
        let band = crate::oracle::Band::of(&self.scenarios[spec.scenario]);
        let cfg = crate::oracle::OracleConfig::default();
        let radius = self.config.vehicle.radius_m;
        crate::oracle::plan(&self.world, &spec.start, &spec.goal, band, radius, &cfg).is_some()
    }

    /// One draw of the episode `seed` from the generator of `sub` (the
    /// seed itself for the first draw, so that worlds without the oracle
    /// check draw exactly as they always did).
    fn draw_from(&mut self, seed: u64, sub: u64) -> Result<EpisodeSpec, EnvError> {
        let mut rng = seed::rng(sub, seed::stream::EPISODE);
        let scenario = rng.random_range(0..self.scenarios.len());
        let world_seed = rng.random::<u64>();
        self.load_world(scenario, world_seed);
        let mission = &self.scenarios[scenario].mission;
        let side = self.knobs.scale.sqrt();
        let (dlo, dhi) = (
            mission.distance_m.lo() * side,
            mission.distance_m.hi() * side,
        );
        let (alo, ahi) = (mission.altitude_m.lo(), mission.altitude_m.hi());
        let clearance = mission.clearance_m.max(self.config.vehicle.radius_m);
        let margin = clearance + 5.0;
        let half = self.world.half_extent;
        let inside = |p: &Point3<f32>| p.x.abs() < half[0] - margin && p.y.abs() < half[1] - margin;
        let uniform = |rng: &mut rand_chacha::ChaCha8Rng, lo: f32, hi: f32| {
            if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            }
        };
        const ATTEMPTS: usize = 2000;
        for _ in 0..ATTEMPTS {
            let start = Point3::new(
                uniform(&mut rng, -half[0] + margin, half[0] - margin),
                uniform(&mut rng, -half[1] + margin, half[1] - margin),
                uniform(&mut rng, alo, ahi),
            );
            let dist = uniform(&mut rng, dlo, dhi);
            let bearing = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
            let galt = uniform(&mut rng, alo, ahi);
            let dz = galt - start.z;
            let horizontal = (dist * dist - dz * dz).max(0.0).sqrt();
            let goal = Point3::new(
                start.x + horizontal * bearing.cos(),
                start.y + horizontal * bearing.sin(),
                galt,
            );
            if !inside(&goal)
                || !self
                    .world
                    .sphere_is_free(&start, clearance, &mut self.scratch)
                || !self
                    .world
                    .sphere_is_free(&goal, clearance, &mut self.scratch)
            {
                continue;
            }
            let heading = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
            return Ok(EpisodeSpec {
                seed,
                scenario,
                world_seed,
                start,
                heading,
                goal,
            });
        }
        Err(EnvError::NoFreeSpace {
            world: self.world.name.clone(),
            attempts: ATTEMPTS,
        })
    }

    fn load_world(&mut self, scenario: usize, world_seed: u64) {
        if self.world_key != Some((scenario, world_seed)) {
            self.world = Arc::new(generate(&self.scenarios[scenario], world_seed, self.knobs));
            self.world_key = Some((scenario, world_seed));
        }
    }

    /// Whether the episodes from now on are flown by a controller that sees
    /// the true pose ([`crate::controller::Controller::flies_on_true_pose`]):
    /// its arrival is then judged on the truth, not on the estimate it never
    /// used (docs/realism.md, "Arrival").
    pub fn judge_arrival_on_truth(&mut self, yes: bool) {
        self.arrival_on_truth = yes;
    }

    /// Starts the episode of `seed` and returns its first observation.
    pub fn reset(&mut self, seed: u64) -> Result<Observation, EnvError> {
        let spec = self.draw(seed)?;
        Ok(self.reset_to(spec))
    }

    /// Starts a given episode (its world is generated or reused).
    pub fn reset_to(&mut self, spec: EpisodeSpec) -> Observation {
        self.load_world(spec.scenario, spec.world_seed);
        self.start(spec)
    }

    /// Starts an episode in a world the caller built (tests, hand-made worlds).
    pub fn reset_in(&mut self, world: Arc<World>, spec: EpisodeSpec) -> Observation {
        self.world = world;
        self.world_key = None;
        self.start(spec)
    }

    fn start(&mut self, spec: EpisodeSpec) -> Observation {
        self.state = VehicleState::at_rest(spec.start, spec.heading);
        self.spec = spec;
        self.step_count = 0;
        self.outcome = Outcome::Running;
        self.last_contact = None;
        self.path_length = 0.0;
        self.goal_distance = (self.spec.goal - self.state.position).norm();
        self.realistic = self
            .episode_realism()
            .map(|r| Box::new(Realistic::new(&r, self.spec.seed, &self.state)));
        self.observe(0.0)
    }

    /// The realism the current episode flies under: its own draw under
    /// domain randomisation, else the config's (None: the ideal vehicle).
    pub fn episode_realism(&self) -> Option<Realism> {
        if self.randomise {
            Some(crate::realism::randomised(self.spec.seed))
        } else {
            self.realism.clone()
        }
    }

    /// Scans and builds the observation at the current state, `dt` s after
    /// the previous one. Under realism the policy sees noisy ranges and an
    /// estimated pose; `last_scan` (and the reward) keep the truth.
    fn observe(&mut self, dt: f32) -> Observation {
        self.last_scan = self.config.sensor.scan(
            &self.world,
            &self.state.position,
            self.state.heading,
            &mut self.scratch,
        );
        let (scan, position, heading, velocity) = match self.realistic.as_mut() {
            Some(r) => r.sense(&self.last_scan, &self.state, dt),
            None => (
                self.last_scan,
                self.state.position,
                self.state.heading,
                BodyVelocity {
                    forward_mps: self.state.speed,
                    right_mps: 0.0,
                    up_mps: self.state.climb,
                },
            ),
        };
        self.believed = VehicleState::believed(
            position,
            heading,
            &velocity.to_world(heading),
            self.config.vehicle.max_speed_mps,
        );
        let goal = GoalVector::new(&position, heading, &self.spec.goal)
            .expect("simulated state is finite");
        let headroom_m = self.world.operating_ceiling() - position.z;
        self.config
            .normalisation
            .observe(&scan, &goal, &velocity, headroom_m)
    }

    /// Flies one action for one time step: moves the vehicle, checks the swept
    /// step for collisions and the goal, scans, and scores the step.
    pub fn step(&mut self, action: Action) -> Result<StepResult, EnvError> {
        if self.outcome.is_done() {
            return Err(EnvError::Finished(self.outcome));
        }
        let action = sanitize(action).ok_or(EnvError::BadAction(action))?;
        if self.realistic.is_some() {
            return Ok(self.step_realistic(action));
        }
        let cfg = &self.config;
        let from = self.state.position;
        let mut next = cfg.vehicle.step(&self.state, action, cfg.dt_s);
        let delta = next.position - from;
        let end = sweep_segment(
            &self.world,
            &from,
            &delta,
            cfg.vehicle.radius_m,
            (&self.spec.goal, cfg.goal_radius_m),
            &mut self.scratch,
        );
        let mut outcome = Outcome::Running;
        match end {
            SegmentEnd::Reached(tg) => {
                next.position = from + delta * tg;
                outcome = Outcome::Success;
            }
            SegmentEnd::Hit(tc, what) => {
                self.last_contact = Some(what);
                next.position = from + delta * tc;
                next.speed = 0.0;
                next.climb = 0.0;
                outcome = Outcome::Collision;
            }
            SegmentEnd::Clear => {}
        }
        self.path_length += (next.position - from).norm();
        self.state = next;
        Ok(self.finish_step(outcome))
    }

    /// [`Env::step`] under realism ([`Realistic::fly`]).
    fn step_realistic(&mut self, action: Action) -> StepResult {
        let cfg = &self.config;
        let r = self.realistic.as_mut().expect("checked by the caller");
        let f = r.fly(
            &cfg.vehicle,
            cfg.dt_s,
            &self.state,
            action,
            &self.world,
            &Arrival {
                goal: self.spec.goal,
                radius_m: cfg.goal_radius_m,
                margin_m: cfg.arrival_margin(),
                on_truth: self.arrival_on_truth,
            },
            &mut self.scratch,
        );
        let mut outcome = Outcome::Running;
        let mut next = f.state;
        if f.short {
            outcome = Outcome::Short;
        } else if f.reached {
            outcome = Outcome::Success;
        } else if let Some(what) = f.contact {
            self.last_contact = Some(what);
            next.speed = 0.0;
            next.climb = 0.0;
            outcome = Outcome::Collision;
        }
        self.path_length += f.path_m;
        self.state = next;
        self.finish_step(outcome)
    }

    /// Counts the step, applies the time limit, observes and scores.
    fn finish_step(&mut self, mut outcome: Outcome) -> StepResult {
        self.step_count += 1;
        if outcome == Outcome::Running && self.step_count >= self.max_steps() {
            outcome = Outcome::Trapped;
        }
        self.outcome = outcome;
        let prev = self.goal_distance;
        let observation = self.observe(self.config.dt_s);
        self.goal_distance = (self.spec.goal - self.state.position).norm();
        let cfg = &self.config;
        let terms = cfg.reward.terms(&StepFacts {
            prev_goal_distance_m: prev,
            goal_distance_m: self.goal_distance,
            min_range_m: self.last_scan.min_range_m(),
            forward_range_m: self.last_scan.ranges_m()[FORWARD_BEAM],
            max_range_m: cfg.sensor.range_m,
            speed_mps: self.state.speed,
            max_speed_mps: cfg.vehicle.max_speed_mps,
            success: outcome == Outcome::Success,
            collision: outcome == Outcome::Collision,
        });
        StepResult {
            observation,
            reward: terms.total(),
            terms,
            outcome,
        }
    }

    /// What the last step touched, if it ended in a collision.
    pub fn last_contact(&self) -> Option<Contact> {
        self.last_contact
    }
}

/// How a straight piece of flight from `from` by `delta` ends: whichever
/// comes first of a contact (an obstacle, the ground, the band's fence) and
/// coming within `goal_radius` of `goal`, as a fraction of `delta`.
#[derive(Debug, Clone, Copy)]
pub enum SegmentEnd {
    /// Within the goal radius at this fraction.
    Reached(f32),
    /// Touched this at this fraction.
    Hit(f32, Contact),
    /// Neither.
    Clear,
}

/// The segment's [`SegmentEnd`] for a vehicle of `radius` in `world`: the
/// one test that the env's step, its realistic sub-steps and their stop
/// after a believed arrival share.
pub fn sweep_segment(
    world: &World,
    from: &Point3<f32>,
    delta: &nalgebra::Vector3<f32>,
    radius: f32,
    (goal, goal_radius): (&Point3<f32>, f32),
    scratch: &mut Scratch,
) -> SegmentEnd {
    let to = from + delta;
    let hit = world.sweep_sphere(from, &to, radius, scratch);
    let hit = fence_contact(world, from, &to, hit);
    match (hit, first_within(from, delta, goal, goal_radius)) {
        (Some((tc, _)), Some(tg)) if tg < tc => SegmentEnd::Reached(tg),
        (Some((tc, what)), _) => SegmentEnd::Hit(tc, what),
        (None, Some(tg)) => SegmentEnd::Reached(tg),
        (None, None) => SegmentEnd::Clear,
    }
}

/// The operating band's rule, which the SITL applies too: a step that
/// takes the vehicle's centre above the world's fence (the scenario's
/// `ceiling_agl_m`) ends there, as a collision with [`Contact::Fence`],
/// unless `contact` (what the step's sweep touched) comes first.
pub fn fence_contact(
    world: &World,
    from: &Point3<f32>,
    to: &Point3<f32>,
    contact: Option<(f32, Contact)>,
) -> Option<(f32, Contact)> {
    let Some(top) = world.fence() else {
        return contact;
    };
    let t = if from.z > top {
        0.0
    } else if to.z > top {
        (top - from.z) / (to.z - from.z)
    } else {
        return contact;
    };
    match contact {
        Some((tc, c)) if tc <= t => Some((tc, c)),
        _ => Some((t, Contact::Fence)),
    }
}

/// The first fraction `t` in [0, 1] at which `from + t * delta` is within
/// `radius` of `goal`, if any.
pub fn first_within(
    from: &Point3<f32>,
    delta: &nalgebra::Vector3<f32>,
    goal: &Point3<f32>,
    radius: f32,
) -> Option<f32> {
    let f = from - goal;
    let c = f.norm_squared() - radius * radius;
    if c <= 0.0 {
        return Some(0.0);
    }
    let a = delta.norm_squared();
    if a == 0.0 {
        return None;
    }
    let b = 2.0 * f.dot(delta);
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / (2.0 * a);
    (0.0..=1.0).contains(&t).then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realism::Preset;

    #[test]
    fn the_default_arrival_margin_leaves_a_small_goal_reachable() {
        let cfg = EnvConfig::default();
        assert_eq!(cfg.arrival_margin(), ARRIVAL_MARGIN_M);
        let small = EnvConfig {
            goal_radius_m: 0.4,
            ..EnvConfig::default()
        }
        .validated()
        .unwrap();
        assert_eq!(small.arrival_margin(), 0.2);
        let set = EnvConfig {
            goal_radius_m: 0.4,
            arrival_margin_m: Some(0.4),
            ..EnvConfig::default()
        };
        let err = set.validated().unwrap_err().to_string();
        assert!(err.contains("env.arrival_margin_m"), "{err}");
    }

    #[test]
    fn config_file_is_read_and_checked() {
        assert_eq!(EnvConfig::load(None).unwrap(), EnvConfig::default());
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("env.toml");
        std::fs::write(&p, "dt_s = 0.5\n").unwrap();
        assert_eq!(EnvConfig::load(Some(&p)).unwrap().dt_s, 0.5);
        std::fs::write(&p, "dt_s = -1.0\n").unwrap();
        let e = EnvConfig::load(Some(&p)).unwrap_err().to_string();
        assert!(e.contains("env.dt_s"), "{e}");
        std::fs::write(&p, "observation_layout = 4\n").unwrap();
        let e = EnvConfig::load(Some(&p)).unwrap_err().to_string();
        assert!(
            e.contains("observation_layout") && e.contains("layout 4"),
            "{e}"
        );
        std::fs::write(&p, "observation_layout = 2\n").unwrap();
        let c = EnvConfig::load(Some(&p)).unwrap();
        assert_eq!(c.observation_layout, Layout::Velocity);
        std::fs::write(&p, "observation_layout = 3\n").unwrap();
        let c = EnvConfig::load(Some(&p)).unwrap();
        assert_eq!(c.observation_layout, Layout::Headroom);
        for field in ["velocity_scale_mps", "headroom_scale_m"] {
            std::fs::write(&p, format!("[normalisation]\n{field} = 0.0\n")).unwrap();
            let e = EnvConfig::load(Some(&p)).unwrap_err().to_string();
            assert!(e.contains(&format!("env.normalisation.{field}")), "{e}");
        }
        let e = EnvConfig::load(Some(&dir.path().join("missing.toml")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.toml"), "{e}");
    }

    /// Layout 2's velocity is the vehicle's own: ideal, the commanded speed
    /// at once; with px4-like's lag, behind it; in both, straight ahead.
    #[test]
    fn the_observation_carries_the_vehicle_velocity() {
        let world = Arc::new(World::empty([500.0, 500.0], 100.0));
        let spec = EpisodeSpec {
            start: Point3::new(0.0, 0.0, 10.0),
            goal: Point3::new(200.0, 0.0, 10.0),
            ..EpisodeSpec::default()
        };
        let forward = |preset: Preset| {
            let mut cfg = EnvConfig::default();
            cfg.realism.preset = Some(preset);
            cfg.realism.wind_mps = Some(0.0);
            cfg.realism.gust_mps = Some(0.0);
            let mut env = Env::paper(cfg, &[EnvKind::I], Knobs::default()).unwrap();
            let o = env.reset_in(Arc::clone(&world), spec.clone());
            let velocity = Layout::Goal.width()..Layout::Velocity.width();
            assert_eq!(o.0[velocity], [0.0; 3], "{preset:?}: at rest");
            let o = env.step([0.0, 1.0, 0.0]).unwrap().observation;
            let v = env.config().normalisation.velocity_scale_mps;
            (o.0[38] * v, o.0[39] * v, env.state().speed)
        };
        let (ideal, right, speed) = forward(Preset::Ideal);
        assert!(
            (ideal - speed).abs() < 1e-5 && ideal > 0.5,
            "{ideal} {speed}"
        );
        assert_eq!(right, 0.0);
        let (lagged, right, speed) = forward(Preset::Px4Like);
        assert!(lagged > 0.1 && lagged < ideal, "{lagged} against {ideal}");
        assert!(
            (lagged - speed).abs() < 0.3 && right.abs() < 0.3,
            "{lagged} {right} {speed}"
        );
    }

    /// Layout 3's headroom is the operating band's top (the world's
    /// ceiling where there is no band) minus the altitude, and falls as the
    /// vehicle climbs.
    #[test]
    fn the_observation_carries_the_headroom_below_the_band() {
        let spec = EpisodeSpec {
            start: Point3::new(0.0, 0.0, 10.0),
            goal: Point3::new(200.0, 0.0, 10.0),
            ..EpisodeSpec::default()
        };
        let w = Layout::Velocity.width();
        let mut env = Env::paper(EnvConfig::default(), &[EnvKind::I], Knobs::default()).unwrap();
        let scale = env.config().normalisation.headroom_scale_m;
        let banded = World::empty([500.0, 500.0], 100.0).with_fence(Some(30.0));
        let o = env.reset_in(Arc::new(banded), spec.clone());
        assert!((o.0[w] * scale - 20.0).abs() < 1e-4, "{}", o.0[w] * scale);
        let o = env.step([0.0, 0.0, 1.0]).unwrap().observation;
        let want = 30.0 - env.state().position.z;
        assert!(want < 20.0 && (o.0[w] * scale - want).abs() < 1e-4);
        let open = World::empty([500.0, 500.0], 100.0);
        let o = env.reset_in(Arc::new(open), spec);
        assert_eq!(o.0[w], 1.0, "90 m below the ceiling reads full");
    }

    #[test]
    fn goal_distance_follows_the_vehicle() {
        let mut env = Env::paper(EnvConfig::default(), &[EnvKind::I], Knobs::default()).unwrap();
        env.reset(7).unwrap();
        let d0 = env.goal_distance_m();
        assert!((d0 - (env.spec().goal - env.spec().start).norm()).abs() < 1e-4);
        env.step([0.0, 1.0, 0.0]).unwrap();
        let d1 = env.goal_distance_m();
        assert!((d1 - (env.spec().goal - env.state().position).norm()).abs() < 1e-4);
        assert_ne!(d0, d1);
    }

    #[test]
    fn flying_above_the_band_is_a_fence_collision() {
        let world = World::empty([50.0, 50.0], 100.0).with_fence(Some(30.0));
        let p = |z| Point3::new(0.0, 0.0, z);
        assert_eq!(fence_contact(&world, &p(10.0), &p(30.0), None), None);
        let (t, c) = fence_contact(&world, &p(20.0), &p(40.0), None).unwrap();
        assert_eq!(c, Contact::Fence);
        assert!((t - 0.5).abs() < 1e-6, "{t}");
        // What the sweep touched first stays first; a later touch yields.
        let early = Some((0.2, Contact::Obstacle(3)));
        assert_eq!(fence_contact(&world, &p(20.0), &p(40.0), early), early);
        let late = Some((0.9, Contact::Obstacle(3)));
        assert_eq!(
            fence_contact(&world, &p(20.0), &p(40.0), late),
            Some((0.5, Contact::Fence))
        );
        // No band: the sweep's answer alone.
        let open = World::empty([50.0, 50.0], 100.0);
        assert_eq!(fence_contact(&open, &p(20.0), &p(90.0), None), None);
        // In an episode, on the ideal vehicle and under each realism
        // preset (whose sub-stepped flight tests the fence too): climbing
        // flat out ends in a fence collision.
        let world = Arc::new(world);
        for preset in [Preset::Ideal, Preset::Px4Like, Preset::Harsh] {
            let mut cfg = EnvConfig::default();
            cfg.realism.preset = Some(preset);
            let mut env = Env::paper(cfg, &[EnvKind::I], Knobs::default()).unwrap();
            let spec = EpisodeSpec {
                start: p(25.0),
                goal: Point3::new(40.0, 0.0, 25.0),
                ..EpisodeSpec::default()
            };
            env.reset_in(Arc::clone(&world), spec);
            let mut outcome = Outcome::Running;
            for _ in 0..20 {
                outcome = env.step([0.0, 0.0, 1.0]).unwrap().outcome;
                if outcome.is_done() {
                    break;
                }
            }
            assert_eq!(outcome, Outcome::Collision, "{preset:?}");
            assert_eq!(env.last_contact(), Some(Contact::Fence), "{preset:?}");
            assert!(env.state().position.z <= 30.0 + 1e-3, "{preset:?}");
        }
    }

    /// Missions in a world scaled up are longer by the side's factor, and
    /// so is the time they may take; a smaller world keeps the limit.
    #[test]
    fn the_time_limit_grows_with_the_missions_of_a_scaled_world() {
        let limit = |scale: f32| {
            let knobs = Knobs {
                scale,
                ..Knobs::default()
            };
            let env = Env::paper(EnvConfig::default(), &[EnvKind::I], knobs).unwrap();
            (env.time_limit_s(), env.max_steps())
        };
        assert_eq!(limit(1.0), (300.0, 300));
        assert_eq!(limit(4.0), (600.0, 600));
        assert_eq!(limit(0.25), (300.0, 300));
    }

    #[test]
    fn a_randomised_env_flies_each_episode_under_its_own_seeded_realism() {
        let fly = |randomise: bool, seed: u64| {
            let env = Env::paper(EnvConfig::default(), &[EnvKind::II], Knobs::default()).unwrap();
            let mut env = if randomise {
                env.with_randomised_realism()
            } else {
                env
            };
            let mut obs = vec![env.reset(seed).unwrap()];
            for _ in 0..5 {
                obs.push(env.step([0.2, 0.8, 0.0]).unwrap().observation);
            }
            (obs, env.state().position)
        };
        assert_eq!(fly(true, 3), fly(true, 3), "the same seed, the same noise");
        let (ideal, at) = fly(false, 3);
        let (noisy, drawn_at) = fly(true, 3);
        assert_ne!(ideal, noisy, "the ideal config is not what flies");
        assert_ne!(at, drawn_at, "the drawn response and wind move the vehicle");
    }

    #[test]
    fn segment_goal_test() {
        let from = Point3::new(0.0, 0.0, 0.0);
        let d = nalgebra::Vector3::new(3.0, 0.0, 0.0);
        let t = first_within(&from, &d, &Point3::new(1.5, 1.0, 0.0), 2.0).unwrap();
        assert!(t < 0.5);
        assert!(first_within(&from, &d, &Point3::new(1.5, 2.5, 0.0), 2.0).is_none());
        assert!(first_within(&from, &d, &Point3::new(10.0, 0.0, 0.0), 2.0).is_none());
    }
}

#[cfg(test)]
mod redraw_tests {
    use super::*;
    use crate::error::Blame;

    fn scenario(name: &str) -> Scenario {
        let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data")
            .join(name);
        Scenario::load(&path).unwrap()
    }

    /// Missions sealed off are drawn again, only when the scenario asks;
    /// without the field the same seed gives the first, unsolvable draw.
    #[test]
    fn unsolvable_missions_are_redrawn() {
        let sealed = scenario("sealed.toml");
        assert!(sealed.mission.solvable);
        let mut open = sealed.clone();
        open.mission.solvable = false;
        let cfg = EnvConfig::default();
        let mut env = Env::new(cfg.clone(), vec![sealed], Knobs::default()).unwrap();
        let mut plain = Env::new(cfg, vec![open], Knobs::default()).unwrap();
        let mut redrawn = 0;
        for seed in 0..12 {
            let spec = env.draw(seed).unwrap();
            assert!(env.oracle_solves(&spec), "seed {seed}");
            let first = plain.draw(seed).unwrap();
            assert_eq!(plain.redraws(), 0);
            if env.redraws() > 0 {
                redrawn += 1;
                assert_ne!(spec, first);
                assert!(
                    !plain.oracle_solves(&first),
                    "seed {seed} was redrawn though solvable"
                );
            } else {
                assert_eq!(spec, first);
            }
        }
        assert!(redrawn > 0, "no mission of 12 was sealed off");
    }

    #[test]
    fn a_scenario_without_solvable_missions_is_bad_input() {
        let mut env = Env::new(
            EnvConfig::default(),
            vec![scenario("unsolvable.toml")],
            Knobs::default(),
        )
        .unwrap();
        let e = env.draw(0).unwrap_err();
        assert!(
            matches!(
                e,
                EnvError::Unsolvable {
                    attempts: MAX_DRAWS,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.is_input());
        assert!(e.to_string().contains("mission.solvable"), "{e}");
    }
}
