//! The occupancy grid the search runs on: cubic cells over a region of the
//! flight band, each free when a ball of the inflated radius plus half the
//! cell's diagonal around its centre is free by the world's exact test
//! ([`World::sphere_is_free`]). With that inflation the straight step
//! between two free neighbours (at most one diagonal long) is clear for a
//! ball of the inflated radius, so every grid path is flyable.
//!
//! Cells are tested lazily, a column at a time, the first time the search
//! asks about one of its cells, and cached: a search touches a thin tube
//! around the path, not the whole region.

use nalgebra::Point3;

use super::band::Band;
use crate::world::{Scratch, World};

/// A cell's integer coordinates.
pub(super) type Cell = (i32, i32, i32);

/// The region's grid and its cache of answers.
pub(super) struct Occupancy<'w> {
    world: &'w World,
    origin: Point3<f32>,
    cell_m: f32,
    dims: [i32; 3],
    probe_m: f32,
    /// Per cell: 0 untested, 1 free, 2 blocked.
    state: Vec<u8>,
    scratch: Scratch,
    /// One column's answers (a reused buffer).
    column: Vec<bool>,
    tested: usize,
}

impl<'w> Occupancy<'w> {
    /// The grid over `[lo, hi]` horizontally and the band vertically, for a
    /// ball of `radius_m`; `None` if it would have more than `max_cells`.
    pub(super) fn new(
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
            column: Vec::new(),
            tested: 0,
        })
    }

    /// The centre of a cell.
    pub(super) fn centre(&self, c: Cell) -> Point3<f32> {
        let s = self.cell_m;
        self.origin + nalgebra::Vector3::new(c.0 as f32 * s, c.1 as f32 * s, c.2 as f32 * s)
    }

    /// The cell whose centre is nearest to `p` (clamped into the grid).
    pub(super) fn nearest(&self, p: &Point3<f32>) -> Cell {
        let f = |v: f32, o: f32, d: i32| (((v - o) / self.cell_m).round() as i32).clamp(0, d - 1);
        (
            f(p.x, self.origin.x, self.dims[0]),
            f(p.y, self.origin.y, self.dims[1]),
            f(p.z, self.origin.z, self.dims[2]),
        )
    }

    /// Whether a cell lies in the grid and is free. The first question
    /// about a cell tests its whole column ([`World::column_is_free`]: one
    /// candidate lookup for every layer), then the answers are cached.
    pub(super) fn is_free(&mut self, c: Cell) -> bool {
        let [nx, ny, nz] = self.dims;
        if c.0 < 0 || c.1 < 0 || c.2 < 0 || c.0 >= nx || c.1 >= ny || c.2 >= nz {
            return false;
        }
        let column = ((c.0 * ny + c.1) * nz) as usize;
        if self.state[column + c.2 as usize] == 0 {
            let p = self.centre((c.0, c.1, 0));
            self.column.clear();
            self.world.column_is_free(
                p.x,
                p.y,
                p.z,
                self.cell_m,
                nz as usize,
                self.probe_m,
                &mut self.scratch,
                &mut self.column,
            );
            for (k, &free) in self.column.iter().enumerate() {
                self.state[column + k] = if free { 1 } else { 2 };
            }
            self.tested += 1;
        }
        self.state[column + c.2 as usize] == 1
    }

    /// Columns tested so far.
    pub(super) fn tested(&self) -> usize {
        self.tested
    }

    /// The world and a scratch buffer for the exact tests of the caller.
    pub(super) fn world(&mut self) -> (&World, &mut Scratch) {
        (self.world, &mut self.scratch)
    }
}
