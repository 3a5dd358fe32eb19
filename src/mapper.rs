//! A mapping baseline: the planner that a robot with a memory of its own
//! sensing would run. It sees what the policies see (the 35 ranges and the
//! goal vector) and its own position estimate and heading (what a
//! vehicle's EKF reports: the env's realism draws it, `fly` reads it from
//! telemetry, through [`Controller::see_estimate`]), never the world's map;
//! it may be given the buildings' footprints beforehand, as a city map
//! gives them ([`Controller::see_prior`], docs/prior-map.md).
//! Every range reading goes into a 2-D occupancy grid of the altitudes it
//! flies, over the mission's area; A* on that grid, with cells it has not
//! seen taken as free, gives a path to the goal; the reactive rule flies
//! towards a point a few metres along that path. A dead end it has seen is
//! a wall on its map, so it plans out of traps that hold the reactive rule
//! and Bug. It needs nothing a vehicle lacks, so it flies over MAVLink as
//! it flies in `eval`.
//!
//! Why it exists: it bounds what memory of local sensing can buy on a
//! world (the oracle bounds what the whole map buys), and it is a
//! demonstrator whose knowledge is a function of the observation history,
//! which a recurrent policy can in principle carry (docs/oracle.md,
//! "The mapping baseline").

use std::sync::Arc;

use nalgebra::{Point3, Vector3};
use pathfinding::directed::astar::astar;

use crate::controller::Controller;
use crate::env::EnvConfig;
use crate::observation::{Normalisation, Observation};
use crate::prior::align::Aligner;
use crate::prior::PriorMap;
use crate::ranges::{self, StemRate};
use crate::reactive::{self, Reactive};
use crate::realism::Realism;
use crate::sensing::{beam_index, SensorConfig, AZIMUTHS_DEG, ELEVATIONS_DEG, LEVEL_ELEVATION};
use crate::vehicle::response::{Command, Motion, Response};
use crate::vehicle::{wrap_angle, Action, VehicleState};
use crate::window::{DynamicWindow, Obstacle};

/// Side of a map cell, m.
const CELL_M: f32 = 1.0;
/// The map covers the box round the start and the goal this much wider on
/// every side, m: room for detours round the largest dead ends the worlds
/// have (150 m: docs/worlds.md).
const MAP_MARGIN_M: f32 = 200.0;
/// The goal the observation points at has moved (a new waypoint) when it
/// is this far from the one the map was planned to, m.
const GOAL_MOVED_M: f32 = 1.0;
/// Cells within this of a seen obstacle are not planned through, m (the
/// vehicle's 0.5 m radius plus a margin the reactive rule keeps anyway).
const INFLATE_M: f32 = 1.5;
/// A reading counts for the map when it hit within this of the vehicle's
/// altitude, m (the ground and canopies far above or below do not block).
const LAYER_M: f32 = 3.0;
/// The altitude the loop mapper flies among stems, m: under the crowns,
/// where a thicket or a forest bay is a row of trunks with gaps rather
/// than a wall of merged canopies (the stands' crowns start at 6 m, a lone
/// tree's at 3.25 m at the lowest), above the reactive rule's 2.5 m ground
/// margin. The best of 3, 3.5 and 4 m on the tuning seeds (docs/results.md,
/// "Under the canopy").
pub const UNDER_CANOPY_M: f32 = 3.5;
/// Under the canopy (and down there) a reading counts for the map within
/// this of the vehicle's altitude, m: the trunks, not the crowns above.
const UNDER_CANOPY_LAYER_M: f32 = 2.0;
/// Under the canopy, the mapper climbs to the goal's altitude once the
/// goal is this near (horizontally), m.
const CLIMB_TO_GOAL_M: f32 = 20.0;
/// A beam clears the cells it crosses within this of the vehicle's
/// altitude, m: the level beams all along, the ±30° ones for their first
/// 2 m (a beam that passed a cell's column at that height saw it free,
/// as a hit within [`LAYER_M`] sees it occupied). The best of 0 (level
/// beams only, before), 1, 1.5, 2 and 3 m on the tuning seeds
/// (docs/results.md, "The slanted beams clear the cells they cross").
const CLEAR_LAYER_M: f32 = 1.5;
/// A hit within this of the vehicle's altitude is an obstacle for the
/// dynamic window, m (the window tests the motion in the plane).
const WINDOW_LAYER_M: f32 = 1.5;
/// The map's occupied cells within this of the vehicle are obstacles for
/// the dynamic window, m: more than a stop from 3 m/s and a step.
const WINDOW_RADIUS_M: f32 = 12.0;
/// How far round its centre an occupied cell stands for the dynamic
/// window, m: a hit may lie anywhere in its 1 m cell, but the mapper's
/// plans pass seen gaps closer than half a cell plus the window's
/// clearance, and under the ideal response the window then held the
/// vehicle at their mouths. The best of 0.15, 0.3 and 0.5 m on the
/// tuning seeds (docs/results.md, "A dynamic window on the mapper's
/// actions").
const WINDOW_CELL_SPREAD_M: f32 = 0.3;
/// Neighbouring level hits this close in range are one surface for the
/// dynamic window, m ([`Mapper::join_level_hits`]).
const SAME_SURFACE_M: f32 = 1.0;
/// The spacing of the points joined between them, m.
const JOIN_STEP_M: f32 = 0.5;
/// Readings this close to the ground are the ground, m.
const GROUND_M: f32 = 0.5;
/// Evidence a hit adds to its cell, and the most a cell holds.
const HIT: i8 = 3;
const MAX_SCORE: i8 = 12;
/// Evidence a beam passing through a cell takes away, and the least.
const MISS: i8 = 1;
const MIN_SCORE: i8 = -4;
/// How far along the path the reactive rule is aimed, cells.
const LOOKAHEAD: usize = 5;
/// Replan at least every this many steps.
const REPLAN_STEPS: u32 = 4;
/// The reactive rule's choice counts as turning away from the path when
/// it is this far from the path's bearing, rad.
const TURN_AWAY_RAD: f32 = 0.7;
/// What a move into a cell not yet seen costs near the vehicle, percent
/// of its length. A seen-free cell is one a beam has passed through; an
/// unseen one may hide a stem between the beams, and a way through it may
/// end in a pocket not yet looked into, so the plan takes a seen corridor
/// over an unseen one up to half as long again. The best of 100-200 % on
/// the tuning seeds (docs/results.md, "The mapper prefers what it has
/// seen").
pub const UNSEEN_COST_PERCENT: u32 = 150;
/// How far from the vehicle an unseen cell costs [`UNSEEN_COST_PERCENT`],
/// m (twice the sensing range): nearby is where an unseen stem or pocket
/// costs a crash or a detour; beyond it every cell costs its length, as
/// before, which keeps the search close to the octile heuristic (over the
/// whole map a plan expanded most of the ellipse round the start and the
/// goal, 15 times the time, for the same success). The best of 10-40 m on
/// the tuning seeds.
pub const UNSEEN_COST_RADIUS_M: f32 = 20.0;
/// What a move into a cell within [`INFLATE_M`] of a seen obstacle costs
/// on the inflated map, percent of its length, where beams have passed
/// through the cell more often than they hit it: a gap narrower than the
/// inflation that the sensor has seen open (a courtyard's 2 m gate, a
/// way between two trees of a bay). Without it such a gap was planned
/// through only once every other way was closed, on the bare map, whose
/// unseen cells beside the stems the vehicle then flew into. The best of
/// 150-250 % on the tuning seeds (docs/results.md, "Gaps the sensor has
/// seen open").
pub const GAP_COST_PERCENT: u32 = 200;
/// Fly straight into a gap the reactive rule refuses when its plane reads
/// at least this, m.
const GAP_CLEAR_M: f32 = 3.0;

