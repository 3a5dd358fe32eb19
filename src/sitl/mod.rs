//! `navbridge sitl`: a MAVLink vehicle endpoint (system 1, component 1) that
//! steps the same world, vehicle and beams as the env, and answers like PX4
//! or ArduPilot copter would. Time is simulated and advances in fixed ticks
//! of `physics_dt_s` (20 ms by default), one every `physics_dt_s / speed` of
//! wall time, so tests can fly faster than real time. A tick is never
//! skipped: when the machine falls behind, the missed ticks run back to
//! back (up to [`MAX_CATCH_UP_TICKS`]; a longer stall makes the simulation
//! slower than `speed`), it never jumps ([`Schedule`]).
//!
//! Pieces: [`autopilot`] (modes, setpoint rules, response, collisions; pure),
//! [`telemetry`] (what goes on the wire, the [`Emitter`]), [`transport`] (UDP, TCP and serial
//! endpoints and fault injection), [`params`] (the parameter protocol),
//! [`obstacle_log`] (OBSTACLE_DISTANCE heard from a companion), and the
//! loop here that ties them together.

pub mod autopilot;
pub mod mission;
pub mod obstacle_log;
pub mod params;
pub mod telemetry;
pub mod transport;

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use nalgebra::Point3;
use rand::Rng;
use tokio::sync::{mpsc, watch};

use crate::env::{Env, EnvConfig, EnvError, EpisodeSpec};
use crate::error::InputError;
use crate::link::command::ack;
use crate::link::dialect::{MavCmd, MavResult, MavSeverity};
use crate::link::{Address, CommandArgs, Flavour, LinkError, Mode, Msg, SysComp};
use crate::observation::NUM_BEAMS;
use crate::world::generate::Knobs;
use crate::world::{Scenario, Scratch, World};
use autopilot::{Autopilot, Event, Response};
pub use telemetry::Emitter;
use telemetry::Streams;
pub use transport::LinkFaults;

/// Our system id.
pub const SYSTEM_ID: u8 = 1;
/// The autopilot component.
pub const COMPONENT_ID: u8 = 1;
/// Who the SITL is on the wire.
pub const VEHICLE: SysComp = SysComp::new(SYSTEM_ID, COMPONENT_ID);

/// The SITL's older sensor fault flags, all off by default. The range
/// noise is an override of the realism knob `range_sigma_m` (the sensors
/// are modelled by `crate::realism` as in `eval`); the dropout is a link
/// fault: the beam's DISTANCE_SENSOR is not sent at all (docs/realism.md).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SensorFaults {
    /// Gaussian noise added to every range, standard deviation, m (when
    /// above 0, replaces the realism's `range_sigma_m`).
    pub range_noise_m: f32,
    /// Probability that a beam's DISTANCE_SENSOR is not sent in a burst.
    pub beam_dropout: f32,
    /// A window in which the estimator disowns its horizontal position.
    pub estimator_outage: Option<EstimatorOutage>,
}

/// An estimator outage, as a GNSS loss on a vehicle without optical flow:
/// ESTIMATOR_STATUS / EKF_STATUS_REPORT lose their horizontal position and
/// velocity flags for `for_s` from `from_s` after the first velocity
/// setpoint (vehicle seconds). The position messages go on (the estimate
/// coasts); the SITL's autopilot does not act on it: the companion's
/// rules are what is tested.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorOutage {
    /// Start, s after the first velocity setpoint.
    pub from_s: f64,
    /// Length, s.
    pub for_s: f64,
}

impl EstimatorOutage {
    /// Whether the outage holds `since_s` after the first setpoint.
    pub fn covers(&self, since_s: f64) -> bool {
        (self.from_s..self.from_s + self.for_s).contains(&since_s)
    }
}

/// Everything a SITL run is.
#[derive(Debug, Clone)]
pub struct SitlConfig {
    /// The environment to fly in.
    pub scenario: Scenario,
    /// Density and scale knobs.
    pub knobs: Knobs,
    /// Episode seed: draws the world, start and goal as the env does.
    pub seed: u64,
    /// Env constants (vehicle limits, sensor, goal radius).
    pub env: EnvConfig,
    /// Which autopilot to emulate.
    pub flavour: Flavour,
    /// Endpoints (udpin, udpout, tcpin, tcpout, serial).
    pub endpoints: Vec<Address>,
    /// Vehicle response model.
    pub response: Response,
    /// Loss, latency and duplication on every endpoint.
    pub link_faults: LinkFaults,
    /// Range noise and beam dropout.
    pub sensor_faults: SensorFaults,
    /// Simulated seconds per wall-clock second.
    pub speed: f32,
    /// Physics step, simulated seconds.
    pub physics_dt_s: f32,
    /// Home latitude, longitude (deg) and altitude AMSL (m).
    pub home_global: [f64; 3],
    /// MAVLink 2 signing from the start (`--signing-key`); without it the
    /// SITL signs nothing until a SETUP_SIGNING hands it a key.
    pub signing: Option<crate::link::signing::SigningSetup>,
    /// Parameter values over the flavour's defaults (see [`params`]).
    pub params: std::collections::BTreeMap<String, f64>,
    /// Where accepted PARAM_SETs are saved (`--params`).
    pub params_file: Option<std::path::PathBuf>,
}

