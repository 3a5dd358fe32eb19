//! A uniform 2D grid over the world's ground plane that lists, for each cell,
//! the obstacles whose bounding box overlaps it.
//!
//! Written by hand because the queries here are special: the beams are short
//! (10 m) and start from one point, and almost every obstacle stands on the
//! ground, so the candidates for a whole 35-beam scan are the obstacles of the
//! few cells around the vehicle. parry's generic `Bvh` answers the same
//! question with a tree walk per ray; the grid answers it once per scan
//! (see docs/benchmarks.md for the ratio). Exact shape tests stay with parry.

use parry3d::bounding_volume::Aabb;

/// Cells in compressed-row form: `items[starts[c]..starts[c + 1]]` are the
/// obstacle indices of cell `c`.
#[derive(Debug, Clone)]
pub struct Grid {
    min: [f32; 2],
    cell: f32,
    dims: [usize; 2],
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl Grid {
    /// Builds a grid of square cells of side `cell` covering `[min, max]`
    /// and files every AABB under each cell it overlaps.
    pub fn build(min: [f32; 2], max: [f32; 2], cell: f32, aabbs: &[Aabb]) -> Self {
        let dims = [
            (((max[0] - min[0]) / cell).ceil() as usize).max(1),
            (((max[1] - min[1]) / cell).ceil() as usize).max(1),
        ];
        let mut grid = Grid {
            min,
            cell,
            dims,
            starts: Vec::new(),
            items: Vec::new(),
        };
        let ncells = dims[0] * dims[1];
        let mut counts = vec![0u32; ncells + 1];
        for aabb in aabbs {
            grid.for_cells(aabb.mins.x, aabb.mins.y, aabb.maxs.x, aabb.maxs.y, |c| {
                counts[c] += 1
            });
        }
        let mut starts = vec![0u32; ncells + 1];
        for c in 0..ncells {
            starts[c + 1] = starts[c] + counts[c];
        }
        let mut fill = starts.clone();
        let mut items = vec![0u32; starts[ncells] as usize];
        for (i, aabb) in aabbs.iter().enumerate() {
            grid.for_cells(aabb.mins.x, aabb.mins.y, aabb.maxs.x, aabb.maxs.y, |c| {
                items[fill[c] as usize] = i as u32;
                fill[c] += 1;
            });
        }
        grid.starts = starts;
        grid.items = items;
        grid
    }

    fn cell_range(&self, lo: f32, hi: f32, axis: usize) -> (usize, usize) {
        let n = self.dims[axis] as isize;
        let a = ((lo - self.min[axis]) / self.cell).floor() as isize;
        let b = ((hi - self.min[axis]) / self.cell).floor() as isize;
        (a.clamp(0, n - 1) as usize, b.clamp(0, n - 1) as usize)
    }

    fn for_cells(&self, x0: f32, y0: f32, x1: f32, y1: f32, mut f: impl FnMut(usize)) {
        let (i0, i1) = self.cell_range(x0, x1, 0);
        let (j0, j1) = self.cell_range(y0, y1, 1);
        for i in i0..=i1 {
            for j in j0..=j1 {
                f(i * self.dims[1] + j);
            }
        }
    }

    /// Appends to `out` the indices of every obstacle filed in a cell that
    /// overlaps the rectangle `[x0, x1] x [y0, y1]`, sorted and without
    /// repeats.
    pub fn query_rect(&self, x0: f32, y0: f32, x1: f32, y1: f32, out: &mut Vec<u32>) {
        let start = out.len();
        self.for_cells(x0, y0, x1, y1, |c| {
            let (a, b) = (self.starts[c] as usize, self.starts[c + 1] as usize);
            out.extend_from_slice(&self.items[a..b]);
        });
        out[start..].sort_unstable();
        let mut w = start;
        for r in start..out.len() {
            if w == start || out[r] != out[w - 1] {
                out[w] = out[r];
                w += 1;
            }
        }
        out.truncate(w);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn query_finds_overlapping_boxes_once() {
        let boxes = vec![
            Aabb::new(Point3::new(1.0, 1.0, 0.0), Point3::new(2.0, 2.0, 5.0)),
            Aabb::new(Point3::new(-30.0, -5.0, 0.0), Point3::new(30.0, 5.0, 5.0)),
            Aabb::new(Point3::new(40.0, 40.0, 0.0), Point3::new(41.0, 41.0, 5.0)),
        ];
        let g = Grid::build([-50.0, -50.0], [50.0, 50.0], 10.0, &boxes);
        let mut out = Vec::new();
        g.query_rect(-5.0, -5.0, 5.0, 5.0, &mut out);
        assert_eq!(out, vec![0, 1]);
        out.clear();
        g.query_rect(35.0, 35.0, 45.0, 45.0, &mut out);
        assert_eq!(out, vec![2]);
    }
}
