//! The oracle's planner as it was at main 6c12fab (src/oracle/grid.rs and
//! search.rs, copied verbatim but for paths and names), kept here as the
//! baseline the timing harness runs side by side with today's planner.
#![allow(dead_code)]

use nalgebra::Point3;

use navbridge::oracle::{Band, OracleConfig};
use navbridge::world::{Scratch, World};

/// A cell's integer coordinates.
pub type Cell = (i32, i32, i32);

/// The region's grid and its cache of answers.
pub struct Occupancy<'w> {
    world: &'w World,
    origin: Point3<f32>,
    cell_m: f32,
    dims: [i32; 3],
    probe_m: f32,
    /// Per cell: 0 untested, 1 free, 2 blocked.
    state: Vec<u8>,
    scratch: Scratch,
}

impl<'w> Occupancy<'w> {
    /// The grid over `[lo, hi]` horizontally and the band vertically, for a
    /// ball of `radius_m`; `None` if it would have more than `max_cells`.
    pub fn new(
        world: &'w World,
        lo: [f32; 2],
        hi: [f32; 2],
        band: Band,
        cell_m: f32,
        radius_m: f32,
        max_cells: usize,
    ) -> Option<Self> {
        let probe_m = radius_m + cell_m * 3f32.sqrt() / 2.0;
        let lo = [
            lo[0].max(-world.half_extent[0] + probe_m),
            lo[1].max(-world.half_extent[1] + probe_m),
        ];
        let hi = [
            hi[0].min(world.half_extent[0] - probe_m),
            hi[1].min(world.half_extent[1] - probe_m),
        ];
        let n = |a: f32, b: f32| ((b - a) / cell_m).floor() as i32 + 1;
        let dims = [n(lo[0], hi[0]), n(lo[1], hi[1]), n(band.lo, band.hi)];
        let cells = dims.iter().map(|&d| d.max(0) as usize).product::<usize>();
        if dims.iter().any(|&d| d <= 0) || cells > max_cells {
            return None;
        }
        Some(Occupancy {
            world,
            origin: Point3::new(lo[0], lo[1], band.lo),
            cell_m,
            dims,
            probe_m,
            state: vec![0; cells],
            scratch: Scratch::default(),
        })
    }

    /// The centre of a cell.
    pub fn centre(&self, c: Cell) -> Point3<f32> {
        let s = self.cell_m;
        self.origin + nalgebra::Vector3::new(c.0 as f32 * s, c.1 as f32 * s, c.2 as f32 * s)
    }

    /// The cell whose centre is nearest to `p` (clamped into the grid).
    pub fn nearest(&self, p: &Point3<f32>) -> Cell {
        let f = |v: f32, o: f32, d: i32| (((v - o) / self.cell_m).round() as i32).clamp(0, d - 1);
        (
            f(p.x, self.origin.x, self.dims[0]),
            f(p.y, self.origin.y, self.dims[1]),
            f(p.z, self.origin.z, self.dims[2]),
        )
    }

    /// Whether a cell lies in the grid and is free (tested once, then cached).
    pub fn is_free(&mut self, c: Cell) -> bool {
        let [nx, ny, nz] = self.dims;
        if c.0 < 0 || c.1 < 0 || c.2 < 0 || c.0 >= nx || c.1 >= ny || c.2 >= nz {
            return false;
        }
        let i = ((c.0 * ny + c.1) * nz + c.2) as usize;
        if self.state[i] == 0 {
            let p = self.centre(c);
            let free = self
                .world
                .sphere_is_free(&p, self.probe_m, &mut self.scratch);
            self.state[i] = if free { 1 } else { 2 };
        }
        self.state[i] == 1
    }

    /// The world and a scratch buffer for the exact tests of the caller.
    pub fn world(&mut self) -> (&World, &mut Scratch) {
        (self.world, &mut self.scratch)
    }
}

use pathfinding::directed::astar::astar;

/// Longest piece of a segment given to one exact sweep, m: the sweep's
/// candidates are those of the piece's bounding box, so long diagonals are
/// cut up to stay local.
const PIECE_M: f32 = 8.0;

/// A planned path: start first, goal last, every segment clear of the
/// world for a ball of the inflated radius.
pub struct LegacyPlan {
    /// The vertices.
    pub points: Vec<Point3<f32>>,
    /// Which region found it (0 the first, the last the whole world).
    pub region: usize,
    /// Cells A* expanded in that region.
    pub expanded: usize,
}

impl LegacyPlan {
    /// Its length, m.
    pub fn length_m(&self) -> f32 {
        self.points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    }
}

/// Whether a ball of `radius` swept from `a` to `b` touches nothing.
pub fn clear(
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
) -> Option<LegacyPlan> {
    let inflated = radius_m + cfg.margin_m;
    let mut scratch = Scratch::default();
    if clear(world, &mut scratch, start, goal, inflated) {
        return Some(LegacyPlan {
            points: vec![*start, *goal],
            region: 0,
            expanded: 0,
        });
    }
    let whole = 2.0 * world.half_extent[0].max(world.half_extent[1]);
    let mut margin = cfg.region_margin_m;
    for region in 0..cfg.regions {
        if region + 1 == cfg.regions || margin >= whole {
            margin = whole;
        }
        let lo = [start.x.min(goal.x) - margin, start.y.min(goal.y) - margin];
        let hi = [start.x.max(goal.x) + margin, start.y.max(goal.y) + margin];
        let occ = Occupancy::new(world, lo, hi, band, cfg.cell_m, inflated, cfg.max_cells);
        if let Some(mut p) = occ.and_then(|mut o| search(&mut o, start, goal, inflated)) {
            p.region = region;
            return Some(p);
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
) -> Option<LegacyPlan> {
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
    let (world, scratch) = occ.world();
    Some(LegacyPlan {
        points: shorten(world, scratch, &points, inflated),
        region: 0,
        expanded,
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
