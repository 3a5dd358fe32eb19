//! Aligning a map of the buildings to the walls the ranges hit. A real
//! map sits metres off the vehicle's frame; 5 m off, a prior wall lies
//! across the gate the vehicle must take (docs/prior-map.md, "A wrong
//! map"). Each distinct cell a beam hits votes for every shift of the map
//! within [`MAX_SHIFT_M`] that puts a footprint's edge there, and against
//! one that puts it deep inside a building (a beam cannot see in); the
//! mapper moves its prior to the winning shift once it wins clearly
//! ([`Aligner::better_shift`]). The votes are kept per shift and added as
//! the hits come, so a step costs one pass over the shifts per new cell.

use std::collections::HashSet;

use super::PriorMap;

/// The largest correction looked for, m (either axis).
pub const MAX_SHIFT_M: i32 = 7;
/// Distinct hit cells needed before any correction.
const MIN_HITS: usize = 40;
/// How many more votes than the current shift a new one needs, as a
/// fraction of the hits on an edge that it explains (and at least
/// [`MIN_LEAD`]).
const LEAD_FRACTION: f32 = 0.25;
/// The least lead of a new shift, votes.
const MIN_LEAD: i32 = 12;
/// A hit this deep inside a shifted footprint costs this many votes.
const INSIDE_PENALTY: i32 = 2;

/// What a cell of the prior's raster is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// Nothing of a building within a cell.
    Open,
    /// Within a cell of a footprint's edge.
    Edge,
    /// Two cells or more inside a footprint.
    Deep,
}

/// The prior's footprints on a 1 m raster, and the votes of the hits.
#[derive(Debug, Clone)]
pub struct Aligner {
    /// The raster's first cell, m.
    origin: [i32; 2],
    dims: [i32; 2],
    kind: Vec<Kind>,
    hits: HashSet<[i32; 2]>,
    /// Votes per shift, row-major over `[-MAX_SHIFT_M, MAX_SHIFT_M]²`.
    votes: Vec<i32>,
    /// Hits on an edge per shift.
    on_edge: Vec<i32>,
}

impl Aligner {
    /// The raster of `prior` (metres in the vehicle's frame, 1 m cells)
    /// over the box `area` (`[[n_lo, e_lo], [n_hi, e_hi]]`: where the
    /// flight's hits can land), or over all of it.
    pub fn new(prior: &PriorMap, area: Option<[[f32; 2]; 2]>) -> Self {
        let pad = MAX_SHIFT_M + 3;
        let (mut lo, mut hi) = ([i32::MAX; 2], [i32::MIN; 2]);
        for b in &prior.buildings {
            let [l, h] = b.bounds();
            for k in 0..2 {
                lo[k] = lo[k].min(l[k].floor() as i32 - pad);
                hi[k] = hi[k].max(h[k].ceil() as i32 + pad);
            }
        }
        if let Some([l, h]) = area {
            for k in 0..2 {
                lo[k] = lo[k].max(l[k].floor() as i32 - pad);
                hi[k] = hi[k].min(h[k].ceil() as i32 + pad);
            }
        }
        if lo[0] > hi[0] || lo[1] > hi[1] {
            (lo, hi) = ([0; 2], [0; 2]);
        }
        let dims = [hi[0] - lo[0] + 1, hi[1] - lo[1] + 1];
        let mut inside = vec![false; (dims[0] * dims[1]) as usize];
        for b in &prior.buildings {
            let [l, h] = b.bounds();
            let (i0, i1) = (
                (l[0].floor() as i32).max(lo[0]),
                (h[0].ceil() as i32).min(hi[0]),
            );
            let (j0, j1) = (
                (l[1].floor() as i32).max(lo[1]),
                (h[1].ceil() as i32).min(hi[1]),
            );
            for i in i0..=i1 {
                for j in j0..=j1 {
                    if b.contains([i as f32, j as f32]) {
                        inside[((i - lo[0]) * dims[1] + (j - lo[1])) as usize] = true;
                    }
                }
            }
        }
        let (near, deep) = (dilate(&inside, dims, 1), erode(&inside, dims, 2));
        let walled = erode(&inside, dims, 1);
        let kind = (0..inside.len())
            .map(|k| match (deep[k], near[k] && !walled[k]) {
                (true, _) => Kind::Deep,
                (false, true) => Kind::Edge,
                _ => Kind::Open,
            })
            .collect();
        let n = (2 * MAX_SHIFT_M + 1).pow(2) as usize;
        Aligner {
            origin: lo,
            dims,
            kind,
            hits: HashSet::new(),
            votes: vec![0; n],
            on_edge: vec![0; n],
        }
    }

    fn kind_at(&self, c: [i32; 2]) -> Kind {
        let (i, j) = (c[0] - self.origin[0], c[1] - self.origin[1]);
        if (0..self.dims[0]).contains(&i) && (0..self.dims[1]).contains(&j) {
            self.kind[(i * self.dims[1] + j) as usize]
        } else {
            Kind::Open
        }
    }