/// A cell's coordinates on the map.
type Cell = (i32, i32);

/// What the mapper has seen: evidence per cell, and how many occupied
/// cells lie within [`INFLATE_M`] of each cell.
#[derive(Debug, Clone, Default)]
struct SensedMap {
    origin: [f32; 2],
    dims: [i32; 2],
    score: Vec<i8>,
    near: Vec<u16>,
    /// The inflation disk's offsets.
    disk: Vec<Cell>,
}

impl SensedMap {
    /// An empty map over `[lo, hi]`.
    fn new(lo: [f32; 2], hi: [f32; 2]) -> Self {
        let n = |a: f32, b: f32| ((b - a) / CELL_M).ceil() as i32 + 1;
        let dims = [n(lo[0], hi[0]).max(1), n(lo[1], hi[1]).max(1)];
        let cells = (dims[0] * dims[1]) as usize;
        let r = (INFLATE_M / CELL_M).ceil() as i32;
        let disk = (-r..=r)
            .flat_map(|i| (-r..=r).map(move |j| (i, j)))
            .filter(|&(i, j)| ((i * i + j * j) as f32).sqrt() * CELL_M <= INFLATE_M)
            .collect();
        SensedMap {
            origin: lo,
            dims,
            score: vec![0; cells],
            near: vec![0; cells],
            disk,
        }
    }

    fn cell(&self, x: f32, y: f32) -> Cell {
        (
            ((x - self.origin[0]) / CELL_M).round() as i32,
            ((y - self.origin[1]) / CELL_M).round() as i32,
        )
    }

    fn centre(&self, c: Cell) -> [f32; 2] {
        [
            self.origin[0] + c.0 as f32 * CELL_M,
            self.origin[1] + c.1 as f32 * CELL_M,
        ]
    }

    /// Whether `p` is on the map.
    fn covers(&self, p: &Point3<f32>) -> bool {
        self.index(self.cell(p.x, p.y)).is_some()
    }

    fn index(&self, c: Cell) -> Option<usize> {
        let inside = c.0 >= 0 && c.1 >= 0 && c.0 < self.dims[0] && c.1 < self.dims[1];
        inside.then(|| (c.0 * self.dims[1] + c.1) as usize)
    }

    /// Adds `delta` of evidence to `c`, keeping the inflation counts;
    /// whether that turned the cell occupied or free.
    fn add(&mut self, c: Cell, delta: i8) -> bool {
        let Some(k) = self.index(c) else {
            return false;
        };
        let was = self.score[k] > 0;
        self.score[k] = (self.score[k] + delta).clamp(MIN_SCORE, MAX_SCORE);
        let is = self.score[k] > 0;
        if was == is {
            return false;
        }
        for i in 0..self.disk.len() {
            let (di, dj) = self.disk[i];
            if let Some(n) = self.index((c.0 + di, c.1 + dj)) {
                self.near[n] = if is {
                    self.near[n] + 1
                } else {
                    self.near[n] - 1
                };
            }
        }
        true
    }

    /// Drops all evidence.
    fn forget(&mut self) {
        self.score.fill(0);
        self.near.fill(0);
    }

    /// Whether a path may cross `c`: on the map and no seen obstacle near.
    fn passable(&self, c: Cell) -> bool {
        self.index(c).is_some_and(|k| self.near[k] == 0)
    }

    /// Whether every cell on the straight line from `a` to `b` (after
    /// `a`) is passable.
    fn line_passable(&self, a: Cell, b: Cell) -> bool {
        let n = chebyshev(a, b).max(1);
        (1..=n).all(|k| {
            let t = k as f32 / n as f32;
            let c = (
                a.0 + ((b.0 - a.0) as f32 * t).round() as i32,
                a.1 + ((b.1 - a.1) as f32 * t).round() as i32,
            );
            self.passable(c)
        })
    }

    /// Whether no beam has hit or passed through `c` (or its evidence has
    /// come back to none).
    fn unseen(&self, c: Cell) -> bool {
        self.index(c).is_some_and(|k| self.score[k] == 0)
    }

    /// Whether beams have passed through `c` more often than they hit it.
    fn seen_clear(&self, c: Cell) -> bool {
        self.index(c).is_some_and(|k| self.score[k] < 0)
    }

    /// Whether `c` holds a seen obstacle (not only its inflation).
    fn occupied(&self, c: Cell) -> bool {
        self.index(c).is_some_and(|k| self.score[k] > 0)
    }
}

/// The mapping controller.
#[derive(Debug, Clone)]
pub struct Mapper {
    reactive: Reactive,
    normalisation: Normalisation,
    range_m: f32,
    map: SensedMap,
    goal: Point3<f32>,
    state: Option<VehicleState>,
    path: Vec<Cell>,
    since_plan: u32,
    /// Braking through the velocity loop ([`Mapper::braking_through_loop`]);
    /// `None`: the reactive rule's speed.
    brake: Option<LoopBrake>,
    /// Whether it flies under the canopy this step (the loop mapper among
    /// stems: [`Mapper::stays_under_canopy`]).
    under_canopy: bool,
    /// How often thin obstacles have stood in the scans lately.
    stem_rate: StemRate,
    /// The dynamic window on every action (with `brake`).
    window: Option<DynamicWindow>,
    /// This step's hits near the flight altitude.
    hits: Vec<Obstacle>,
    /// The buildings known before the flight ([`Controller::see_prior`]).
    prior: Option<Arc<PriorMap>>,
    /// Where the walls seen say the prior is ([`Mapper::realign`]), over
    /// the map's area: made with the map.
    aligner: Option<Aligner>,
    /// The prior's offset from its file, m (north, east).
    prior_shift: [i32; 2],
    /// How often it has been moved this flight.
    realigned: u32,
}

/// The most times a flight moves its prior ([`Mapper::realign`]).
const MAX_REALIGNS: u32 = 3;

/// Stopping distances through a lagging velocity loop: the mapper's speed
/// rule in [`Mapper::braking_through_loop`]. The reactive rule's own
/// formula assumes eq. 7's one-step response and its own believed speed,
/// which under a lag is slower than it thinks (docs/results.md, "The
/// reactive rule's believed speed under lag"); this one reads the
/// measured speed and simulates the brake through PX4's default loop.
#[derive(Debug, Clone)]
pub(crate) struct Stops {
    /// Stopping distance from speed `k * STOPS_STEP_MPS`, m.
    distance_m: Vec<f32>,
    /// Keep at least this much range when stopped, m.
    pub(crate) margin_m: f32,
    /// One full throttle step, m/s per control step.
    step_mps: f32,
    max_speed_mps: f32,
}

/// The range [`Mapper::braking_through_loop`] keeps when stopped, m.
pub const LOOP_STOP_MARGIN_M: f32 = 1.0;
/// Travel at the current speed that [`Mapper::braking_through_loop`]
/// adds to each stopping distance, s: an allowance for stems seen late
/// between the beams and for the 1 s control step. With the margin, the
/// best of 0-4 s and 0.5-3 m on the tuning seeds (docs/results.md, "The
/// mapper braking through the loop"): 3 s then, 2.5 s (of 1-3 s) since
/// the dynamic window vets every action (docs/results.md, "A dynamic
/// window on the mapper's actions"), 3 s again (of 2.5-3.5 s) among stems
/// since it flies [`OPEN_REACTION_S`] in the open (docs/results.md, "Dead
/// beams read from their neighbours, and an allowance that follows the
/// stems"), 3.5 s (of 2.5-4.5 s) since it flies under the canopy and turns
/// slower there: as many arrivals as 3 s, a quarter fewer crashes
/// (docs/results.md, "Slower turns among stems").
pub const LOOP_REACTION_S: f32 = 3.5;
/// The travel added instead of [`LOOP_REACTION_S`] where the scans have
/// shown no thin obstacle lately ([`StemRate`]): walls are seen along the
/// beams, stems between them. Of 0.5, 1, 1.5 and 2 s on the tuning seeds,
/// the one with the fewest crashes for most of the time gained
/// (docs/results.md, "Dead beams read from their neighbours, and an
/// allowance that follows the stems").
pub const OPEN_REACTION_S: f32 = 1.5;