impl SitlConfig {
    /// Defaults for `scenario` and `seed`: PX4, the two standard udpout
    /// endpoints, ideal response, no faults, real time.
    pub fn new(scenario: Scenario, seed: u64) -> Self {
        SitlConfig {
            scenario,
            knobs: Knobs::default(),
            seed,
            env: EnvConfig::default(),
            flavour: Flavour::Px4,
            endpoints: vec![
                "udpout:127.0.0.1:14540".parse().expect("literal address"),
                "udpout:127.0.0.1:14550".parse().expect("literal address"),
            ],
            response: Response::Ideal,
            link_faults: LinkFaults::default(),
            sensor_faults: SensorFaults::default(),
            speed: 1.0,
            physics_dt_s: 0.02,
            home_global: [47.397_742, 8.545_594, 488.0],
            signing: None,
            params: Default::default(),
            params_file: None,
        }
    }

    /// Checks the values a user can get wrong.
    pub fn validated(self) -> Result<Self, InputError> {
        let unit = |what: &str, v: f32| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(InputError::invalid(
                    what,
                    format!("{v} is not a probability in [0, 1]"),
                ))
            }
        };
        unit("--loss", self.link_faults.loss)?;
        unit("--duplicate", self.link_faults.duplicate)?;
        unit("--beam-dropout", self.sensor_faults.beam_dropout)?;
        if !(self.sensor_faults.range_noise_m.is_finite()
            && self.sensor_faults.range_noise_m >= 0.0)
        {
            return Err(InputError::invalid(
                "--range-noise",
                "must be a non-negative number of metres",
            ));
        }
        if let Some(o) = self.sensor_faults.estimator_outage {
            let ok =
                o.from_s.is_finite() && o.for_s.is_finite() && o.from_s >= 0.0 && o.for_s > 0.0;
            if !ok {
                return Err(InputError::invalid(
                    "--estimator-outage",
                    format!(
                        "{},{}: FROM must be at least 0 s and FOR more than 0 s",
                        o.from_s, o.for_s
                    ),
                ));
            }
        }
        if self.link_faults.latency > Duration::from_secs(10) {
            return Err(InputError::invalid("--latency-ms", "more than 10 s"));
        }
        if !(self.speed.is_finite() && (0.1..=50.0).contains(&self.speed)) {
            return Err(InputError::invalid(
                "--speed",
                format!("{} is outside [0.1, 50]", self.speed),
            ));
        }
        let [lat, lon, alt] = self.home_global;
        if !(lat.abs() <= 89.0 && lon.abs() <= 180.0 && alt.is_finite()) {
            return Err(InputError::invalid(
                "--home",
                "latitude must be within ±89°, longitude within ±180°",
            ));
        }
        if self.endpoints.is_empty() {
            return Err(InputError::invalid(
                "--mavlink",
                "at least one endpoint is needed",
            ));
        }
        Ok(self)
    }
}

/// The mission the SITL drew from its seed, in the vehicle's local frame
/// (origin on the ground below the start, NED horizontal, altitude up).
#[derive(Debug, Clone)]
pub struct Mission {
    /// The env episode it came from.
    pub spec: EpisodeSpec,
    /// The obstacles, shared with the env that drew them.
    pub world: Arc<World>,
    /// The local origin in world coordinates (ground below the start).
    pub origin: Point3<f32>,
    /// Goal in the local frame: north, east, altitude (m).
    pub goal_local: Point3<f32>,
    /// Altitude to take off to (the start's), m.
    pub takeoff_alt_m: f32,
    /// Seeds skipped because the take-off column was blocked.
    pub skipped: u64,
    /// The harness's time limit for it, s, where that is not `fly`'s
    /// default (a world scaled up: [`crate::world::generate::Knobs::time_factor`]).
    pub max_time_s: Option<f32>,
}

impl Mission {
    /// Draws the episode of `seed` (or the next one whose take-off column,
    /// straight up from the ground to the start, is clear).
    pub fn draw(cfg: &SitlConfig) -> Result<Mission, EnvError> {
        let mut env = Env::new(cfg.env.clone(), vec![cfg.scenario.clone()], cfg.knobs)?;
        let mut scratch = Scratch::default();
        let r = cfg.env.vehicle.radius_m;
        for skipped in 0..1000u64 {
            let spec = env.draw(crate::seed::sitl_attempt(cfg.seed, skipped))?;
            let world = Arc::clone(env.world());
            let ground = Point3::new(spec.start.x, spec.start.y, r + 0.05);
            let clear = spec.start.z > ground.z
                && world
                    .sweep_sphere(&ground, &spec.start, r, &mut scratch)
                    .is_none();
            if clear {
                let origin = Point3::new(spec.start.x, spec.start.y, 0.0);
                return Ok(Mission {
                    goal_local: Point3::new(
                        spec.goal.x - origin.x,
                        spec.goal.y - origin.y,
                        spec.goal.z,
                    ),
                    takeoff_alt_m: spec.start.z,
                    origin,
                    world,
                    spec,
                    skipped,
                    max_time_s: (cfg.knobs.time_factor() > 1.0).then(|| env.time_limit_s()),
                });
            }
        }
        Err(EnvError::NoFreeSpace {
            world: cfg.scenario.name.clone(),
            attempts: 1000,
        })
    }

