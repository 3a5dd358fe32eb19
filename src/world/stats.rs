//! What a world is like, measured from its obstacles alone: footprint
//! coverage, built area (the union of the buildings' footprints), and how
//! close the stems of thickets and bays stand. `navbridge world` prints
//! these; docs/worlds.md quotes them.

use std::collections::HashMap;

use serde::Serialize;

use super::World;

/// Radius of the disc around each stem in which its neighbours are
/// counted, m.
const STEM_DISC_M: f32 = 8.0;

/// Measures of one world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WorldStats {
    /// Footprint area over ground area, overlaps counted twice.
    pub coverage: f32,
    /// Fraction of the ground under a building (cuboids, rows, blocks,
    /// U-blocks), each point counted once, on a raster of `raster_m` cells.
    pub built_area: f32,
    /// Raster cell side for `built_area`, m.
    pub raster_m: f32,
    /// Stems of thickets and bays.
    pub stand_stems: usize,
    /// Median over those stems of the stems within 8 m (itself included),
    /// per hectare: the density where trees stand. Edge stems see fewer
    /// neighbours, so this errs low.
    pub stems_per_ha: f32,
    /// Every trunk, post and pole (cylinders) per hectare of the world.
    pub cylinders_per_ha: f32,
}

impl WorldStats {
    /// Measures `world`.
    pub fn of(world: &World) -> Self {
        let area = world.area_m2();
        let stems: Vec<[f32; 2]> = world
            .obstacles()
            .iter()
            .filter(|o| o.family.is_stand() && o.shape.as_cylinder().is_some())
            .map(|o| [o.pose.translation.x, o.pose.translation.y])
            .collect();
        let cylinders = world
            .obstacles()
            .iter()
            .filter(|o| o.shape.as_cylinder().is_some())
            .count();
        let (built_area, raster_m) = built_fraction(world);
        WorldStats {
            coverage: world.coverage(),
            built_area,
            raster_m,
            stand_stems: stems.len(),
            stems_per_ha: median_local_density(&stems),
            cylinders_per_ha: cylinders as f32 / (area / 1.0e4),
        }
    }
}

/// The union of the buildings' footprints over the ground area, on a
/// raster of at most 2000 x 2000 cells (1 m on a 1 km² world), and the
/// cell side. A cell counts when its centre lies inside a footprint.
fn built_fraction(world: &World) -> (f32, f32) {
    let [hx, hy] = world.half_extent;
    let cell = (2.0 * hx.max(hy) / 2000.0).max(1.0);
    let (nx, ny) = (
        (2.0 * hx / cell).ceil() as usize,
        (2.0 * hy / cell).ceil() as usize,
    );
    let mut raster = vec![false; nx * ny];
    for o in world.obstacles() {
        let Some(h) = o.standing_building() else {
            continue;
        };
        let inv = o.pose.inverse();
        let i0 = (((o.aabb.mins.x + hx) / cell).floor().max(0.0)) as usize;
        let i1 = (((o.aabb.maxs.x + hx) / cell).ceil() as usize).min(nx);
        let j0 = (((o.aabb.mins.y + hy) / cell).floor().max(0.0)) as usize;
        let j1 = (((o.aabb.maxs.y + hy) / cell).ceil() as usize).min(ny);
        for i in i0..i1 {
            for j in j0..j1 {
                let p = nalgebra::Point3::new(
                    -hx + (i as f32 + 0.5) * cell,
                    -hy + (j as f32 + 0.5) * cell,
                    o.pose.translation.z,
                );
                let l = inv * p;
                if l.x.abs() <= h.x && l.y.abs() <= h.y {
                    raster[i * ny + j] = true;
                }
            }
        }
    }
    let built = raster.iter().filter(|&&b| b).count();
    (built as f32 / (nx * ny) as f32, cell)
}

/// The median over `stems` of the number of stems within [`STEM_DISC_M`],
/// per hectare (0 without stems). Hand-written: a hash of 8 m cells is all
/// the neighbour search this needs.
fn median_local_density(stems: &[[f32; 2]]) -> f32 {
    if stems.is_empty() {
        return 0.0;
    }
    let key = |p: &[f32; 2]| {
        (
            (p[0] / STEM_DISC_M).floor() as i32,
            (p[1] / STEM_DISC_M).floor() as i32,
        )
    };
    let mut cells: HashMap<(i32, i32), Vec<[f32; 2]>> = HashMap::new();
    for p in stems {
        cells.entry(key(p)).or_default().push(*p);
    }
    let r2 = STEM_DISC_M * STEM_DISC_M;
    let mut counts: Vec<usize> = stems
        .iter()
        .map(|p| {
            let (ci, cj) = key(p);
            let mut n = 0;
            for di in -1..=1 {
                for dj in -1..=1 {
                    if let Some(v) = cells.get(&(ci + di, cj + dj)) {
                        n += v
                            .iter()
                            .filter(|q| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) <= r2)
                            .count();
                    }
                }
            }
            n
        })
        .collect();
    counts.sort_unstable();
    let disc_ha = std::f32::consts::PI * r2 / 1.0e4;
    counts[counts.len() / 2] as f32 / disc_ha
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{FamilyKind, Obstacle};

    #[test]
    fn built_area_counts_overlaps_once_and_stems_their_neighbours() {
        let b = |x: f32| {
            Obstacle::cuboid_on_ground(x, 0.0, 0.0, [10.0, 10.0, 5.0], FamilyKind::Cuboid, 0)
        };
        // Two 20 x 20 m boxes overlapping by half: 600 m² of 10 000.
        let w = World::new("t", [50.0, 50.0], 100.0, vec![b(0.0), b(10.0)]);
        let s = WorldStats::of(&w);
        assert!((s.built_area - 0.06).abs() < 0.002, "{s:?}");
        assert!((s.coverage - 0.08).abs() < 1e-4, "{s:?}");
        // A 5 m lattice, 400 per ha: 9 stems in each inner 8 m disc.
        let mut stems = Vec::new();
        for i in -10..=10 {
            for j in -10..=10 {
                stems.push([i as f32 * 5.0, j as f32 * 5.0]);
            }
        }
        let d = median_local_density(&stems);
        assert!((350.0..=460.0).contains(&d), "{d}");
    }
}