/// The fraction of its stopping speed that [`Mapper::braking_through_loop`]
/// gives up among stems turning by 90° (in proportion below): a turn sweeps
/// the wedges between the beams, where a trunk not yet seen may stand. Of
/// 0.6 (the reactive rule's, before), 0.8, 0.9, 1.0, 1.2 and 1.5 on the
/// tuning seeds, the most arrivals for the fewest crashes
/// (docs/results.md, "Slower turns among stems").
pub const LOOP_TURN_SLOWING: f32 = 0.9;
/// The fraction given up instead of [`LOOP_TURN_SLOWING`] in the open: the
/// reactive rule's ([`reactive::TURN_SLOWING`]). With 0.9 among stems,
/// 0.3-0.5 here gave no more arrivals on the tuning seeds (0.4 over all 24
/// of them) and more crashes into the cities' walls.
pub const OPEN_TURN_SLOWING: f32 = reactive::TURN_SLOWING;

/// The speed resolution of [`Stops`], m/s.
const STOPS_STEP_MPS: f32 = 0.05;

impl Stops {
    /// The table for `env`'s vehicle limits through the loop the bridge
    /// assumes ([`Realism::assumed_loop`]: PX4's default), each distance
    /// with `reaction_s` of travel added.
    pub(crate) fn px4(env: &EnvConfig, margin_m: f32, reaction_s: f32) -> Self {
        Self::through(env, &Realism::assumed_loop(), margin_m, reaction_s)
            .expect("px4-like has a lagging response")
    }

    /// The table for `env`'s vehicle limits through `realism`'s loop,
    /// each distance with `reaction_s` of travel added; `None` under the
    /// ideal response (eq. 7: the reactive rule's formula is exact).
    pub(crate) fn through(
        env: &EnvConfig,
        realism: &Realism,
        margin_m: f32,
        reaction_s: f32,
    ) -> Option<Self> {
        let response = realism.response();
        if response.is_ideal() {
            return None;
        }
        let latency_s = realism.latency_ms / 1000.0;
        let step_mps = env.vehicle.max_accel_mps2 * env.dt_s;
        let n = (env.vehicle.max_speed_mps / STOPS_STEP_MPS).ceil() as usize + 1;
        let distance_m = (0..n)
            .map(|k| {
                let v = k as f32 * STOPS_STEP_MPS;
                brake_distance(&response, v, step_mps, env.dt_s, latency_s) + v * reaction_s
            })
            .collect();
        Some(Stops {
            distance_m,
            margin_m,
            step_mps,
            max_speed_mps: env.vehicle.max_speed_mps,
        })
    }

    /// The fastest speed that stops within `room` m.
    pub(crate) fn stopping_speed(&self, room: f32) -> f32 {
        let k = self.distance_m.iter().take_while(|&&d| d <= room).count();
        k.saturating_sub(1) as f32 * STOPS_STEP_MPS
    }

    /// The fastest speed that stops short of `clearance`, slower while
    /// turning by `steer_to` rad ([`reactive::kept_in_turn`] with
    /// `turn_slowing`).
    fn target(&self, clearance: f32, steer_to: f32, turn_slowing: f32) -> f32 {
        let room = (clearance - self.margin_m).max(0.0);
        let turning = reactive::kept_in_turn(steer_to, turn_slowing);
        (self.stopping_speed(room) * turning).min(self.max_speed_mps)
    }

    /// The throttle that takes speed `v` to `target` in one control step,
    /// as far as eq. 7's full throttle step reaches.
    pub(crate) fn throttle_towards(&self, v: f32, target: f32) -> f32 {
        ((target - v) / self.step_mps).clamp(-1.0, 1.0)
    }

    /// The speed eq. 7 commands from `v` with `throttle` (in [-1, 1]).
    pub(crate) fn commanded(&self, v: f32, throttle: f32) -> f32 {
        (v + throttle.clamp(-1.0, 1.0) * self.step_mps).clamp(0.0, self.max_speed_mps)
    }
}

/// The mapper-loop's speed rule: stopping distances through PX4's loop
/// with [`LOOP_REACTION_S`] of travel among stems and
/// [`OPEN_REACTION_S`] in the open, the two targets blended by how far
/// the stem rate is between open and among stems.
#[derive(Debug, Clone)]
struct LoopBrake {
    stems: Stops,
    open: Stops,
}

impl LoopBrake {
    fn for_env(env: &EnvConfig) -> Self {
        LoopBrake {
            stems: Stops::px4(env, LOOP_STOP_MARGIN_M, LOOP_REACTION_S),
            open: Stops::px4(env, LOOP_STOP_MARGIN_M, OPEN_REACTION_S),
        }
    }

    /// The throttle from measured speed `v` towards the blended target;
    /// `among_stems` in [0, 1] ([`StemRate::among_stems`]).
    fn throttle(&self, v: f32, clearance: f32, steer_to: f32, among_stems: f32) -> f32 {
        let stems = self.stems.target(clearance, steer_to, LOOP_TURN_SLOWING);
        let open = self.open.target(clearance, steer_to, OPEN_TURN_SLOWING);
        let target = among_stems * stems + (1.0 - among_stems) * open;
        self.stems.throttle_towards(v, target)
    }
}

/// How far a vehicle at `v0` m/s goes when every control step (`dt_s`)
/// commands one full throttle step (`step_mps`) less than its speed,
/// through `response` after `latency_s`, sub-stepped as the env flies it.
fn brake_distance(response: &Response, v0: f32, step_mps: f32, dt_s: f32, latency_s: f32) -> f32 {
    let h = crate::realism::flight::ENV_SUBSTEP_S;
    let per_step = (dt_s / h).round().max(1.0) as usize;
    let mut m = Motion {
        velocity: Vector3::new(v0, 0.0, 0.0),
        heading: 0.0,
        yaw_rate: 0.0,
    };
    // Each control step sends one throttle step less than the speed; a
    // command takes effect `latency_s` after it is sent.
    let (mut d, mut current, mut previous) = (0.0, v0, v0);
    for k in 0..30 * per_step {
        if k % per_step == 0 {
            previous = current;
            current = (m.velocity.x - step_mps).max(0.0);
        }
        let into = (k % per_step) as f32 * h;
        let flying = if into < latency_s { previous } else { current };
        let cmd = Command {
            velocity: Vector3::new(flying, 0.0, 0.0),
            yaw: Some(0.0),
            yaw_rate: 0.0,
        };
        m = response.track(&m, &cmd, h);
        d += m.velocity.x * h;
        if current == 0.0 && m.velocity.x < 0.02 {
            break;
        }
    }
    d
}

impl Mapper {
    /// A mapper for the vehicle, sensor and time step of `env`.
    pub fn for_env(env: &EnvConfig) -> Self {
        Mapper {
            reactive: Reactive::for_env(env),
            normalisation: env.normalisation.clone(),
            range_m: env.sensor.range_m,
            map: SensedMap::default(),
            goal: Point3::origin(),
            state: None,
            path: Vec::new(),
            since_plan: REPLAN_STEPS,
            brake: None,
            under_canopy: false,
            stem_rate: StemRate::default(),
            window: None,
            hits: Vec::new(),
            prior: None,
            aligner: None,
            prior_shift: [0, 0],
            realigned: 0,
        }
    }