    /// The `fly` arguments that fly this mission. Centimetres, so that
    /// the goal `fly` judges its arrival by is the harness's to within
    /// 1 cm: at decimetres a `fly` that held "1.9 m from the goal" could be
    /// outside the goal radius the SITL and the harness score.
    pub fn fly_args(&self) -> String {
        let mut args = format!(
            "--goal {:.2},{:.2},{:.2} --takeoff-alt {:.2}",
            self.goal_local.x, self.goal_local.y, self.goal_local.z, self.takeoff_alt_m
        );
        // The world's operating band is its fence: the SITL crashes a
        // vehicle above it, so the bridge's geofence holds at it too (home
        // is on the ground, so altitude above home is above ground here).
        if let Some(top) = self.world.fence() {
            args.push_str(&format!(" --fence-max-alt {top:.1}"));
        }
        if let Some(t) = self.max_time_s {
            args.push_str(&format!(" --max-time {t:.0}"));
        }
        args
    }

    /// A human description (what `navbridge sitl` prints).
    pub fn describe(&self) -> String {
        let d = self.goal_local - Point3::new(0.0, 0.0, self.takeoff_alt_m);
        let mut s = format!(
            "{}: episode seed {}{}, world seed {}\n  start: world ({:.1}, {:.1}) on the ground = local origin; take off to {:.1} m\n  goal:  local N {:.1} E {:.1} alt {:.1} m ({:.0} m from the start)\n  fly with: {}",
            self.world.name,
            self.spec.seed,
            if self.skipped > 0 { format!(" (the requested seed's take-off column was blocked; skipped {})", self.skipped) } else { String::new() },
            self.spec.world_seed,
            self.origin.x,
            self.origin.y,
            self.takeoff_alt_m,
            self.goal_local.x,
            self.goal_local.y,
            self.goal_local.z,
            d.norm(),
            self.fly_args(),
        );
        s.push('\n');
        s
    }
}

/// What the SITL saw, for `demo` and tests.
#[derive(Debug, Clone, Default)]
pub struct SitlReport {
    /// Positions (world frame) every 0.5 s of simulated time while airborne.
    pub trajectory: Vec<Point3<f32>>,
    /// Distance flown, m.
    pub path_length_m: f32,
    /// Whether the vehicle came within the goal radius.
    pub reached_goal: bool,
    /// What it hit, if anything.
    pub collision: Option<String>,
    /// Simulated seconds run.
    pub sim_time_s: f64,
    /// Messages received and decoded.
    pub received: u64,
    /// Setpoints received.
    pub setpoints: u64,
    /// Frames refused by signing (with the key in force at the end).
    pub signing_refused: crate::link::signing::RefusedCounts,
    /// OBSTACLE_DISTANCE received from a companion, with the truth.
    pub obstacles: obstacle_log::ObstacleLog,
}

/// Errors of a SITL run.
#[derive(Debug, thiserror::Error)]
pub enum SitlError {
    /// Drawing the mission failed.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// A socket could not be opened.
    #[error(transparent)]
    Link(#[from] LinkError),
}

/// A bound SITL, ready to run.
pub struct Sitl {
    cfg: SitlConfig,
    mission: Mission,
    transport: transport::Transport,
    incoming: mpsc::Receiver<transport::Incoming>,
    state_tx: watch::Sender<SitlState>,
}

/// A snapshot of the vehicle, published every tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SitlState {
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Position, world frame.
    pub position: Point3<f32>,
    /// Whether the motors are armed.
    pub armed: bool,
    /// The flight mode.
    pub mode: Mode,
    /// Whether it has hit something.
    pub crashed: bool,
}

impl Sitl {
    /// Draws the mission and binds the endpoints.
    pub async fn bind(cfg: SitlConfig) -> Result<Sitl, SitlError> {
        let mission = Mission::draw(&cfg)?;
        let (tx, incoming) = mpsc::channel(4096);
        let rng = crate::seed::sitl_link_faults(cfg.seed);
        let signing = crate::link::signing::SigningSlot::new(cfg.signing.as_ref());
        let faults = cfg.link_faults.clone();
        let transport =
            transport::Transport::bind(&cfg.endpoints, faults, rng, tx, signing).await?;
        let (state_tx, _) = watch::channel(SitlState {
            sim_time_s: 0.0,
            position: mission.origin,
            armed: false,
            mode: Mode::Hold,
            crashed: false,
        });
        Ok(Sitl {
            cfg,
            mission,
            transport,
            incoming,
            state_tx,
        })
    }

    /// The local address of each endpoint (a `udpin:...:0` gets a port here).
    pub fn local_addrs(&self) -> Vec<SocketAddr> {
        self.transport.local_addrs().to_vec()
    }

    /// The episode drawn from the seed.
    pub fn mission(&self) -> &Mission {
        &self.mission
    }

    /// A live view of the vehicle.
    pub fn watch(&self) -> watch::Receiver<SitlState> {
        self.state_tx.subscribe()
    }

    /// Runs until `shutdown` completes.
    pub async fn run(self, shutdown: impl Future<Output = ()>) -> SitlReport {
        let Sitl {
            cfg,
            mission,
            transport,
            mut incoming,
            state_tx,
        } = self;
        let mut sim = Runner::new(cfg, mission, transport);
        let wall_tick = Duration::from_secs_f32(sim.cfg.physics_dt_s / sim.cfg.speed);
        let mut schedule = Schedule::new(tokio::time::Instant::now(), wall_tick);
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                _ = &mut shutdown => break,
                _ = tokio::time::sleep_until(schedule.next()) => {
                    sim.tick();
                    state_tx.send_replace(sim.snapshot());
                    schedule.ticked(tokio::time::Instant::now());
                }
                Some(inc) = incoming.recv() => sim.handle(inc),
            }
        }
        if let Some(s) = sim.transport.signing().current() {
            sim.report.signing_refused = s.refused();
        }
        sim.report
    }
}

