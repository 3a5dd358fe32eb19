//! The oracle: a planner that sees the whole map and proves a mission
//! solvable, and a path follower that flies its path with the same vehicle
//! and episode rules as every other controller (docs/oracle.md).
//!
//! The files: `band.rs` (the altitudes a path may use), `grid.rs` (the
//! lazily tested occupancy grid over a region), `search.rs` (A* on it and
//! the any-angle shortening), `follow.rs` (the path follower, a
//! [`crate::controller::Controller`]), `track.rs` (its closed-loop
//! tracker for a vehicle under realism).

mod band;
pub(crate) mod follow;
mod grid;
mod search;
mod track;

pub use band::Band;
pub use follow::Follower;
pub use search::{plan, Plan};

use serde::{Deserialize, Serialize};

/// How the oracle plans (docs/oracle.md says why these values).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OracleConfig {
    /// Side of the occupancy grid's cubic cells, m.
    pub cell_m: f32,
    /// Side of the cells of the coarse grid searched first in each region,
    /// m; the `cell_m` grid is searched only where it finds nothing. At or
    /// below `cell_m`: no coarse grid (the fine one alone, as before).
    pub coarse_cell_m: f32,
    /// Clearance kept beyond the vehicle's collision radius, m.
    pub margin_m: f32,
    /// Margin around the start-goal bounding box of the first region, m.
    pub region_margin_m: f32,
    /// Regions tried, each with four times the previous margin; the last
    /// one is the whole world.
    pub regions: usize,
    /// Most grid cells a region may have (bounds memory on huge worlds).
    pub max_cells: usize,
}

impl Default for OracleConfig {
    fn default() -> Self {
        OracleConfig {
            cell_m: 1.0,
            coarse_cell_m: 2.0,
            margin_m: 0.3,
            region_margin_m: 25.0,
            regions: 3,
            max_cells: 64_000_000,
        }
    }
}