    /// A beam's hit at `p` (m, the vehicle's frame) near the flight
    /// altitude: a vote for each shift that puts an edge there.
    pub fn add_hit(&mut self, p: [f32; 2]) {
        let c = [p[0].round() as i32, p[1].round() as i32];
        if !self.hits.insert(c) {
            return;
        }
        for (k, s) in shifts().enumerate() {
            // The map moved by `s`: the hit is where the map's `c - s` was.
            match self.kind_at([c[0] - s[0], c[1] - s[1]]) {
                Kind::Edge => {
                    self.votes[k] += 1;
                    self.on_edge[k] += 1;
                }
                Kind::Deep => self.votes[k] -= INSIDE_PENALTY,
                Kind::Open => {}
            }
        }
    }

    /// The shift (m, north and east) that the hits favour clearly over
    /// `current`, if one does: the most votes, the smaller shift on a tie.
    pub fn better_shift(&self, current: [i32; 2]) -> Option<[i32; 2]> {
        if self.hits.len() < MIN_HITS {
            return None;
        }
        let index = |s: [i32; 2]| {
            let w = 2 * MAX_SHIFT_M + 1;
            ((s[0] + MAX_SHIFT_M) * w + (s[1] + MAX_SHIFT_M)) as usize
        };
        let (best, s) = shifts()
            .enumerate()
            .max_by_key(|&(k, s)| (self.votes[k], -(s[0].abs() + s[1].abs())))?;
        let lead = self.votes[best] - self.votes[index(current)];
        let needed = MIN_LEAD.max((LEAD_FRACTION * self.on_edge[best] as f32).ceil() as i32);
        (s != current && lead >= needed).then_some(s)
    }
}

/// Whether any cell within `r` (either axis) is set: two passes of a
/// `2r + 1` window, along the rows and then the columns.
fn dilate(cells: &[bool], dims: [i32; 2], r: i32) -> Vec<bool> {
    window(
        &window(cells, dims, r, [0, 1], false),
        dims,
        r,
        [1, 0],
        false,
    )
}

/// Whether every cell within `r` is set (off the raster counts as unset).
fn erode(cells: &[bool], dims: [i32; 2], r: i32) -> Vec<bool> {
    window(&window(cells, dims, r, [0, 1], true), dims, r, [1, 0], true)
}

/// One pass along `step` (`[0, 1]` the rows, `[1, 0]` the columns):
/// whether each cell's `2r + 1` neighbours along it are all set (`all`)
/// or any set, by a running count of the set cells in the window.
fn window(cells: &[bool], dims: [i32; 2], r: i32, step: [i32; 2], all: bool) -> Vec<bool> {
    let (lines, len) = if step[1] == 1 {
        (dims[0], dims[1])
    } else {
        (dims[1], dims[0])
    };
    let index = |line: i32, k: i32| {
        let (i, j) = if step[1] == 1 { (line, k) } else { (k, line) };
        (i * dims[1] + j) as usize
    };
    let mut out = vec![false; cells.len()];
    for line in 0..lines {
        let set = |k: i32| i32::from((0..len).contains(&k) && cells[index(line, k)]);
        let mut count: i32 = (-r..=r).map(set).sum();
        for k in 0..len {
            out[index(line, k)] = if all { count == 2 * r + 1 } else { count > 0 };
            count += set(k + r + 1) - set(k - r);
        }
    }
    out
}

/// Every shift looked at, row-major.
fn shifts() -> impl Iterator<Item = [i32; 2]> {
    (-MAX_SHIFT_M..=MAX_SHIFT_M).flat_map(|i| (-MAX_SHIFT_M..=MAX_SHIFT_M).map(move |j| [i, j]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prior::tests::courtyard;

    /// The hits a ring of beams would make on the courtyard's walls from
    /// inside it, the world being the map moved by `offset`.
    fn hits_inside(offset: [f32; 2]) -> Vec<[f32; 2]> {
        let walls = courtyard();
        let mut out = Vec::new();
        for k in 0..360 {
            let a = (k as f32).to_radians();
            for r in (1..200).map(|r| r as f32 * 0.25) {
                let p = [r * a.cos(), r * a.sin()];
                if walls
                    .buildings
                    .iter()
                    .any(|b| b.contains([p[0] - offset[0], p[1] - offset[1]]))
                {
                    out.push(p);
                    break;
                }
            }
        }
        out
    }

    #[test]
    fn the_walls_seen_find_how_far_the_map_is_off() {
        let mut aligner = Aligner::new(&courtyard(), None);
        for p in hits_inside([3.0, -4.0]) {
            aligner.add_hit(p);
        }
        // To the metre: the edge band is two cells wide.
        let s = aligner.better_shift([0, 0]).expect("a correction");
        assert!((s[0] - 3).abs() <= 1 && (s[1] + 4).abs() <= 1, "{s:?}");
        assert_eq!(aligner.better_shift(s), None, "already there");
        assert_eq!(
            aligner.better_shift([3, -4]),
            None,
            "a metre off is as good"
        );
    }

    #[test]
    fn an_exact_map_stays_where_it_is() {
        let mut aligner = Aligner::new(&courtyard(), Some([[-100.0, -100.0], [100.0, 100.0]]));
        for p in hits_inside([0.0, 0.0]) {
            aligner.add_hit(p);
        }
        assert_eq!(aligner.better_shift([0, 0]), None);
        // Too few hits say nothing.
        let mut few = Aligner::new(&courtyard(), None);
        for p in hits_inside([3.0, -4.0]).into_iter().take(20) {
            few.add_hit(p);
        }
        assert_eq!(few.better_shift([0, 0]), None);
    }
}