/// Ticks a late schedule may catch up on, back to back (200 ms of vehicle
/// time at the 20 ms tick); a longer stall is not made up (vehicle time then
/// runs slower than `speed`). Far under PX4's 1 s offboard-loss timeout: a
/// SITL that makes up a long stall of the machine in one burst, while the
/// bridge beside it is stalled too, would see a silent setpoint stream and
/// leave OFFBOARD (it did with 50 ticks, on a machine stalled for 1.3 s).
pub const MAX_CATCH_UP_TICKS: u32 = 10;

/// When the ticks are due in wall time: tick `n` at `start + n · period`,
/// so that vehicle time keeps `speed` times wall time on average. A tick that
/// runs late does not push the later ones back (the timer's wake-up is late
/// by up to a millisecond each time, which at 2 ms per tick cost a few
/// percent of vehicle time and made `fly`'s time limit, counted in wall time
/// times the time scale, shorter in vehicle time than the harness's); the
/// ticks missed are run back to back, each one still `physics_dt_s` of
/// vehicle time, so the simulation never jumps. Behind by more than
/// [`MAX_CATCH_UP_TICKS`], it starts the schedule again from now.
#[derive(Debug, Clone, Copy)]
pub struct Schedule {
    start: tokio::time::Instant,
    period: Duration,
    done: u32,
}

impl Schedule {
    /// Ticks every `period` from `start`, the first one a period after it.
    pub fn new(start: tokio::time::Instant, period: Duration) -> Self {
        Schedule {
            start,
            period,
            done: 0,
        }
    }

    /// When the next tick is due.
    pub fn next(&self) -> tokio::time::Instant {
        self.start + self.period * (self.done + 1)
    }

    /// A tick ran; `now` is when it finished.
    pub fn ticked(&mut self, now: tokio::time::Instant) {
        self.done += 1;
        let behind = now.saturating_duration_since(self.next());
        if behind > self.period * MAX_CATCH_UP_TICKS || self.done >= u32::MAX / 2 {
            self.start = now;
            self.done = 0;
        }
    }
}

/// The realism the SITL applies beside the autopilot's response: the same
/// knobs and the same per-part generators (from the episode seed) as `eval`.
struct SensedRealism {
    ranges: crate::realism::sensor::RangeNoise,
    nav: Option<crate::realism::nav::NavNoise>,
    action_loss: f32,
    loss_rng: rand_chacha::ChaCha8Rng,
    last_scan_s: f64,
    last_nav_s: f64,
    /// When range messages were sent (sim s), the latest last, the last
    /// second or so: what a setpoint arriving now was decided on.
    ranges_sent: std::collections::VecDeque<f64>,
    /// When the first velocity setpoint came (sim s).
    first_setpoint_s: Option<f64>,
}

impl SensedRealism {
    /// From `cfg.env`'s realism (with `--range-noise` as an override); puts
    /// the wind and the latency into the autopilot `ap`.
    fn new(cfg: &SitlConfig, seed: u64, ap: &mut Autopilot) -> Self {
        use crate::realism::{nav::NavNoise, sensor::RangeNoise, wind::Wind};
        use crate::seed::{realism as part, Realism as Part};
        let mut knobs = cfg.env.realism();
        if cfg.sensor_faults.range_noise_m > 0.0 {
            knobs.range_sigma_m = cfg.sensor_faults.range_noise_m;
        }
        let wind = Wind::new(&knobs, part(seed, Part::Wind));
        ap.wind = (!wind.is_calm()).then_some(wind);
        ap.latency_s = f64::from(knobs.latency_ms) / 1000.0;
        let noisy_nav = knobs.position_sigma_m > 0.0
            || knobs.position_drift_m_per_sqrt_s > 0.0
            || knobs.heading_sigma_rad > 0.0
            || knobs.heading_drift_rad_per_sqrt_s > 0.0;
        SensedRealism {
            ranges: RangeNoise::new(&knobs, part(seed, Part::Ranges), part(seed, Part::Beams)),
            nav: noisy_nav.then(|| NavNoise::new(&knobs, part(seed, Part::Nav))),
            action_loss: knobs.action_loss,
            loss_rng: part(seed, Part::ActionLoss),
            last_scan_s: 0.0,
            last_nav_s: 0.0,
            ranges_sent: Default::default(),
            first_setpoint_s: None,
        }
    }

    /// Range messages went out at `now`.
    fn sent_ranges(&mut self, now: f64) {
        if self.ranges_sent.back() != Some(&now) {
            self.ranges_sent.push_back(now);
        }
        while self.ranges_sent.len() > 64 {
            self.ranges_sent.pop_front();
        }
    }

    /// The sensor data a setpoint arriving at `now` was decided on: the
    /// latest ranges sent that could have reached the companion and its
    /// setpoint come back, `round_trip` s of link latency (the link
    /// faults'), before `now`.
    fn observed(&self, now: f64, round_trip: f64) -> Option<f64> {
        let by = now - round_trip + 1e-9;
        self.ranges_sent.iter().rev().find(|&&t| t <= by).copied()
    }