    /// A mapper that reads its measured speed and brakes through PX4's
    /// default velocity loop (lag and latency: [`Stops::px4`]), keeping
    /// [`LOOP_STOP_MARGIN_M`] when stopped: it flies as fast as the loop
    /// lets it stop, where the default one flies the reactive rule's
    /// believed speed, which is slower under a lag. It solves more of the
    /// city worlds and crashes more in the forests (docs/results.md, "The
    /// mapper braking through the loop"); faster still where no stem has
    /// stood in its scans lately ([`LoopBrake`]). It reads dead level beams
    /// from their neighbours ([`Mapper::read`]), and a dynamic window vets
    /// each of its actions against what it has seen ([`Mapper::vet`]).
    pub fn braking_through_loop(env: &EnvConfig) -> Self {
        Mapper {
            brake: Some(LoopBrake::for_env(env)),
            window: Some(DynamicWindow::px4(env)),
            ..Mapper::for_env(env)
        }
    }

    /// Puts this step's readings on the map: hits near the flight
    /// altitude add evidence, beams clear the cells they cross near it.
    fn sense(&mut self, s: &VehicleState, obs: &Observation) -> bool {
        let dirs = SensorConfig::beam_directions(s.heading);
        let mut changed = false;
        self.hits.clear();
        let under = self.under_canopy && s.position.z <= UNDER_CANOPY_M + UNDER_CANOPY_LAYER_M;
        let layer = if under { UNDER_CANOPY_LAYER_M } else { LAYER_M };
        // Each azimuth plane's level hit, and its range.
        let mut level: [Option<([f32; 2], f32)>; AZIMUTHS_DEG.len()] = [None; AZIMUTHS_DEG.len()];
        for (i, dir) in dirs.iter().enumerate() {
            let r = self.normalisation.range_m(obs, i);
            changed |= self.clear_along(s, dir, r);
            if r >= 0.98 * self.range_m {
                continue;
            }
            let p = s.position + dir * r;
            if i % ELEVATIONS_DEG.len() == LEVEL_ELEVATION {
                level[i / ELEVATIONS_DEG.len()] = Some(([p.x, p.y], r));
            }
            if p.z < GROUND_M || (p.z - s.position.z).abs() > layer {
                continue;
            }
            if let Some(a) = self.aligner.as_mut() {
                a.add_hit([p.x, p.y]);
            }
            if (p.z - s.position.z).abs() <= WINDOW_LAYER_M {
                self.hits.push(Obstacle {
                    at: [p.x, p.y],
                    spread_m: 0.0,
                });
            }
            changed |= self.map.add(self.map.cell(p.x, p.y), HIT);
        }
        self.join_level_hits(&level);
        changed
    }

