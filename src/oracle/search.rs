//! The search: A* on the lazily tested grid (the `pathfinding` crate),
//! then any-angle shortening of the cell path by the world's exact sweep
//! test, over a region around start and goal that grows when no path is
//! found.
//!
//! Why A* with shortening rather than Theta*: Theta* asks for a line of
//! sight to the parent at every relaxation, that is an exact sweep per
//! neighbour of every expanded cell (hundreds of thousands per mission);
//! the shortening pass asks a few per vertex of the final path (the two
//! were not compared here: docs/oracle.md). `pathfinding`'s A* needs no
//! parent access, Theta* would.

use nalgebra::Point3;
use pathfinding::directed::astar::astar;

use super::band::Band;
use super::grid::{Cell, Occupancy};
use super::OracleConfig;
use crate::world::{Scratch, World};

/// Longest piece of a segment given to one exact sweep, m: the sweep's
/// candidates are those of the piece's bounding box, so long diagonals are
/// cut up to stay local.
const PIECE_M: f32 = 8.0;

/// A planned path: start first, goal last, every segment clear of the
/// world for a ball of the inflated radius.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The vertices.
    pub points: Vec<Point3<f32>>,
    /// Which region found it (0 the first, the last the whole world).
    pub region: usize,
    /// Cells A* expanded in that region.
    pub expanded: usize,
    /// Side of the grid cells that found it, m (0 for a straight path).
    pub cell_m: f32,
    /// Grid columns tested by the world's exact test in that search.
    pub columns: usize,
}

impl Plan {
    /// Its length, m.
    pub fn length_m(&self) -> f32 {
        self.points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    }
}

/// Whether a ball of `radius` swept from `a` to `b` touches nothing.
pub(super) fn clear(
    world: &World,
    scratch: &mut Scratch,
    a: &Point3<f32>,
    b: &Point3<f32>,
    radius: f32,
) -> bool {
    let n = ((b - a).norm() / PIECE_M).ceil().max(1.0) as usize;
    (0..n).all(|i| {
        let p = a + (b - a) * (i as f32 / n as f32);
        let q = a + (b - a) * ((i + 1) as f32 / n as f32);
        world.sweep_sphere(&p, &q, radius, scratch).is_none()
    })
}

/// The shortest path the oracle finds from `start` to `goal` for a vehicle
/// of collision radius `radius_m` inside `band`; `None` when no region
/// holds one (the mission is not solvable at this resolution).
pub fn plan(
    world: &World,
    start: &Point3<f32>,
    goal: &Point3<f32>,
    band: Band,
    radius_m: f32,
    cfg: &OracleConfig,
) -> Option<Plan> {
    plan_in(world, start, goal, band, radius_m, cfg, cfg.regions)
}

/// [`plan`], trying only the first `tries` of its regions (the last
/// region, the whole world, only when `tries` reaches it).
pub(super) fn plan_in(
    world: &World,
    start: &Point3<f32>,
    goal: &Point3<f32>,
    band: Band,
    radius_m: f32,
    cfg: &OracleConfig,
    tries: usize,
) -> Option<Plan> {
    let inflated = radius_m + cfg.margin_m;
    let mut scratch = Scratch::default();
    if clear(world, &mut scratch, start, goal, inflated) {
        return Some(Plan {
            points: vec![*start, *goal],
            region: 0,
            expanded: 0,
            cell_m: 0.0,
            columns: 0,
        });
    }
    let whole = 2.0 * world.half_extent[0].max(world.half_extent[1]);
    // Coarse cells first (a fraction of the cells and expansions); the
    // fine grid only where the coarse one finds nothing in that region
    // (its larger inflation closes gaps the fine one keeps open).
    let cells: &[f32] = if cfg.coarse_cell_m > cfg.cell_m {
        &[cfg.coarse_cell_m, cfg.cell_m]
    } else {
        &[cfg.cell_m]
    };
    let mut margin = cfg.region_margin_m;
    for region in 0..cfg.regions.min(tries) {
        if region + 1 == cfg.regions || margin >= whole {
            margin = whole;
        }
        let lo = [start.x.min(goal.x) - margin, start.y.min(goal.y) - margin];
        let hi = [start.x.max(goal.x) + margin, start.y.max(goal.y) + margin];
        for &cell_m in cells {
            let occ = Occupancy::new(world, lo, hi, band, cell_m, inflated, cfg.max_cells);
            if let Some(mut p) = occ.and_then(|mut o| search(&mut o, start, goal, inflated)) {
                p.region = region;
                p.cell_m = cell_m;
                return Some(p);
            }
        }
        if margin >= whole {
            break;
        }
        margin *= 4.0;
    }
    None
}

/// A* between the cells next to start and goal, then shortening.
fn search(
    occ: &mut Occupancy<'_>,
    start: &Point3<f32>,
    goal: &Point3<f32>,
    inflated: f32,
) -> Option<Plan> {
    let from = entry(occ, start, inflated)?;
    let to = entry(occ, goal, inflated)?;
    let mut expanded = 0;
    let (cells, _) = astar(
        &from,
        |c| {
            expanded += 1;
            neighbours(occ, *c)
        },
        |c| octile(c, &to),
        |c| *c == to,
    )?;
    let mut points = Vec::with_capacity(cells.len() + 2);
    points.push(*start);
    points.extend(cells.iter().map(|&c| occ.centre(c)));
    points.push(*goal);
    let columns = occ.tested();
    let (world, scratch) = occ.world();
    Some(Plan {
        points: shorten(world, scratch, &points, inflated),
        region: 0,
        expanded,
        cell_m: 0.0,
        columns,
    })
}