    /// Whether the realism's link loses this setpoint.
    fn loses_action(&mut self) -> bool {
        self.action_loss > 0.0 && self.loss_rng.random::<f32>() < self.action_loss
    }
}

struct Runner {
    cfg: SitlConfig,
    mission: Mission,
    transport: transport::Transport,
    ap: Autopilot,
    emitter: Emitter,
    streams: Streams,
    now: f64,
    seq: u8,
    scratch: Scratch,
    rng: rand_chacha::ChaCha8Rng,
    realism: SensedRealism,
    report: SitlReport,
    last_track: f64,
    events: Vec<Event>,
    params: params::Params,
    missions: mission::MissionStore,
    replies: Vec<Msg>,
}

impl Runner {
    fn new(cfg: SitlConfig, mission: Mission, transport: transport::Transport) -> Self {
        let ap = Autopilot::new(
            cfg.flavour,
            mission.origin,
            mission.spec.heading,
            cfg.env.vehicle.clone(),
            cfg.response,
            mission.takeoff_alt_m,
        );
        let emitter = Emitter::new(cfg.flavour, mission.origin, cfg.home_global);
        let streams = Streams::for_flavour(cfg.flavour);
        let params = params::Params::new(cfg.flavour, &cfg.params, cfg.params_file.clone());
        let rng = crate::seed::sitl_sensor_faults(cfg.seed);
        let mut ap = ap;
        let realism = SensedRealism::new(&cfg, mission.spec.seed, &mut ap);
        Runner {
            cfg,
            mission,
            transport,
            ap,
            emitter,
            streams,
            now: 0.0,
            seq: 0,
            scratch: Scratch::default(),
            rng,
            realism,
            report: SitlReport::default(),
            last_track: -1.0,
            events: Vec::new(),
            missions: mission::MissionStore::default(),
            replies: Vec::new(),
            params,
        }
        .with_params_applied()
    }

    /// Hands the parameters the vehicle model reads to it.
    fn with_params_applied(mut self) -> Self {
        self.apply_params();
        self
    }

    fn apply_params(&mut self) {
        if let Some(alt) = self.params.get("MIS_TAKEOFF_ALT") {
            self.ap.min_takeoff_alt = alt as f32;
        }
        if let Some(t) = self.params.get("COM_OF_LOSS_T") {
            self.ap.offboard_loss_s = t;
        }
    }

    fn snapshot(&self) -> SitlState {
        SitlState {
            sim_time_s: self.now,
            position: self.ap.position,
            armed: self.ap.armed,
            mode: self.ap.mode,
            crashed: self.ap.crashed.is_some(),
        }
    }

    fn send(&mut self, msg: &Msg) {
        let header = mavlink::MavHeader {
            system_id: u32::from(SYSTEM_ID),
            component_id: COMPONENT_ID,
            sequence: self.seq,
        };
        let signing = self.transport.signing().current();
        let frame = crate::link::signing::encode(signing.as_deref(), header, msg);
        self.seq = self.seq.wrapping_add(1);
        self.transport.broadcast(&frame, self.now);
    }

    fn text(&mut self, critical: bool, text: &str) {
        if critical {
            tracing::warn!("{text}");
        } else {
            tracing::info!("{text}");
        }
        let sev = if critical {
            MavSeverity::MAV_SEVERITY_CRITICAL
        } else {
            MavSeverity::MAV_SEVERITY_INFO
        };
        self.send(&crate::link::statustext(sev, text));
    }

    /// Says a crash the way the flavour's autopilot does, so that a
    /// companion can tell it from a pilot's takeover: PX4's failure
    /// detector says "Critical failure detected: terminate flight"
    /// (EMERGENCY, `src/modules/commander/Commander.cpp`) and its heartbeat
    /// says FLIGHT_TERMINATION from then on; ArduPilot's crash check says
    /// "Crash: Disarming" (EMERGENCY, `ArduCopter/crash_check.cpp`) and
    /// disarms.
    fn announce_crash(&mut self) {
        let text = match self.cfg.flavour {
            Flavour::Px4 => "Critical failure detected: terminate flight",
            Flavour::ArduPilot => "Crash: Disarming",
        };
        tracing::warn!("{text}");
        self.send(&crate::link::statustext(
            MavSeverity::MAV_SEVERITY_EMERGENCY,
            text,
        ));
        if self.cfg.flavour == Flavour::ArduPilot {
            self.ap.arm(false, true);
        }
    }