    /// Adds obstacle points for the dynamic window between neighbouring
    /// level beams whose hits lie within [`SAME_SURFACE_M`] of each
    /// other's range: a wall seen by beams 30° apart is a few points
    /// metres apart, which a predicted motion threaded between.
    fn join_level_hits(&mut self, level: &[Option<([f32; 2], f32)>]) {
        for pair in level.windows(2) {
            let [Some((p, rp)), Some((q, rq))] = [pair[0], pair[1]] else {
                continue;
            };
            if (rp - rq).abs() > SAME_SURFACE_M {
                continue;
            }
            let n = ((p[0] - q[0]).hypot(p[1] - q[1]) / JOIN_STEP_M).ceil() as usize;
            for k in 1..n {
                let t = k as f32 / n as f32;
                self.hits.push(Obstacle {
                    at: [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])],
                    spread_m: 0.0,
                });
            }
        }
    }

    /// Clears the cells a beam along `dir` that read `r` m crossed while
    /// within [`CLEAR_LAYER_M`] of the vehicle's altitude, short of the
    /// cell it ended in; whether a cell turned free.
    fn clear_along(&mut self, s: &VehicleState, dir: &Vector3<f32>, r: f32) -> bool {
        // A level beam crosses a cell a metre exactly (its norm can round
        // below 1 and cost the last cell of a beam at full range).
        let horizontal = if dir.z == 0.0 { 1.0 } else { dir.xy().norm() };
        if horizontal < 1e-3 {
            return false;
        }
        let passes = (r * horizontal / CELL_M).floor() as i32 - 1;
        let mut changed = false;
        for k in 1..passes.max(1) {
            let p = s.position + dir * (k as f32 * CELL_M / horizontal);
            if (p.z - s.position.z).abs() > CLEAR_LAYER_M {
                break;
            }
            changed |= self.map.add(self.map.cell(p.x, p.y), -MISS);
        }
        changed
    }

    /// A path from the vehicle's cell to the goal's on the map, unseen
    /// cells free: kept off what it has seen by [`INFLATE_M`] but through
    /// gaps seen clear ([`GAP_COST_PERCENT`]); where that closes every
    /// way (a gap narrower than the inflation, not yet seen through), only
    /// off the seen cells themselves; where even that finds none, the map is
    /// forgotten (noise can wall it in) and it flies for the goal.
    fn plan(&mut self, s: &VehicleState) {
        let start = self.map.cell(s.position.x, s.position.y);
        let goal = self.map.cell(self.goal.x, self.goal.y);
        let found =
            search(&self.map, start, goal, true).or_else(|| search(&self.map, start, goal, false));
        if found.is_none() {
            tracing::debug!("mapper: the map closes every way; forgetting it");
            self.map.forget();
            self.mark_prior();
        }
        self.path = found.unwrap_or_default();
        self.since_plan = 0;
    }

    /// The bearing to fly, rad from the heading: towards the path's point
    /// [`LOOKAHEAD`] cells on, or the goal when there is no path.
    fn aim(&mut self, s: &VehicleState) -> f32 {
        let here = self.map.cell(s.position.x, s.position.y);
        // Off the path (a lagging vehicle drifts), the nearest of its next
        // cells stands for where it is, so the aim is never behind it.
        let nearest =
            (0..self.path.len().min(4 * LOOKAHEAD)).min_by_key(|&k| octile(self.path[k], here));
        if let Some(k) = nearest {
            self.path.drain(..k);
        }
        // The farthest point within the lookahead that the straight line
        // reaches across passable cells (no cutting a corner).
        let reach = LOOKAHEAD.min(self.path.len().saturating_sub(1));
        let target = match (1..=reach)
            .rev()
            .find(|&k| self.map.line_passable(here, self.path[k]))
        {
            Some(k) => self.map.centre(self.path[k]),
            None if self.path.len() > 1 => self.map.centre(self.path[1]),
            None => [self.goal.x, self.goal.y],
        };
        let bearing = (target[1] - s.position.y).atan2(target[0] - s.position.x);
        wrap_angle(bearing - s.heading)
    }

    /// The reactive rule aimed at `bearing`; where it turns away (a gap
    /// narrower than its free sectors, on a path the map says is open),
    /// straight at `bearing` at the speed that the clearance that way
    /// allows. Facing something close, it holds its altitude: the slanted
    /// beams then read the obstacle, not the ground or a ceiling.
    fn fly_towards(&mut self, obs: &Observation, s: &VehicleState, bearing: f32) -> Action {
        let steered = self.normalisation.with_goal_bearing(obs, bearing);
        let clear = self.reactive.clearances(&steered);
        let (mut steer_to, mut ahead) = self.reactive.choose(&steered, &clear);
        let aimed = clear[nearest_plane(bearing)];
        if wrap_angle(steer_to - bearing).abs() > TURN_AWAY_RAD && aimed >= GAP_CLEAR_M {
            (steer_to, ahead) = (bearing, aimed);
        }
        let dz = self.climb_wanted(obs, s);
        let mut a = self
            .reactive
            .drive_climbing(&steered, &clear, steer_to, ahead, dz);
        if let Some(brake) = &self.brake {
            let clearance = ahead.min(clear[3]).min(clear[2].max(clear[4]));
            a[1] = brake.throttle(s.speed, clearance, steer_to, self.stem_rate.among_stems());
        }
        a = self.vet(obs, a);
        let r = |i| self.normalisation.range_m(obs, i);
        let facing = r(beam_index(3, 1)).min(r(beam_index(3, 3))) < 2.0 * LAYER_M;
        let (below, above) = (r(beam_index(3, 0)), r(beam_index(3, 4)));
        if facing && (below - above).abs() < 1.0 && s.position.z > 2.0 * GROUND_M {
            a[2] = 0.0;
        }
        a
    }

    /// Whether to fly under the canopy: once the stem rate is at stems
    /// ([`StemRate::among_stems`] at 1, as its prior is at the start), until
    /// the scans show open ground (at 0). Without the hysteresis it would
    /// dive and climb among a city's lamp posts.
    fn stays_under_canopy(&self) -> bool {
        let among = self.stem_rate.among_stems();
        if self.under_canopy {
            among > 0.0
        } else {
            among >= 1.0
        }
    }

    /// How far to climb, m: to the goal's altitude, or under the canopy
    /// to [`UNDER_CANOPY_M`] until the goal is [`CLIMB_TO_GOAL_M`] near.
    fn climb_wanted(&self, obs: &Observation, s: &VehicleState) -> f32 {
        let goal = self.normalisation.goal(obs);
        let to_goal = goal.distance_m * goal.vertical_rad.sin();
        let across = goal.distance_m * goal.vertical_rad.cos();
        if self.under_canopy && across > CLIMB_TO_GOAL_M {
            UNDER_CANOPY_M - s.position.z
        } else {
            to_goal
        }
    }

    /// Takes the goal the observation points at from the estimate `s`;
    /// makes a map over the mission's area (the box round the vehicle and
    /// the goal, [`MAP_MARGIN_M`] wider) at the first step, and again when
    /// a new goal lies off the map.
    fn follow_goal(&mut self, s: &VehicleState, obs: &Observation) {
        let goal = self
            .normalisation
            .goal(obs)
            .target_from(&s.position, s.heading);
        let first = self.map.score.is_empty();
        if !first && (goal - self.goal).norm() <= GOAL_MOVED_M {
            return;
        }
        if first || !self.map.covers(&goal) {
            let m = MAP_MARGIN_M;
            let (p, g) = (s.position, goal);
            let lo = [p.x.min(g.x) - m, p.y.min(g.y) - m];
            let hi = [p.x.max(g.x) + m, p.y.max(g.y) + m];
            self.map = SensedMap::new(lo, hi);
            self.aligner = self
                .prior
                .as_deref()
                .map(|p| Aligner::new(p, Some([lo, hi])));
            self.prior_shift = [0, 0];
            self.mark_prior();
        }
        self.goal = goal;
        self.path.clear();
        self.since_plan = REPLAN_STEPS;
    }

    /// Marks the prior's buildings on the map as seen obstacles, a cell
    /// where its centre lies inside a footprint, at [`MAX_SCORE`]: as sure
    /// as a wall seen four times, which beams clear only by passing
    /// through it [`MAX_SCORE`] / [`MISS`] times.
    fn mark_prior(&mut self) {
        for c in self.prior_cells() {
            self.map.add(c, MAX_SCORE);
        }
    }

    /// The map's cells inside the prior's footprints, moved by its shift.
    fn prior_cells(&self) -> Vec<Cell> {
        let Some(prior) = &self.prior else {
            return Vec::new();
        };
        let d = [self.prior_shift[0] as f32, self.prior_shift[1] as f32];
        let mut cells = Vec::new();
        for b in &prior.buildings {
            let [lo, hi] = b.bounds();
            let a = self.map.cell(lo[0] + d[0], lo[1] + d[1]);
            let z = self.map.cell(hi[0] + d[0], hi[1] + d[1]);
            for c in (a.0..=z.0).flat_map(|i| (a.1..=z.1).map(move |j| (i, j))) {
                let [x, y] = self.map.centre(c);
                if self.map.index(c).is_some() && b.contains([x - d[0], y - d[1]]) {
                    cells.push(c);
                }
            }
        }
        cells
    }

    /// Moves the prior where the walls the beams hit say it is
    /// ([`Aligner::better_shift`]): its old cells back to unseen, its new
    /// ones marked, a new plan; at most [`MAX_REALIGNS`] times a flight.
    fn realign(&mut self) {
        let Some(aligner) = &self.aligner else {
            return;
        };
        if self.realigned >= MAX_REALIGNS {
            return;
        }
        let Some(shift) = aligner.better_shift(self.prior_shift) else {
            return;
        };
        tracing::debug!(?shift, "mapper: the prior moved to the walls seen");
        for c in self.prior_cells() {
            let k = self.map.index(c).expect("a prior cell is on the map");
            self.map.add(c, -self.map.score[k]);
        }
        self.prior_shift = shift;
        self.realigned += 1;
        self.mark_prior();
        self.since_plan = REPLAN_STEPS;
    }

    /// `a` through the dynamic window, against this step's hits and the
    /// map's occupied cells within [`WINDOW_RADIUS_M`]: what the
    /// mapper-loop flies, and what [`crate::escape::Escape`] lets the
    /// controller it wraps fly. Unchanged without a window (the plain
    /// mapper) or an estimate.
    pub(crate) fn vet(&self, obs: &Observation, a: Action) -> Action {
        let (Some(window), Some(s)) = (&self.window, &self.state) else {
            return a;
        };
        let velocity = self.normalisation.velocity(obs).to_world(s.heading).xy();
        let mut obstacles = self.hits.clone();
        let here = self.map.cell(s.position.x, s.position.y);
        let r = (WINDOW_RADIUS_M / CELL_M).round() as i32;
        for i in -r..=r {
            for j in -r..=r {
                let c = (here.0 + i, here.1 + j);
                if self.map.occupied(c) {
                    obstacles.push(Obstacle {
                        at: self.map.centre(c),
                        spread_m: WINDOW_CELL_SPREAD_M,
                    });
                }
            }
        }
        window.filter(s, velocity, a, &obstacles)
    }

    /// The goal it plans to, once the first step has shown it one.
    pub(crate) fn goal(&self) -> Option<Point3<f32>> {
        (!self.map.score.is_empty()).then_some(self.goal)
    }

    /// This step's readings on the map, a new plan when due, and the
    /// bearing along the path (rad from the heading); `None` before the
    /// first estimate. [`crate::escape::Escape`] calls it while another
    /// controller flies, so the map is whole when it hands over.
    pub(crate) fn bearing(&mut self, obs: &Observation) -> Option<f32> {
        let s = self.state?;
        let read = self.read(obs);
        let obs = &read;
        if self.brake.is_some() {
            self.stem_rate
                .see(ranges::sees_thin_obstacle(&self.normalisation, obs));
        }
        self.under_canopy = self.brake.is_some() && self.stays_under_canopy();
        self.follow_goal(&s, obs);
        let changed = self.sense(&s, obs);
        self.realign();
        self.since_plan += 1;
        if self.since_plan >= REPLAN_STEPS || (changed && self.path_is_stale(&s)) {
            self.plan(&s);
        }
        Some(self.aim(&s))
    }

    /// The action that flies this step's [`Mapper::bearing`]: the
    /// reactive rule's own where there is none.
    pub(crate) fn fly_bearing(&mut self, obs: &Observation, bearing: Option<f32>) -> Action {
        let read = self.read(obs);
        let obs = &read;
        match (self.state, bearing) {
            (Some(s), Some(bearing)) => self.fly_towards(obs, &s, bearing),
            _ => self.reactive.act(obs),
        }
    }

    /// The scan as the mapper reads it: with the loop, a dead-looking level
    /// beam reads the wall its elevation neighbours hit
    /// ([`ranges::with_dead_level_beams_read`]); the plain mapper reads
    /// the ranges as they are.
    fn read(&self, obs: &Observation) -> Observation {
        if self.brake.is_some() {
            ranges::with_dead_level_beams_read(&self.normalisation, obs)
        } else {
            *obs
        }
    }

    /// Whether the path's next cells cross something seen since it was
    /// planned, or the vehicle has left it.
    fn path_is_stale(&self, s: &VehicleState) -> bool {
        let here = self.map.cell(s.position.x, s.position.y);
        let on = self.path.iter().take(3).any(|&c| octile(c, here) <= 20);
        !on || self
            .path
            .iter()
            .skip(1)
            .take(4 * LOOKAHEAD)
            .any(|&c| !self.map.passable(c))
    }
}