/// Step costs in millimetres of one cell side: straight, face and space
/// diagonal (A* wants an ordered cost; the heuristic uses the same ones,
/// so it stays consistent).
const COST: [u32; 4] = [0, 1000, 1414, 1732];

fn neighbours(occ: &mut Occupancy<'_>, c: Cell) -> Vec<(Cell, u32)> {
    let mut out = Vec::with_capacity(26);
    for dx in -1..=1 {
        for dy in -1..=1 {
            for dz in -1..=1 {
                let axes = (dx != 0) as usize + (dy != 0) as usize + (dz != 0) as usize;
                let n = (c.0 + dx, c.1 + dy, c.2 + dz);
                if axes > 0 && occ.is_free(n) {
                    out.push((n, COST[axes]));
                }
            }
        }
    }
    out
}

/// The 26-neighbour distance between two cells (exact on an empty grid).
fn octile(a: &Cell, b: &Cell) -> u32 {
    let mut d = [
        (a.0 - b.0).unsigned_abs(),
        (a.1 - b.1).unsigned_abs(),
        (a.2 - b.2).unsigned_abs(),
    ];
    d.sort_unstable();
    let [small, mid, big] = d;
    (big - mid) * COST[1] + (mid - small) * COST[2] + small * COST[3]
}

/// The free cell nearest to `p` whose centre `p` reaches in a clear
/// straight line (start and goal lie off the grid's centres).
fn entry(occ: &mut Occupancy<'_>, p: &Point3<f32>, inflated: f32) -> Option<Cell> {
    let c = occ.nearest(p);
    let mut near: Vec<Cell> = (-2..=2)
        .flat_map(|dx| (-2..=2).flat_map(move |dy| (-2..=2).map(move |dz| (dx, dy, dz))))
        .map(|(dx, dy, dz)| (c.0 + dx, c.1 + dy, c.2 + dz))
        .collect();
    near.sort_by(|a, b| {
        let da = (occ.centre(*a) - p).norm_squared();
        let db = (occ.centre(*b) - p).norm_squared();
        da.total_cmp(&db)
    });
    near.into_iter().find(|&n| {
        if !occ.is_free(n) {
            return false;
        }
        let q = occ.centre(n);
        let (world, scratch) = occ.world();
        clear(world, scratch, p, &q, inflated)
    })
}

/// Any-angle shortening: from each kept vertex, the farthest later vertex
/// in clear sight (found by doubling, then bisection; each answer is
/// checked by the exact sweep, so every kept segment is clear).
fn shorten(
    world: &World,
    scratch: &mut Scratch,
    points: &[Point3<f32>],
    inflated: f32,
) -> Vec<Point3<f32>> {
    let last = points.len() - 1;
    let mut out = vec![points[0]];
    let mut i = 0;
    while i < last {
        let sees = |j: usize, s: &mut Scratch| clear(world, s, &points[i], &points[j], inflated);
        let (mut ok, mut step) = (i + 1, 1);
        let mut bad = None;
        while ok < last {
            let j = (i + 2 * step).min(last);
            if sees(j, scratch) {
                ok = j;
                step *= 2;
            } else {
                bad = Some(j);
                break;
            }
        }
        if let Some(mut hi) = bad {
            while hi - ok > 1 {
                let mid = (ok + hi) / 2;
                if sees(mid, scratch) {
                    ok = mid;
                } else {
                    hi = mid;
                }
            }
        }
        out.push(points[ok]);
        i = ok;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Env, EnvConfig};
    use crate::world::generate::Knobs;
    use crate::world::EnvKind;

    #[test]
    fn octile_is_exact_on_an_empty_grid() {
        assert_eq!(octile(&(0, 0, 0), &(3, 0, 0)), 3000);
        assert_eq!(octile(&(0, 0, 0), &(2, 2, 0)), 2 * 1414);
        assert_eq!(octile(&(0, 0, 0), &(3, 2, 1)), 1000 + 1414 + 1732);
    }

    /// Planned paths on the cluttered worlds pass the world's own swept
    /// test with the vehicle's radius, start at the start and end at the goal.
    #[test]
    fn planned_paths_are_clear_by_the_worlds_sweep() {
        let cfg = EnvConfig::default();
        let radius = cfg.vehicle.radius_m;
        let mut env = Env::paper(cfg, &[EnvKind::II, EnvKind::IV], Knobs::default()).unwrap();
        let mut scratch = Scratch::default();
        let mut bent = 0;
        for seed in 0..6 {
            let spec = env.draw(seed).unwrap();
            let band = Band::of(&env.scenarios()[spec.scenario]);
            let world = env.world();
            let p = plan(
                world,
                &spec.start,
                &spec.goal,
                band,
                radius,
                &OracleConfig::default(),
            )
            .expect("the oracle solves these missions");
            assert_eq!(p.points[0], spec.start);
            assert_eq!(*p.points.last().unwrap(), spec.goal);
            for w in p.points.windows(2) {
                assert!(world
                    .sweep_sphere(&w[0], &w[1], radius, &mut scratch)
                    .is_none());
                assert!(w[1].z >= band.lo - 1e-3 && w[1].z <= band.hi + 1e-3);
            }
            let straight = (spec.goal - spec.start).norm();
            assert!(p.length_m() >= straight - 1e-3);
            bent += usize::from(p.points.len() > 2);
        }
        assert!(bent > 0, "some missions need to go round something");
    }
}