    fn tick(&mut self) {
        let h = self.cfg.physics_dt_s;
        self.now += f64::from(h);
        let from = self.ap.position;
        let was_crashed = self.ap.crashed.is_some();
        self.ap
            .step(&self.mission.world, self.now, h, &mut self.events);
        let to = self.ap.position;
        self.report.path_length_m += (to - from).norm();
        self.report.sim_time_s = self.now;
        if !self.report.reached_goal {
            let goal = self.mission.spec.goal;
            if crate::env::first_within(&from, &(to - from), &goal, self.cfg.env.goal_radius_m)
                .is_some()
            {
                self.report.reached_goal = true;
                self.events.push(Event::Text(
                    false,
                    "Vehicle reached the mission goal".into(),
                ));
            }
        }
        if !was_crashed {
            if let Some(c) = self.ap.crashed {
                self.report.collision = Some(format!("{c:?}"));
                self.announce_crash();
            }
        }
        if self.now - self.last_track >= 0.5 && self.ap.armed {
            self.report.trajectory.push(to);
            self.last_track = self.now;
        }
        let events = std::mem::take(&mut self.events);
        for Event::Text(critical, text) in &events {
            self.text(*critical, text);
        }
        let due = self.streams.due(self.now);
        for id in due {
            self.emit(id);
        }
        self.missions.tick(self.now, &mut self.replies);
        self.send_replies();
        // Frames due by now leave; link latency is vehicle time.
        self.transport.advance(self.now);
    }

    fn send_replies(&mut self) {
        let replies = std::mem::take(&mut self.replies);
        for m in &replies {
            self.send(m);
        }
        self.replies = replies;
        self.replies.clear();
    }

    /// Routes a message for someone else to the other endpoints, as
    /// ArduPilot and PX4 forward between their links: messages without a
    /// target, and those targeted at another system or at another
    /// component of ours (the companion, 191). Broadcasts to our system's
    /// component 0 are answered here, not forwarded.
    fn forward(&mut self, inc: &transport::Incoming) {
        if self.transport.len() < 2 || SysComp::sender(&inc.header) == VEHICLE {
            return;
        }
        use mavlink::Message;
        let target = (inc.msg.target_system_id(), inc.msg.target_component_id());
        let route = match target {
            (None, _) => true,
            (Some(0), _) => false,
            (Some(s), _) if s != SYSTEM_ID => true,
            (Some(_), c) => !matches!(c, None | Some(0) | Some(COMPONENT_ID)),
        };
        if route {
            let from = SysComp::sender(&inc.header);
            // Re-encoded (and signed with the SITL's key, if it has one):
            // the transport keeps decoded messages, not raw frames.
            let header = mavlink::MavHeader {
                system_id: u32::from(from.system),
                component_id: from.component,
                sequence: inc.header.sequence,
            };
            let signing = self.transport.signing().current();
            let frame = crate::link::signing::encode(signing.as_deref(), header, &inc.msg);
            for i in (0..self.transport.len()).filter(|&i| i != inc.endpoint) {
                self.transport.send(i, &frame, self.now);
            }
        }
    }

    /// Sends the message with id `id` now.
    fn emit(&mut self, id: u32) {
        use telemetry::ids;
        let now = self.now;
        match id {
            ids::DISTANCE_SENSOR => {
                let ranges = self.scan();
                self.realism.sent_ranges(now);
                let ms = (now * 1000.0) as u32;
                for (i, &r) in ranges.iter().enumerate() {
                    let dropout = self.cfg.sensor_faults.beam_dropout;
                    if dropout > 0.0 && self.rng.random::<f32>() < dropout {
                        continue;
                    }
                    let msg =
                        crate::link::ranges::distance_sensor(ms, i, r, self.cfg.env.sensor.range_m);
                    self.send(&msg);
                }
            }
            ids::OBSTACLE_DISTANCE => {
                let ranges = self.scan();
                self.realism.sent_ranges(now);
                let msg = crate::link::ranges::obstacle_distance(
                    (now * 1e6) as u64,
                    &ranges,
                    self.cfg.env.sensor.range_m,
                );
                self.send(&msg);
            }
            ids::ESTIMATOR_STATUS | ids::EKF_STATUS_REPORT => {
                let msg = self.estimator_status(id);
                self.send(&msg);
            }
            other => {
                // The autopilot reports its estimate, not the truth (realism).
                let truth = (self.ap.position, self.ap.heading);
                if let Some(nav) = self.realism.nav.as_mut() {
                    let dt = (now - std::mem::replace(&mut self.realism.last_nav_s, now)) as f32;
                    (self.ap.position, self.ap.heading) = nav.estimate(&truth.0, truth.1, dt);
                }
                let msg = self.emitter.message(other, &self.ap, now);
                (self.ap.position, self.ap.heading) = truth;
                if let Some(msg) = msg {
                    self.send(&msg);
                }
            }
        }
    }

    /// The estimator's report (`id`: ESTIMATOR_STATUS or
    /// EKF_STATUS_REPORT): the accuracy of the realism's position
    /// estimate, the position disowned during `--estimator-outage`.
    fn estimator_status(&self, id: u32) -> Msg {
        let (horiz, vert) = self
            .realism
            .nav
            .as_ref()
            .map_or((0.0, 0.0), |n| n.accuracy_m());
        let outage = self.cfg.sensor_faults.estimator_outage;
        let disowned = match (outage, self.realism.first_setpoint_s) {
            (Some(o), Some(t0)) => o.covers(self.now - t0),
            _ => false,
        };
        let usec = (self.now * 1e6) as u64;
        telemetry::estimator_status(id, usec, horiz, vert, !disowned)
    }

    fn scan(&mut self) -> [f32; NUM_BEAMS] {
        let scan = self.cfg.env.sensor.scan(
            &self.mission.world,
            &self.ap.position,
            self.ap.heading,
            &mut self.scratch,
        );
        let mut r = *scan.ranges_m();
        let dt = (self.now - std::mem::replace(&mut self.realism.last_scan_s, self.now)) as f32;
        self.realism
            .ranges
            .corrupt(&mut r, self.cfg.env.sensor.range_m, dt);
        r
    }