/// A* on `map` from `start` to `goal`; with `inflated`, through cells
/// clear of the inflation or seen clear inside it (at
/// [`GAP_COST_PERCENT`] of their length), else through any cell not seen
/// occupied. The start and the cells within two of the goal are always
/// open. A move into a cell not yet seen within [`UNSEEN_COST_RADIUS_M`]
/// of the start costs [`UNSEEN_COST_PERCENT`] of its length.
fn search(map: &SensedMap, start: Cell, goal: Cell, inflated: bool) -> Option<Vec<Cell>> {
    let near_goal = |c: Cell| chebyshev(c, goal) <= 2;
    let open = |c: Cell| {
        map.index(c).is_some()
            && (c == start
                || near_goal(c)
                || if inflated {
                    map.passable(c) || map.seen_clear(c)
                } else {
                    !map.occupied(c)
                })
    };
    let wary = (UNSEEN_COST_RADIUS_M / CELL_M).round() as i32;
    let percent = |c: Cell| {
        if chebyshev(c, start) <= wary && map.unseen(c) {
            UNSEEN_COST_PERCENT
        } else if inflated && !map.passable(c) {
            GAP_COST_PERCENT
        } else {
            100
        }
    };
    let found = astar(
        &start,
        |&c| {
            let (open, percent) = (&open, &percent);
            NEIGHBOURS.iter().filter_map(move |&(di, dj, cost)| {
                let n = (c.0 + di, c.1 + dj);
                // A diagonal step needs both of its sides open too.
                let corner = di == 0 || dj == 0 || (open((c.0 + di, c.1)) && open((c.0, c.1 + dj)));
                (open(n) && corner).then(|| (n, cost * percent(n) / 100))
            })
        },
        |c| octile(*c, goal),
        |&c| c == goal,
    );
    found.map(|(p, _)| p)
}

/// The eight moves and their lengths, cells.
const NEIGHBOURS: [(i32, i32, u32); 8] = [
    (1, 0, 10),
    (-1, 0, 10),
    (0, 1, 10),
    (0, -1, 10),
    (1, 1, 14),
    (1, -1, 14),
    (-1, 1, 14),
    (-1, -1, 14),
];

/// The azimuth plane nearest to `bearing` (rad from the heading).
fn nearest_plane(bearing: f32) -> usize {
    let deg = bearing.to_degrees();
    (0..AZIMUTHS_DEG.len())
        .min_by(|&a, &b| {
            (AZIMUTHS_DEG[a] - deg)
                .abs()
                .total_cmp(&(AZIMUTHS_DEG[b] - deg).abs())
        })
        .unwrap_or(3)
}

/// The number of king's moves between two cells.
fn chebyshev(a: Cell, b: Cell) -> i32 {
    (a.0 - b.0).abs().max((a.1 - b.1).abs())
}

/// The octile distance between two cells, in the moves' units.
fn octile(a: Cell, b: Cell) -> u32 {
    let (dx, dy) = ((a.0 - b.0).unsigned_abs(), (a.1 - b.1).unsigned_abs());
    10 * dx.max(dy) + 4 * dx.min(dy)
}

impl Controller for Mapper {
    fn reset(&mut self) {
        self.resume();
        self.map = SensedMap::default();
        self.aligner = None;
        self.prior_shift = [0, 0];
        self.realigned = 0;
        self.stem_rate = StemRate::default();
        self.under_canopy = false;
    }

    /// Keeps the map and the goal; forgets the path and the reactive
    /// rule's motion.
    fn resume(&mut self) {
        self.reactive.reset();
        self.state = None;
        self.path.clear();
        self.since_plan = REPLAN_STEPS;
    }

    fn see_estimate(&mut self, believed: &VehicleState) {
        self.state = Some(*believed);
    }

    fn see_prior(&mut self, prior: &Arc<PriorMap>) {
        self.prior = Some(Arc::clone(prior));
    }

    fn act(&mut self, obs: &Observation) -> Action {
        let bearing = self.bearing(obs);
        self.fly_bearing(obs, bearing)
    }

    fn flown(&mut self, action: &Action) {
        self.reactive.flown(action);
    }

    fn name(&self) -> String {
        if self.brake.is_some() {
            "mapper-loop"
        } else {
            "mapper"
        }
        .into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Env, Outcome};
    use crate::oracle::follow::tests::{escapes_the_u_trap_under_px4_like, fly, u_trap};
    use crate::realism::Preset;
    use crate::world::generate::Knobs;
    use crate::world::EnvKind;

    /// The U trap holds the reactive rule; the mapper sees the U's bottom,
    /// marks it and plans round it to the goal.
    #[test]
    fn the_mapper_plans_out_of_the_u_trap_that_holds_the_reactive_rule() {
        let (world, spec) = u_trap();
        let cfg = EnvConfig::default();
        let mut env = Env::paper(cfg.clone(), &[EnvKind::I], Knobs::default()).unwrap();
        let (r, _) = fly(&mut env, &mut Reactive::for_env(&cfg), &world, &spec);
        assert_ne!(
            r,
            Outcome::Success,
            "the trap should hold the reactive rule"
        );
        let (m, flown) = fly(&mut env, &mut Mapper::for_env(&cfg), &world, &spec);
        assert_eq!(m, Outcome::Success, "flown {flown} m");
        assert!(flown > 75.0, "it went round the U: {flown} m");
    }

    /// Under px4-like (noise, outliers, dropouts, lag) on several seeds.
    #[test]
    fn the_mapper_escapes_the_u_trap_under_px4_like() {
        escapes_the_u_trap_under_px4_like(|cfg| Box::new(Mapper::for_env(cfg)));
    }

    /// The loop-braking mapper escapes the trap under px4-like too.
    #[test]
    fn the_loop_braking_mapper_escapes_the_u_trap_under_px4_like() {
        escapes_the_u_trap_under_px4_like(|cfg| Box::new(Mapper::braking_through_loop(cfg)));
    }

    fn px4_like() -> EnvConfig {
        use crate::realism::{Realism, RealismSpec};
        EnvConfig {
            realism: RealismSpec::pinned(&Realism::preset(Preset::Px4Like)),
            ..EnvConfig::default()
        }
    }

    /// Under the lag a faster vehicle needs more room, every distance
    /// includes the reaction allowance, and the speed rule inverts the
    /// table; the table is PX4's loop's whatever the env's realism (`fly`'s
    /// env has none), so `eval` under px4-like and `fly` brake alike.
    #[test]
    fn stopping_distances_grow_with_speed_and_the_rule_inverts_them() {
        let env = px4_like();
        let stops = Stops::px4(&env, LOOP_STOP_MARGIN_M, LOOP_REACTION_S);
        let d = &stops.distance_m;
        assert!(d.windows(2).all(|w| w[0] <= w[1]), "{d:?}");
        let at = |v: f32| d[(v / STOPS_STEP_MPS).round() as usize];
        // Through a 0.5 s loop from 3 m/s: about 4.9 m, plus 3 s at 3 m/s.
        assert!(
            (at(3.0) - (4.9 + 3.0 * LOOP_REACTION_S)).abs() < 0.2,
            "{}",
            at(3.0)
        );
        assert!(at(3.0) > 3.0 * LOOP_REACTION_S && at(1.0) < at(2.0));
        for room in [0.0, 2.0, 5.0, 9.0, 30.0] {
            let v = stops.stopping_speed(room);
            assert!(at(v) <= room || v == 0.0, "{room} m: {v} m/s");
        }
        assert_eq!(stops.stopping_speed(100.0), 3.0);
        let harsh = EnvConfig::default()
            .with_realism_preset(Some(Preset::Harsh))
            .unwrap();
        for other in [EnvConfig::default(), harsh] {
            let m = Mapper::braking_through_loop(&other);
            assert_eq!(m.brake.as_ref().map(|b| &b.stems.distance_m), Some(d));
            assert_eq!(m.name(), "mapper-loop");
        }
        assert_eq!(Mapper::for_env(&env).name(), "mapper");
    }

