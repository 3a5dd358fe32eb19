//! The thin-ray paths: one beam through the grid (`cast_ray`), a whole scan
//! from one origin with one grid query (`scan`, what the sensor uses), every
//! obstacle tried (`cast_ray_brute_force`, the reference), and parry's `Bvh`
//! ([`BvhIndex`], built only by the benchmarks and cross-checks that compare
//! against it). Beams with a footprint are in `beam.rs`.

use nalgebra::{Point3, Vector3};
use parry3d::bounding_volume::Aabb;
use parry3d::partitioning::{Bvh, BvhBuildStrategy};
use parry3d::query::Ray;

use super::cull::{inv, ray_aabb, Candidate};
use super::{Scratch, World};

impl World {
    /// Distance along a unit `dir` from `origin` to the ground, ceiling or
    /// boundary, if within `max`.
    pub(super) fn cast_ray_frame(
        &self,
        origin: &Point3<f32>,
        dir: &Vector3<f32>,
        max: f32,
    ) -> Option<f32> {
        if !self.in_bounds(origin) {
            return Some(0.0);
        }
        let best = self.frame_exit(origin, dir);
        (best <= max).then_some(best)
    }

    /// Distance along `dir` from `origin`, which lies inside the frame, to
    /// the plane of the frame the ray leaves through (infinite for a zero
    /// direction). On each axis only the plane the ray heads towards counts.
    #[inline]
    pub(super) fn frame_exit(&self, origin: &Point3<f32>, dir: &Vector3<f32>) -> f32 {
        #[inline]
        fn exit(o: f32, d: f32, lo: f32, hi: f32) -> f32 {
            if d > 0.0 {
                (hi - o) / d
            } else if d < 0.0 {
                (lo - o) / d
            } else {
                f32::INFINITY
            }
        }
        let [hx, hy] = self.half_extent;
        exit(origin.z, dir.z, 0.0, self.ceiling)
            .min(exit(origin.x, dir.x, -hx, hx))
            .min(exit(origin.y, dir.y, -hy, hy))
    }

    /// Range along one thin beam against the gathered candidates; `frame`
    /// is the range to the frame (or `max`).
    #[inline]
    fn cast_ray_candidates(
        &self,
        origin: &Point3<f32>,
        dir: &Vector3<f32>,
        frame: f32,
        candidates: &[Candidate],
    ) -> f32 {
        let inv_d = Vector3::new(inv(dir.x), inv(dir.y), inv(dir.z));
        let ray = Ray::new(*origin, *dir);
        let mut best = frame;
        // In index order with the bound shrinking as hits come: parry's
        // answers carry a tolerance, so the order is part of the answer.
        for c in candidates {
            if let Some(t_box) = ray_aabb(origin, &inv_d, &c.aabb, best) {
                let o = &self.obstacles[c.index as usize];
                if t_box < best && c.may_touch(o, &ray, best, 0.0, true) {
                    if let Some(t) = o.shape.cast_ray(&o.pose, &ray, best, true) {
                        best = best.min(t);
                    }
                }
            }
        }
        best
    }

    /// Range along the unit vector `dir` from `origin` to the first surface
    /// (obstacle, ground, ceiling or boundary), or `max` when nothing is
    /// within `max`. Uses the grid.
    pub fn cast_ray(
        &self,
        origin: &Point3<f32>,
        dir: &Vector3<f32>,
        max: f32,
        scratch: &mut Scratch,
    ) -> f32 {
        let frame = self.cast_ray_frame(origin, dir, max).unwrap_or(max);
        scratch.candidates.clear();
        let end = origin + dir * max;
        self.grid.query_rect(
            origin.x.min(end.x),
            origin.y.min(end.y),
            origin.x.max(end.x),
            origin.y.max(end.y),
            &mut scratch.candidates,
        );
        self.gather_beam_candidates(origin, max, 0.0, scratch);
        self.cast_ray_candidates(origin, dir, frame, &scratch.beams)
    }

    /// Ranges along every unit vector of `dirs` from one `origin`, written to
    /// `out` (same length); `max` where nothing is within `max`. The grid is
    /// queried once for the whole scan, and only the obstacles whose box
    /// comes within `max` of the origin are tried.
    pub fn scan(
        &self,
        origin: &Point3<f32>,
        dirs: &[Vector3<f32>],
        max: f32,
        out: &mut [f32],
        scratch: &mut Scratch,
    ) {
        assert_eq!(dirs.len(), out.len(), "one output per beam");
        if !self.in_bounds(origin) {
            out.fill(0.0);
            return;
        }
        scratch.candidates.clear();
        self.grid.query_rect(
            origin.x - max,
            origin.y - max,
            origin.x + max,
            origin.y + max,
            &mut scratch.candidates,
        );
        self.gather_beam_candidates(origin, max, 0.0, scratch);
        for (dir, r) in dirs.iter().zip(out.iter_mut()) {
            let frame = self.frame_exit(origin, dir);
            let frame = if frame <= max { frame } else { max };
            *r = self.cast_ray_candidates(origin, dir, frame, &scratch.beams);
        }
    }

    /// The same answer as [`World::cast_ray`] from every obstacle, no index:
    /// the reference that tests and benchmarks compare the grid against.
    pub fn cast_ray_brute_force(&self, origin: &Point3<f32>, dir: &Vector3<f32>, max: f32) -> f32 {
        let ray = Ray::new(*origin, *dir);
        let mut best = self.cast_ray_frame(origin, dir, max).unwrap_or(max);
        for o in &self.obstacles {
            if let Some(t) = o.shape.cast_ray(&o.pose, &ray, best, true) {
                best = best.min(t);
            }
        }
        best
    }
}