    fn handle(&mut self, inc: transport::Incoming) {
        self.report.received += 1;
        let from = SysComp::sender(&inc.header);
        self.forward(&inc);
        if mission::MissionStore::handles(&inc.msg) {
            use mavlink::Message;
            let ours = inc.msg.target_system_id().is_none_or(|s| s == SYSTEM_ID)
                && inc
                    .msg
                    .target_component_id()
                    .is_none_or(|c| c == COMPONENT_ID || c == 0);
            if ours {
                self.missions
                    .handle(from, &inc.msg, self.now, &mut self.replies);
                self.send_replies();
            }
            return;
        }
        match inc.msg {
            Msg::COMMAND_LONG(c) if VEHICLE.is_targeted_by(c.target_system, c.target_component) => {
                self.command(CommandArgs::from_long(&c), from);
            }
            Msg::COMMAND_INT(c) if VEHICLE.is_targeted_by(c.target_system, c.target_component) => {
                self.command(CommandArgs::from_int(&c), from);
            }
            Msg::SETUP_SIGNING(s)
                if VEHICLE.is_targeted_by(s.target_system, s.target_component) =>
            {
                self.setup_signing(&s);
            }
            Msg::SET_POSITION_TARGET_LOCAL_NED(sp)
                if VEHICLE.is_targeted_by(sp.target_system, sp.target_component) =>
            {
                if let Some(t) = telemetry::velocity_target(&sp, self.ap.heading) {
                    self.report.setpoints += 1;
                    self.realism.first_setpoint_s.get_or_insert(self.now);
                    if !self.realism.loses_action() {
                        let round_trip = 2.0 * self.cfg.link_faults.latency.as_secs_f64();
                        let seen = self.realism.observed(self.now, round_trip);
                        self.ap.on_setpoint_observed(t, self.now, seen);
                    }
                }
            }
            ref m if params::Params::is_request_for(m, VEHICLE) => {
                for reply in self.params.handle(m) {
                    self.send(&reply);
                }
                self.apply_params();
            }
            Msg::OBSTACLE_DISTANCE(d) => {
                let truth = self.cfg.env.sensor.scan(
                    &self.mission.world,
                    &self.ap.position,
                    self.ap.heading,
                    &mut self.scratch,
                );
                let max = self.cfg.env.sensor.range_m;
                self.report
                    .obstacles
                    .record(self.now, &d, truth.ranges_m(), max);
            }
            _ => {}
        }
    }

