//! The static 3D world: obstacles above a ground plane, under a ceiling,
//! inside a rectangular boundary; and the two geometric questions everything
//! else asks of it: how far does a beam reach, and does a sphere swept along a
//! step touch anything.
//!
//! Frame: x north, y east, z altitude above ground (m). The boundary is
//! `[-half_x, half_x] x [-half_y, half_y]`, the ground `z = 0`, the ceiling
//! `z = ceiling`. A world is immutable once built and shared by reference.
//!
//! The files: `obstacle.rs` (the shapes), `cull.rs` (cheap tests that skip
//! exact ones), `exact.rs` (closed-form footprint tests), `ray.rs` (thin beams), `beam.rs` (beams with a footprint),
//! `sweep.rs` (swept-sphere collision), `grid.rs` (the index they share),
//! `generate.rs` and `scenario.rs` (what to build and how), `stats.rs`
//! (what a world is like: coverage, built area, stem density).

mod beam;
mod cull;
mod exact;
pub mod generate;
mod grid;
mod obstacle;
mod ray;
pub mod scenario;
pub mod stats;
mod sweep;

pub use generate::generate;
pub use obstacle::Obstacle;
pub use ray::BvhIndex;
pub use scenario::{EnvKind, FamilyKind, FamilySpec, MissionSpec, Scenario};
pub use stats::WorldStats;
pub use sweep::Contact;

use cull::{cull_of, Candidate, Cull};
use grid::Grid;
use nalgebra::Point3;
use parry3d::bounding_volume::Aabb;

/// Side of the grid cells (m). Beams are 10 m long, so a scan's candidates
/// come from at most 3 x 3 cells.
const GRID_CELL_M: f32 = 10.0;

/// Reusable buffers for queries, so that hot loops do not allocate.
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    candidates: Vec<u32>,
    beams: Vec<Candidate>,
    /// Per footprint candidate: its closed form and local origin.
    locals: Vec<beam::Local>,
    /// One footprint beam's candidates: box entry and index in `beams`.
    order: Vec<(f32, u32)>,
}

/// The static world: its frame, its obstacles and the index over them.
pub struct World {
    /// Human name ("ENV-IV", or the scenario's name).
    pub name: String,
    /// Half the extent along x (north) and y (east), m.
    pub half_extent: [f32; 2],
    /// Ceiling altitude, m.
    pub ceiling: f32,
    /// Top of the operating band, m above ground (the scenario's
    /// `mission.ceiling_agl_m`): an invisible fence, not a surface, so
    /// beams do not see it; `crate::env::fence_contact` enforces it.
    fence: Option<f32>,
    obstacles: Vec<Obstacle>,
    grid: Grid,
    /// Per obstacle: its culling stand-in.
    culls: Vec<Cull>,
    /// Whether footprint scans take parry's path (the reference) instead
    /// of the closed forms; see [`World::with_parry_footprint`].
    parry_footprint: bool,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("name", &self.name)
            .field("half_extent", &self.half_extent)
            .field("ceiling", &self.ceiling)
            .field("obstacles", &self.obstacles.len())
            .finish()
    }
}

impl World {
    /// Builds a world from its obstacles. Bounds are centred on the origin.
    pub fn new(
        name: impl Into<String>,
        half_extent: [f32; 2],
        ceiling: f32,
        obstacles: Vec<Obstacle>,
    ) -> Self {
        let aabbs: Vec<Aabb> = obstacles.iter().map(|o| o.aabb).collect();
        let grid = Grid::build(
            [-half_extent[0], -half_extent[1]],
            [half_extent[0], half_extent[1]],
            GRID_CELL_M,
            &aabbs,
        );
        let culls = obstacles
            .iter()
            .map(|o| cull_of(&o.shape, &o.pose))
            .collect();
        World {
            name: name.into(),
            half_extent,
            ceiling,
            fence: None,
            obstacles,
            grid,
            culls,
            parry_footprint: false,
        }
    }

    /// The same world, but its footprint scans (and so `Env::step` in it)
    /// take parry's path, [`World::scan_footprint_parry`]: the old
    /// implementation, kept so that benchmarks and comparisons can run both
    /// on one world in one process.
    pub fn with_parry_footprint(mut self) -> Self {
        self.parry_footprint = true;
        self
    }

    /// The same world with an operating band's top at `top` m above
    /// ground (`None`: none).
    pub fn with_fence(mut self, top: Option<f32>) -> Self {
        self.fence = top;
        self
    }

    /// The top of the operating band, if the scenario sets one.
    pub fn fence(&self) -> Option<f32> {
        self.fence
    }

    /// The highest altitude a vehicle may fly at: the operating band's top
    /// where there is one, else the world's ceiling (what layout 3's
    /// headroom is measured to).
    pub fn operating_ceiling(&self) -> f32 {
        self.fence.unwrap_or(self.ceiling)
    }

    /// An empty world (no obstacles) of the given size: for tests and demos.
    pub fn empty(half_extent: [f32; 2], ceiling: f32) -> Self {
        World::new("empty", half_extent, ceiling, Vec::new())
    }

    /// The obstacles, in the order whose index [`Contact::Obstacle`] names.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// Ground area inside the boundary, m².
    pub fn area_m2(&self) -> f32 {
        4.0 * self.half_extent[0] * self.half_extent[1]
    }

    /// Fraction of the ground area covered by obstacle footprints (overlaps
    /// counted twice, so an upper bound).
    pub fn coverage(&self) -> f32 {
        self.obstacles
            .iter()
            .map(Obstacle::footprint_m2)
            .sum::<f32>()
            / self.area_m2()
    }

    /// Whether `p` lies inside the boundary, above the ground and under the
    /// ceiling.
    pub fn in_bounds(&self, p: &Point3<f32>) -> bool {
        p.x.abs() <= self.half_extent[0]
            && p.y.abs() <= self.half_extent[1]
            && p.z >= 0.0
            && p.z <= self.ceiling
    }
}