    /// The loop mapper reads a dead forward beam from its elevation
    /// neighbours; the plain mapper reads the ranges as they are.
    #[test]
    fn only_the_loop_mapper_reads_a_dead_beam_from_its_neighbours() {
        use crate::observation::OBS_DIM;
        let env = px4_like();
        let norm = &env.normalisation;
        let mut obs = Observation([1.0; OBS_DIM]);
        let slant = 5.0 / 30f32.to_radians().cos() / norm.range_max_m;
        obs.0[beam_index(3, LEVEL_ELEVATION - 1)] = slant;
        obs.0[beam_index(3, LEVEL_ELEVATION + 1)] = slant;
        let forward = |m: &Mapper| norm.range_m(&m.read(&obs), beam_index(3, LEVEL_ELEVATION));
        assert!((forward(&Mapper::braking_through_loop(&env)) - 5.0).abs() < 0.01);
        assert_eq!(forward(&Mapper::for_env(&env)), norm.range_max_m);
    }

    /// In the open the rule flies nearly top speed with the whole range
    /// ahead clear; among stems it keeps the longer allowance's speed.
    #[test]
    fn the_loop_rule_flies_faster_where_no_stem_has_stood_lately() {
        let brake = LoopBrake::for_env(&px4_like());
        let (range, v) = (10.0, 2.0);
        let open = brake.open.commanded(v, brake.throttle(v, range, 0.0, 0.0));
        let stems = brake.stems.commanded(v, brake.throttle(v, range, 0.0, 1.0));
        let half = brake.stems.commanded(v, brake.throttle(v, range, 0.0, 0.5));
        assert!(open > 2.7, "open: {open} m/s");
        assert!(stems < 2.5, "among stems: {stems} m/s");
        assert!(stems < half && half < open, "{stems} {half} {open}");
        assert_eq!(
            brake.stems.target(range, 0.0, LOOP_TURN_SLOWING),
            brake.stems.stopping_speed(9.0)
        );
    }

    /// A hard turn costs more of the speed among stems, where it sweeps
    /// the wedges between the beams, than in the open.
    #[test]
    fn the_loop_rule_turns_slower_among_stems_than_in_the_open() {
        let brake = LoopBrake::for_env(&px4_like());
        let kept = |stops: &Stops, slowing| {
            stops.target(10.0, 1.2, slowing) / stops.target(10.0, 0.0, slowing)
        };
        let stems = kept(&brake.stems, LOOP_TURN_SLOWING);
        let open = kept(&brake.open, OPEN_TURN_SLOWING);
        assert!(stems < 0.35, "among stems {stems}");
        assert!(open > 0.5, "in the open {open}");
        let (v, turn) = (1.0, std::f32::consts::FRAC_PI_2);
        let (among, away) = (
            brake.throttle(v, 10.0, turn, 1.0),
            brake.throttle(v, 10.0, turn, 0.0),
        );
        assert!(
            among < -0.5 && away > 0.0,
            "{among} among stems, {away} in the open"
        );
    }

    /// With room ahead it asks for full throttle from rest; with a wall
    /// inside its stopping distance it brakes.
    #[test]
    fn the_loop_rule_hurries_in_the_open_and_brakes_near_a_wall() {
        let stops = Stops::px4(&px4_like(), LOOP_STOP_MARGIN_M, LOOP_REACTION_S);
        let throttle = |v, clearance, steer| {
            stops.throttle_towards(v, stops.target(clearance, steer, LOOP_TURN_SLOWING))
        };
        assert_eq!(throttle(0.0, 100.0, 0.0), 1.0);
        assert_eq!(throttle(3.0, 3.0, 0.0), -1.0);
        assert!(throttle(2.0, 100.0, 1.5) < throttle(2.0, 100.0, 0.0));
    }

    #[test]
    fn hits_mark_cells_and_misses_clear_them() {
        let mut m = SensedMap::new([0.0, 0.0], [20.0, 20.0]);
        let c = (10, 10);
        m.add(c, HIT);
        assert!(m.occupied(c) && !m.passable(c) && !m.passable((11, 11)));
        assert!(
            m.passable((13, 10)),
            "1.5 m inflation reaches one cell, not three"
        );
        for _ in 0..3 {
            m.add(c, -MISS);
        }
        assert!(!m.occupied(c) && m.passable(c) && m.passable((11, 11)));
        assert!(m.near.iter().all(|&n| n == 0), "the inflation is undone");
    }

    /// Near the vehicle the plan takes a corridor it has seen over a
    /// shorter unseen way, up to half as long again; a seen corridor far
    /// from the vehicle buys nothing, and a detour too long is not taken.
    #[test]
    fn the_plan_prefers_seen_cells_near_the_vehicle_only() {
        let mut m = SensedMap::new([0.0, 0.0], [120.0, 20.0]);
        // Seen-free cells 4 rows off the straight way: x 0-40 and 60-100.
        for x in (0..=40).chain(60..=100) {
            m.add((x, 4), -MISS);
        }
        let on_row = |p: &[Cell]| p.iter().filter(|c| c.1 == 4).count();
        // 20 unseen moves cost 300; the detour 4 rows off costs 281.
        let near = search(&m, (0, 0), (20, 0), true).expect("a path");
        assert!(on_row(&near) >= 10, "{near:?}");
        // From x = 0 to 120 the row at 60-100 is over 20 m off: its cells
        // cost what unseen ones do there, and the detour is longer.
        let far = search(&m, (0, 0), (120, 0), true).expect("a path");
        assert!(far.iter().all(|c| c.0 < 50 || c.1 == 0), "{far:?}");
        let short = search(&m, (0, 0), (6, 0), true).expect("a path");
        assert_eq!(
            on_row(&short),
            0,
            "a detour over half as long again: {short:?}"
        );
    }

    /// A level beam clears every cell short of the one it ended in; a
    /// beam 30° down only the first two, while it is within
    /// [`CLEAR_LAYER_M`] of the vehicle's altitude; one 60° down none.
    #[test]
    fn beams_clear_the_cells_they_cross_near_the_flight_altitude() {
        let mut m = Mapper::for_env(&EnvConfig::default());
        m.map = SensedMap::new([0.0, 0.0], [40.0, 40.0]);
        let s = VehicleState::at_rest(Point3::new(10.0, 10.0, 10.0), 0.0);
        let beam = |deg: f32| {
            let e = deg.to_radians();
            Vector3::new(e.cos(), 0.0, e.sin())
        };
        let cleared = |m: &Mapper, j: i32| -> Vec<i32> {
            (0..=40).filter(|&i| m.map.seen_clear((i, j))).collect()
        };
        m.map.add((12, 10), MISS);
        assert!(m.clear_along(&s, &beam(0.0), 10.0), "(12, 10) turned free");
        assert_eq!(cleared(&m, 10), [11, 13, 14, 15, 16, 17, 18]);
        assert!(!m.clear_along(&s, &beam(0.0), 10.0), "none turned free");
        let mut m = Mapper {
            map: SensedMap::new([0.0, 0.0], [40.0, 40.0]),
            ..m
        };
        m.clear_along(&s, &beam(-30.0), 10.0);
        assert_eq!(cleared(&m, 10), vec![11, 12]);
        m.clear_along(&s, &beam(-60.0), 10.0);
        assert_eq!(cleared(&m, 10), vec![11, 12]);
    }