    // REQUEST_AUTOPILOT_CAPABILITIES is deprecated but still sent by MAVSDK.
    #[allow(deprecated)]
    fn command(&mut self, args: CommandArgs, from: SysComp) {
        let (cmd, p) = (args.command, args.params_f32());
        let result = match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                let r = self.ap.arm(p[0] > 0.5, (p[1] - 21196.0).abs() < 0.5);
                if r == MavResult::MAV_RESULT_ACCEPTED {
                    self.text(false, if p[0] > 0.5 { "Armed" } else { "Disarmed" });
                }
                r
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                let r = self.ap.takeoff(p[6], self.cfg.home_global[2] as f32);
                if let Some(Event::Text(critical, text)) = self.ap.takeoff_note.take() {
                    self.text(critical, &text);
                }
                r
            }
            MavCmd::MAV_CMD_NAV_LAND => self.ap.land(),
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => self.ap.set_mode(Mode::Rtl, self.now),
            MavCmd::MAV_CMD_DO_SET_MODE => {
                if (p[0] as u32) & 1 == 0 {
                    MavResult::MAV_RESULT_DENIED
                } else {
                    let mode = self
                        .cfg
                        .flavour
                        .decode(self.cfg.flavour.custom_mode_from_params(p[1], p[2]));
                    let r = self.ap.set_mode(mode, self.now);
                    if r == MavResult::MAV_RESULT_ACCEPTED {
                        let name = self.cfg.flavour.mode_name(mode);
                        self.text(false, &format!("Mode {name}"));
                    }
                    r
                }
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                if self.streams.set_interval(p[0] as u32, p[1], self.now) {
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                let id = p[0] as u32;
                if telemetry::ids::serves(id, self.cfg.flavour) {
                    self.ack(cmd, MavResult::MAV_RESULT_ACCEPTED, from);
                    self.emit(id);
                    return;
                }
                MavResult::MAV_RESULT_DENIED
            }
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT => {
                if self.missions.set_current(p[0] as u16) {
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                self.ack(cmd, MavResult::MAV_RESULT_ACCEPTED, from);
                self.emit(telemetry::ids::AUTOPILOT_VERSION);
                return;
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        self.ack(cmd, result, from);
    }

    /// SETUP_SIGNING: sign and verify with the key from now on (the
    /// all-zero key turns signing off, as on ArduPilot). When a key is in
    /// force, only a frame signed with it got this far.
    fn setup_signing(&mut self, s: &crate::link::dialect::SETUP_SIGNING_DATA) {
        use crate::link::signing::{LinkSigning, SigningKey, SigningSetup};
        let key = SigningKey::from_bytes(s.secret_key);
        if key.is_zero() {
            self.transport.signing().set(None);
            self.text(false, "Signing off");
            return;
        }
        let mut setup = SigningSetup::new(key);
        if let Some(allow) = &self.cfg.signing {
            setup.allow_unsigned = allow.allow_unsigned.clone();
        }
        self.transport.signing().set(Some(LinkSigning::new(&setup)));
        self.text(false, "Signing on");
    }

    fn ack(&mut self, command: MavCmd, result: MavResult, to: SysComp) {
        self.send(&ack(to, command, result));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::EnvKind;

    /// A setpoint was decided on the latest ranges sent that a round trip
    /// of the link could have brought to the companion and back.
    #[test]
    fn the_observation_of_a_setpoint_is_the_latest_ranges_before_the_round_trip() {
        let cfg = SitlConfig::new(crate::world::EnvKind::I.scenario(), 1);
        let mut ap = Autopilot::new(
            cfg.flavour,
            Point3::origin(),
            0.0,
            cfg.env.vehicle.clone(),
            Response::Ideal,
            5.0,
        );
        let mut r = SensedRealism::new(&cfg, 1, &mut ap);
        assert_eq!(r.observed(1.0, 0.0), None, "no ranges sent yet");
        for k in 0..100 {
            // Two range messages in the same tick count once.
            r.sent_ranges(f64::from(k) * 0.1);
            r.sent_ranges(f64::from(k) * 0.1);
        }
        assert_eq!(r.ranges_sent.len(), 64, "only the last few seconds kept");
        let near = |a: Option<f64>, b: f64| a.is_some_and(|a| (a - b).abs() < 1e-9);
        assert!(near(r.observed(9.95, 0.0), 9.9));
        assert!(near(r.observed(9.9, 0.0), 9.9), "sent in the same tick");
        assert!(near(r.observed(9.95, 0.2), 9.7), "100 ms each way");
        assert_eq!(r.observed(9.95, 20.0), None, "older than what is kept");
    }

    /// Late ticks do not push the schedule back: the ticks stay on the
    /// grid `start + n · period` (each one late by a fraction of a period
    /// still leaves tick 100 due at 101 periods), the missed ones are due at
    /// once, and a stall longer than the catch-up restarts the grid.
    #[test]
    fn the_schedule_keeps_its_rate_and_bounds_the_catch_up() {
        let start = tokio::time::Instant::now();
        let p = Duration::from_millis(2);
        let mut s = Schedule::new(start, p);
        for _ in 0..100 {
            // Woken 0.9 ms late, every time.
            let woke = s.next() + Duration::from_micros(900);
            s.ticked(woke);
        }
        assert_eq!(s.next(), start + p * 101);
        // A stall of 5 periods: the next ticks are due already, back to back.
        let late = s.next() + p * 5;
        s.ticked(late);
        assert!(s.next() < late);
        assert_eq!(s.next(), start + p * 102);
        // A stall over the catch-up bound: the grid starts again from then.
        let stalled = s.next() + p * (MAX_CATCH_UP_TICKS + 5);
        s.ticked(stalled);
        assert_eq!(s.next(), stalled + p);
    }

    #[test]
    fn fly_args_carry_the_worlds_band_as_the_fence() {
        let banded = Mission::draw(&SitlConfig::new(EnvKind::IV.scenario(), 1)).unwrap();
        let top = banded.world.fence().expect("ENV-IV has an operating band");
        let args = banded.fly_args();
        assert!(
            args.ends_with(&format!(" --fence-max-alt {top:.1}")),
            "{args}"
        );
        let open = Mission::draw(&SitlConfig::new(EnvKind::I.scenario(), 1)).unwrap();
        assert!(!open.fly_args().contains("--fence-max-alt"));
        assert!(
            !open.fly_args().contains("--max-time"),
            "fly's default limit"
        );
    }

    /// In a world scaled up the harness allows longer episodes, and the
    /// printed `fly` arguments carry that limit.
    #[test]
    fn fly_args_carry_the_longer_time_limit_of_a_scaled_world() {
        let mut cfg = SitlConfig::new(EnvKind::I.scenario(), 1);
        cfg.knobs.scale = 4.0;
        let m = Mission::draw(&cfg).unwrap();
        assert_eq!(m.max_time_s, Some(600.0));
        assert!(
            m.fly_args().ends_with(" --max-time 600"),
            "{}",
            m.fly_args()
        );
    }

    #[test]
    fn fly_args_give_the_goal_and_take_off_to_the_centimetre() {
        for seed in 0..8 {
            let m = Mission::draw(&SitlConfig::new(EnvKind::II.scenario(), seed)).unwrap();
            let args = m.fly_args();
            let mut words = args.split_whitespace();
            let value = |words: &mut std::str::SplitWhitespace, flag: &str| {
                assert_eq!(words.next(), Some(flag), "{args}");
                words.next().unwrap().to_string()
            };
            let goal: Vec<f32> = value(&mut words, "--goal")
                .split(',')
                .map(|v| v.parse().unwrap())
                .collect();
            let takeoff: f32 = value(&mut words, "--takeoff-alt").parse().unwrap();
            let want = [m.goal_local.x, m.goal_local.y, m.goal_local.z];
            for (got, want) in goal.iter().zip(want) {
                assert!((got - want).abs() <= 0.0051, "{args}: {want}");
            }
            assert!((takeoff - m.takeoff_alt_m).abs() <= 0.0051, "{args}");
        }
    }
}