/// parry's `Bvh` over a world's obstacles: a second, independent index for
/// benchmarks and cross-checks of the grid paths. Built on demand, since
/// nothing that flies uses it.
pub struct BvhIndex<'w> {
    world: &'w World,
    bvh: Bvh,
}

impl<'w> BvhIndex<'w> {
    /// Builds the tree over the obstacles' boxes.
    pub fn new(world: &'w World) -> Self {
        let aabbs: Vec<Aabb> = world.obstacles.iter().map(|o| o.aabb).collect();
        let bvh = Bvh::from_leaves(BvhBuildStrategy::default(), &aabbs);
        BvhIndex { world, bvh }
    }

    /// The same answer as [`World::cast_ray`] through parry's `Bvh`
    /// best-first traversal.
    pub fn cast_ray(&self, origin: &Point3<f32>, dir: &Vector3<f32>, max: f32) -> f32 {
        let w = self.world;
        let ray = Ray::new(*origin, *dir);
        let frame = w.cast_ray_frame(origin, dir, max).unwrap_or(max);
        let hit = self.bvh.cast_ray(&ray, frame, |i, best| {
            let o = &w.obstacles[i as usize];
            o.shape.cast_ray(&o.pose, &ray, best, true)
        });
        hit.map_or(frame, |(_, t)| t.min(frame))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{generate, EnvKind, FamilyKind, Obstacle};

    fn wall_world() -> World {
        // A wall 1 m thick whose near face is at x = 5, spanning y in [-20, 20].
        let wall =
            Obstacle::cuboid_on_ground(5.5, 0.0, 0.0, [0.5, 20.0, 15.0], FamilyKind::Wall, 0);
        World::new("wall", [100.0, 100.0], 100.0, vec![wall])
    }

    #[test]
    fn ray_hits_wall_and_agrees_with_bvh_and_brute_force() {
        let w = wall_world();
        let mut s = Scratch::default();
        let o = Point3::new(0.0, 0.0, 5.0);
        let d = Vector3::x();
        assert!((w.cast_ray(&o, &d, 10.0, &mut s) - 5.0).abs() < 1e-4);
        assert!((BvhIndex::new(&w).cast_ray(&o, &d, 10.0) - 5.0).abs() < 1e-4);
        assert!((w.cast_ray_brute_force(&o, &d, 10.0) - 5.0).abs() < 1e-4);
        assert_eq!(w.cast_ray(&o, &-d, 10.0, &mut s), 10.0);
    }

    /// The grid paths (`scan` and `cast_ray`) and the BVH agree with brute
    /// force on many rays in generated worlds: 35-beam scans from free and
    /// from arbitrary points (some inside obstacles), and random directions.
    #[test]
    fn grid_scan_agrees_with_brute_force_in_generated_worlds() {
        use crate::sensing::SensorConfig;
        use rand::{Rng, SeedableRng};
        for (kind, seed) in [(EnvKind::II, 5), (EnvKind::IV, 6)] {
            let w = generate(&kind.scenario(), seed, generate::Knobs::default());
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let bvh_index = BvhIndex::new(&w);
            let mut s = Scratch::default();
            let [hx, hy] = w.half_extent;
            let mut hits = 0;
            let mut out = [0.0f32; crate::observation::NUM_BEAMS];
            for k in 0..60 {
                let p = Point3::new(
                    rng.random_range(-hx + 5.0..hx - 5.0),
                    rng.random_range(-hy + 5.0..hy - 5.0),
                    rng.random_range(0.5..25.0),
                );
                // Two thirds of the origins are free, as the vehicle's are.
                if k % 3 != 0 && !w.sphere_is_free(&p, 0.4, &mut s) {
                    continue;
                }
                let dirs = SensorConfig::beam_directions(rng.random_range(-3.2..3.2));
                w.scan(&p, &dirs, 10.0, &mut out, &mut s);
                for (d, &r) in dirs.iter().zip(&out) {
                    let want = w.cast_ray_brute_force(&p, d, 10.0);
                    assert!(
                        (r - want).abs() < 1e-4,
                        "{}: scan {r} vs brute force {want} from {p:?} along {d:?}",
                        w.name
                    );
                    hits += usize::from(want < 10.0);
                }
                for _ in 0..10 {
                    let d = Vector3::new(
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                    )
                    .try_normalize(1e-3)
                    .unwrap_or_else(Vector3::x);
                    let want = w.cast_ray_brute_force(&p, &d, 10.0);
                    let grid = w.cast_ray(&p, &d, 10.0, &mut s);
                    let bvh = bvh_index.cast_ray(&p, &d, 10.0);
                    assert!(
                        (grid - want).abs() < 1e-4,
                        "{}: cast_ray {grid} vs brute force {want}",
                        w.name
                    );
                    assert!(
                        (bvh - want).abs() < 1e-4,
                        "{}: bvh {bvh} vs brute force {want}",
                        w.name
                    );
                }
            }
            // The test means something only if many beams hit obstacles.
            assert!(hits > 100, "{}: only {hits} beams hit something", w.name);
        }
    }

    #[test]
    fn ray_sees_ground_and_boundary() {
        let w = World::empty([50.0, 50.0], 100.0);
        let mut s = Scratch::default();
        let down = Vector3::new(0.0, 0.0, -1.0);
        assert!((w.cast_ray(&Point3::new(0.0, 0.0, 3.0), &down, 10.0, &mut s) - 3.0).abs() < 1e-5);
        let r = w.cast_ray(&Point3::new(45.0, 0.0, 3.0), &Vector3::x(), 10.0, &mut s);
        assert!((r - 5.0).abs() < 1e-5);
    }
}