    /// A gap narrower than the inflation is planned through once beams
    /// have passed through it, not before: until then the way round the
    /// wall's end, though longer and unseen, is the plan.
    #[test]
    fn the_plan_takes_a_narrow_gap_only_once_it_is_seen_clear() {
        let wall = |seen_through: bool| {
            let mut m = SensedMap::new([0.0, 0.0], [30.0, 25.0]);
            for j in (0..=8).chain(11..=14) {
                m.add((10, j), HIT);
            }
            if seen_through {
                for x in 0..=20 {
                    m.add((x, 9), -MISS);
                    m.add((x, 10), -MISS);
                }
            }
            m
        };
        let crossing = |m: &SensedMap| {
            let path = search(m, (5, 10), (15, 10), true).expect("a path");
            path.iter()
                .find(|c| c.0 == 10)
                .expect("it crosses x = 10")
                .1
        };
        assert!(
            !wall(true).passable((10, 9)),
            "the gap is inside the inflation"
        );
        assert!((9..=10).contains(&crossing(&wall(true))), "through the gap");
        assert!(crossing(&wall(false)) >= 15, "round the wall's end");
    }

    #[test]
    fn the_loop_mapper_dives_under_the_canopy_among_stems_and_climbs_near_the_goal() {
        let cfg = px4_like();
        let obs_to = |s: &VehicleState, goal| open_scan_to(&cfg, s, goal);
        let s = VehicleState::at_rest(Point3::new(0.0, 0.0, 11.0), 0.0);
        let (far, near) = (Point3::new(200.0, 0.0, 11.0), Point3::new(15.0, 0.0, 11.0));
        let climb = |m: &mut Mapper, goal| {
            let obs = obs_to(&s, goal);
            m.see_estimate(&s);
            let bearing = m.bearing(&obs);
            m.fly_bearing(&obs, bearing)[2]
        };
        // The stem rate's prior says stems: the loop mapper sinks, the
        // plain one holds the goal's altitude, and near the goal both do.
        let mut looped = Mapper::braking_through_loop(&cfg);
        assert!(climb(&mut looped, far) < -0.5 && looped.under_canopy);
        assert!(climb(&mut looped, near).abs() < 0.05, "near the goal");
        let mut plain = Mapper::for_env(&cfg);
        assert!(climb(&mut plain, far).abs() < 0.05 && !plain.under_canopy);
        // Open scans bring the rate down to open ground: it climbs back,
        // and does not dive again before the rate is back at stems.
        for _ in 0..30 {
            climb(&mut looped, far);
        }
        assert!(!looped.under_canopy, "{:?}", looped.stem_rate);
        while looped.stem_rate.among_stems() == 0.0 {
            looped.stem_rate.see(true);
        }
        assert!(!looped.stays_under_canopy(), "between open and stems");
        while looped.stem_rate.among_stems() < 1.0 {
            looped.stem_rate.see(true);
        }
        assert!(looped.stays_under_canopy(), "at stems again");
    }

    /// What a vehicle at rest at `s` reads with nothing in range, the
    /// goal at `goal`.
    fn open_scan_to(cfg: &EnvConfig, s: &VehicleState, goal: Point3<f32>) -> Observation {
        use crate::observation::{BodyVelocity, GoalVector, RangeScan, NUM_BEAMS};
        cfg.normalisation.observe(
            &RangeScan::from_measurements([10.0; NUM_BEAMS], 10.0).unwrap(),
            &GoalVector::new(&s.position, s.heading, &goal).unwrap(),
            &BodyVelocity::default(),
            10.0,
        )
    }

    /// The goal comes from the observation and the estimate alone: the map
    /// is the box round the vehicle and the goal, kept for a next goal on
    /// it (a mission's next waypoint), made afresh for one off it.
    #[test]
    fn the_goal_and_the_map_come_from_the_observation_and_the_estimate() {
        let cfg = EnvConfig::default();
        let mut m = Mapper::for_env(&cfg);
        let obs_to = |s: &VehicleState, goal| open_scan_to(&cfg, s, goal);
        let s = VehicleState::at_rest(Point3::new(-50.0, 20.0, 8.0), 0.7);
        let first = Point3::new(150.0, -80.0, 12.0);
        assert_eq!(m.bearing(&obs_to(&s, first)), None, "no estimate yet");
        m.see_estimate(&s);
        m.bearing(&obs_to(&s, first)).expect("a bearing");
        assert!((m.goal - first).norm() < 0.05, "{}", m.goal);
        let box_m = |m: &Mapper| m.map.dims.map(|d| (d - 1) as f32 * CELL_M);
        let want = [200.0 + 2.0 * MAP_MARGIN_M, 100.0 + 2.0 * MAP_MARGIN_M];
        let got = box_m(&m);
        assert!(
            (0..2).all(|i| (got[i] - want[i]).abs() <= CELL_M),
            "{got:?}"
        );
        m.map.add((3, 3), HIT);
        let near = Point3::new(170.0, -60.0, 12.0);
        m.bearing(&obs_to(&s, near));
        assert!(
            (m.goal - near).norm() < 0.05 && m.map.occupied((3, 3)),
            "map kept"
        );
        let far = Point3::new(900.0, 600.0, 12.0);
        m.bearing(&obs_to(&s, far));
        assert!(
            (m.goal - far).norm() < 0.1 && !m.map.occupied((3, 3)),
            "a new map"
        );
        assert!(m.map.covers(&far) && m.map.covers(&s.position));
        let (i, j) = m.map.cell(s.position.x + 5.0, s.position.y);
        m.map.add((i, j), HIT);
        m.resume();
        assert!(m.map.occupied((i, j)), "a resume keeps the map");
        assert_eq!(m.goal(), Some(m.goal));
        m.reset();
        assert!(m.goal().is_none(), "a reset forgets it");
    }

    /// Given a courtyard's buildings beforehand, the mapper plans out
    /// through its gate, behind it, from its first step (and keeps them
    /// over a reset); without them it heads straight for the goal through
    /// walls it has not seen.
    #[test]
    fn known_buildings_send_the_plan_out_through_the_courtyard_gate() {
        let cfg = EnvConfig::default();
        let prior = Arc::new(crate::prior::tests::courtyard());
        let s = VehicleState::at_rest(Point3::new(0.0, 0.0, 8.0), 0.0);
        let goal = Point3::new(60.0, 0.0, 8.0);
        let plan = |prior: Option<&Arc<PriorMap>>| {
            let mut m = Mapper::braking_through_loop(&cfg);
            if let Some(p) = prior {
                m.see_prior(p);
            }
            m.reset();
            m.see_estimate(&s);
            let bearing = m.bearing(&open_scan_to(&cfg, &s, goal)).expect("a bearing");
            (bearing, m)
        };
        let (blind, _) = plan(None);
        assert!(blind.abs() < 0.2, "{blind}");
        let (known, m) = plan(Some(&prior));
        assert!(known.abs() > std::f32::consts::FRAC_PI_2, "{known}");
        let centres: Vec<[f32; 2]> = m.path.iter().map(|&c| m.map.centre(c)).collect();
        assert!(centres
            .iter()
            .any(|p| p[0] < -20.0 && p[0] > -30.0 && p[1].abs() < 3.0));
        assert!(!centres
            .iter()
            .any(|&p| prior.buildings.iter().any(|b| b.contains(p))));
    }
}
