//! The static 3D world: obstacles above a ground plane, under a ceiling,
//! inside a rectangular boundary; and the two geometric questions everything
//! else asks of it: how far does a beam reach, and does a sphere swept along a
//! step touch anything.
//!
//! Frame: x north, y east, z altitude above ground (m). The boundary is
//! `[-half_x, half_x] x [-half_y, half_y]`, the ground `z = 0`, the ceiling
//! `z = ceiling`. A world is immutable once built and shared by reference.

pub mod generate;
mod grid;
pub mod scenario;

pub use generate::generate;
pub use scenario::{EnvKind, FamilyKind, FamilySpec, MissionSpec, Scenario};

use grid::Grid;
use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::partitioning::{Bvh, BvhBuildStrategy};
use parry3d::query::{self, Ray, ShapeCastOptions};
use parry3d::shape::{Ball, SharedShape};

/// Side of the grid cells (m). Beams are 10 m long, so a scan's candidates
/// come from at most 3 x 3 cells.
const GRID_CELL_M: f32 = 10.0;

/// One static obstacle: an exact parry shape at a pose, with its bounding box.
#[derive(Clone)]
pub struct Obstacle {
    /// The exact shape (cuboid, cylinder, cone or ball).
    pub shape: SharedShape,
    /// Where the shape stands in the world.
    pub pose: Isometry3<f32>,
    /// World-space bounding box of the shape.
    pub aabb: Aabb,
    /// The family that placed it (for pictures and statistics).
    pub family: FamilyKind,
    /// Index of the generated structure it belongs to: the parts of one
    /// L-wall, U-wall, courtyard or tree share it.
    pub structure: u32,
}

impl std::fmt::Debug for Obstacle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Obstacle")
            .field("shape", &self.shape.shape_type())
            .field("pose", &self.pose.translation.vector)
            .field("family", &self.family)
            .finish()
    }
}

impl Obstacle {
    /// An obstacle of `shape` at `pose`.
    pub fn new(
        shape: SharedShape,
        pose: Isometry3<f32>,
        family: FamilyKind,
        structure: u32,
    ) -> Self {
        let aabb = shape.compute_aabb(&pose);
        Obstacle {
            shape,
            pose,
            aabb,
            family,
            structure,
        }
    }

    /// A box of half extents `half` (x, y, z) standing on the ground at
    /// `(x, y)`, turned by `yaw` about the vertical.
    pub fn cuboid_on_ground(
        x: f32,
        y: f32,
        yaw: f32,
        half: [f32; 3],
        family: FamilyKind,
        structure: u32,
    ) -> Self {
        let pose = Isometry3::new(Vector3::new(x, y, half[2]), Vector3::z() * yaw);
        Obstacle::new(
            SharedShape::cuboid(half[0], half[1], half[2]),
            pose,
            family,
            structure,
        )
    }

    /// A vertical cylinder of `radius` from `z0` to `z0 + height` at `(x, y)`.
    pub fn vertical_cylinder(
        x: f32,
        y: f32,
        z0: f32,
        radius: f32,
        height: f32,
        family: FamilyKind,
        structure: u32,
    ) -> Self {
        let pose = Isometry3::new(
            Vector3::new(x, y, z0 + height / 2.0),
            Vector3::x() * std::f32::consts::FRAC_PI_2,
        );
        Obstacle::new(
            SharedShape::cylinder(height / 2.0, radius),
            pose,
            family,
            structure,
        )
    }

    /// A vertical cone (apex up) of base `radius` from `z0` to `z0 + height`.
    pub fn vertical_cone(
        x: f32,
        y: f32,
        z0: f32,
        radius: f32,
        height: f32,
        family: FamilyKind,
        structure: u32,
    ) -> Self {
        let pose = Isometry3::new(
            Vector3::new(x, y, z0 + height / 2.0),
            Vector3::x() * std::f32::consts::FRAC_PI_2,
        );
        Obstacle::new(
            SharedShape::cone(height / 2.0, radius),
            pose,
            family,
            structure,
        )
    }

    /// A ball of `radius` centred at `(x, y, z)`.
    pub fn ball(x: f32, y: f32, z: f32, radius: f32, family: FamilyKind, structure: u32) -> Self {
        let pose = Isometry3::from_parts(Translation3::new(x, y, z), Default::default());
        Obstacle::new(SharedShape::ball(radius), pose, family, structure)
    }

    /// Footprint area on the ground plane (m²), for coverage statistics.
    pub fn footprint_m2(&self) -> f32 {
        if let Some(c) = self.shape.as_cuboid() {
            4.0 * c.half_extents.x * c.half_extents.y
        } else if let Some(c) = self.shape.as_cylinder() {
            std::f32::consts::PI * c.radius * c.radius
        } else if let Some(c) = self.shape.as_cone() {
            std::f32::consts::PI * c.radius * c.radius
        } else if let Some(b) = self.shape.as_ball() {
            std::f32::consts::PI * b.radius * b.radius
        } else {
            let e = self.aabb.extents();
            e.x * e.y
        }
    }
}

/// What a swept sphere touched first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Contact {
    /// An obstacle (its index).
    Obstacle(usize),
    /// The ground plane.
    Ground,
    /// The ceiling.
    Ceiling,
    /// The world's boundary.
    Boundary,
}

/// Reusable buffers for queries, so that hot loops do not allocate.
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    candidates: Vec<u32>,
}

/// The static world.
pub struct World {
    /// Human name ("ENV-IV", or the scenario's name).
    pub name: String,
    /// Half the extent along x (north) and y (east), m.
    pub half_extent: [f32; 2],
    /// Ceiling altitude, m.
    pub ceiling: f32,
    obstacles: Vec<Obstacle>,
    grid: Grid,
    bvh: Bvh,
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

fn inv(d: f32) -> f32 {
    if d == 0.0 {
        f32::INFINITY
    } else {
        1.0 / d
    }
}

/// Entry distance of a ray into an AABB within `max`, by the slab method.
#[inline]
fn ray_aabb(o: &Point3<f32>, inv_d: &Vector3<f32>, aabb: &Aabb, max: f32) -> Option<f32> {
    let mut t0 = 0.0f32;
    let mut t1 = max;
    for k in 0..3 {
        let a = (aabb.mins[k] - o[k]) * inv_d[k];
        let b = (aabb.maxs[k] - o[k]) * inv_d[k];
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        // NaN (0 * inf when the origin lies on a slab face) keeps the bound.
        if lo > t0 {
            t0 = lo;
        }
        if hi < t1 {
            t1 = hi;
        }
        if t0 > t1 {
            return None;
        }
    }
    Some(t0)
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
        let bvh = Bvh::from_leaves(BvhBuildStrategy::default(), &aabbs);
        World {
            name: name.into(),
            half_extent,
            ceiling,
            obstacles,
            grid,
            bvh,
        }
    }

    /// An empty world (no obstacles) of the given size: for tests and demos.
    pub fn empty(half_extent: [f32; 2], ceiling: f32) -> Self {
        World::new("empty", half_extent, ceiling, Vec::new())
    }

    /// The obstacles.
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

    /// Approximate heap bytes of the obstacle store and both indices.
    pub fn heap_bytes(&self) -> usize {
        self.obstacles.capacity() * std::mem::size_of::<Obstacle>()
            + self.grid.heap_bytes()
            + self.bvh.heap_memory_size()
    }

    /// Whether `p` lies inside the boundary, above the ground and under the
    /// ceiling.
    pub fn in_bounds(&self, p: &Point3<f32>) -> bool {
        p.x.abs() <= self.half_extent[0]
            && p.y.abs() <= self.half_extent[1]
            && p.z >= 0.0
            && p.z <= self.ceiling
    }

    /// Distance along a unit `dir` from `origin` to the ground, ceiling or
    /// boundary, if within `max`.
    fn cast_ray_frame(&self, origin: &Point3<f32>, dir: &Vector3<f32>, max: f32) -> Option<f32> {
        let mut best = f32::INFINITY;
        let mut plane = |pos: f32, lo_is_inside: bool, o: f32, d: f32| {
            // Distance to leave through the plane `coord = pos`.
            let t = (pos - o) / d;
            let heading_out = if lo_is_inside { d > 0.0 } else { d < 0.0 };
            if heading_out && t >= 0.0 && t < best {
                best = t;
            }
        };
        plane(0.0, false, origin.z, dir.z);
        plane(self.ceiling, true, origin.z, dir.z);
        plane(self.half_extent[0], true, origin.x, dir.x);
        plane(-self.half_extent[0], false, origin.x, dir.x);
        plane(self.half_extent[1], true, origin.y, dir.y);
        plane(-self.half_extent[1], false, origin.y, dir.y);
        if !self.in_bounds(origin) {
            return Some(0.0);
        }
        (best <= max).then_some(best)
    }

    #[inline]
    fn cast_ray_candidates(
        &self,
        origin: &Point3<f32>,
        dir: &Vector3<f32>,
        max: f32,
        candidates: &[u32],
    ) -> f32 {
        let inv_d = Vector3::new(inv(dir.x), inv(dir.y), inv(dir.z));
        let ray = Ray::new(*origin, *dir);
        let mut best = self.cast_ray_frame(origin, dir, max).unwrap_or(max);
        for &i in candidates {
            let o = &self.obstacles[i as usize];
            if let Some(t_box) = ray_aabb(origin, &inv_d, &o.aabb, best) {
                if t_box < best {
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
        scratch.candidates.clear();
        let end = origin + dir * max;
        self.grid.query_rect(
            origin.x.min(end.x),
            origin.y.min(end.y),
            origin.x.max(end.x),
            origin.y.max(end.y),
            &mut scratch.candidates,
        );
        self.cast_ray_candidates(origin, dir, max, &scratch.candidates)
    }

    /// Ranges along every unit vector of `dirs` from one `origin`, written to
    /// `out` (same length); `max` where nothing is within `max`. The grid is
    /// queried once for the whole scan.
    pub fn scan(
        &self,
        origin: &Point3<f32>,
        dirs: &[Vector3<f32>],
        max: f32,
        out: &mut [f32],
        scratch: &mut Scratch,
    ) {
        assert_eq!(dirs.len(), out.len(), "one output per beam");
        scratch.candidates.clear();
        self.grid.query_rect(
            origin.x - max,
            origin.y - max,
            origin.x + max,
            origin.y + max,
            &mut scratch.candidates,
        );
        // Keep only candidates whose box comes within `max` of the origin.
        let reach = Aabb::new(origin - Vector3::repeat(max), origin + Vector3::repeat(max));
        let obstacles = &self.obstacles;
        scratch
            .candidates
            .retain(|&i| obstacles[i as usize].aabb.intersects(&reach));
        for (dir, r) in dirs.iter().zip(out.iter_mut()) {
            *r = self.cast_ray_candidates(origin, dir, max, &scratch.candidates);
        }
    }

    /// The same answer as [`World::cast_ray`] through parry's `Bvh`
    /// best-first traversal (for benchmarks and cross-checks).
    pub fn cast_ray_bvh(&self, origin: &Point3<f32>, dir: &Vector3<f32>, max: f32) -> f32 {
        let ray = Ray::new(*origin, *dir);
        let frame = self.cast_ray_frame(origin, dir, max).unwrap_or(max);
        let hit = self.bvh.cast_ray(&ray, frame, |i, best| {
            let o = &self.obstacles[i as usize];
            o.shape.cast_ray(&o.pose, &ray, best, true)
        });
        hit.map_or(frame, |(_, t)| t.min(frame))
    }

    /// The same answer by testing every obstacle (for benchmarks and tests).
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

    /// Sweeps a sphere of `radius` in a straight line from `from` to `to` and
    /// returns the first contact as a fraction of the way in `[0, 1]` with what
    /// it touched, or `None` if the whole sweep is clear. Exact: parry's
    /// time-of-impact against each candidate shape, analytic against the
    /// ground, ceiling and boundary. A sphere that starts touching reports 0.
    pub fn sweep_sphere(
        &self,
        from: &Point3<f32>,
        to: &Point3<f32>,
        radius: f32,
        scratch: &mut Scratch,
    ) -> Option<(f32, Contact)> {
        let delta = to - from;
        let mut best: Option<(f32, Contact)> = None;
        let consider = |t: f32, c: Contact, best: &mut Option<(f32, Contact)>| {
            if (0.0..=1.0).contains(&t) && best.is_none_or(|(b, _)| t < b) {
                *best = Some((t, c));
            }
        };
        // Frame: the sphere must stay within [r, limit - r] on each axis.
        let frame_axes = [
            (
                from.z,
                delta.z,
                radius,
                self.ceiling - radius,
                Contact::Ground,
                Contact::Ceiling,
            ),
            (
                from.x,
                delta.x,
                -self.half_extent[0] + radius,
                self.half_extent[0] - radius,
                Contact::Boundary,
                Contact::Boundary,
            ),
            (
                from.y,
                delta.y,
                -self.half_extent[1] + radius,
                self.half_extent[1] - radius,
                Contact::Boundary,
                Contact::Boundary,
            ),
        ];
        for (p, d, lo, hi, c_lo, c_hi) in frame_axes {
            if p < lo {
                consider(0.0, c_lo, &mut best);
            } else if p > hi {
                consider(0.0, c_hi, &mut best);
            } else if d < 0.0 && p + d < lo {
                consider((lo - p) / d, c_lo, &mut best);
            } else if d > 0.0 && p + d > hi {
                consider((hi - p) / d, c_hi, &mut best);
            }
        }
        let swept = Aabb::new(from.inf(to), from.sup(to)).loosened(radius);
        scratch.candidates.clear();
        self.grid.query_rect(
            swept.mins.x,
            swept.mins.y,
            swept.maxs.x,
            swept.maxs.y,
            &mut scratch.candidates,
        );
        let ball = Ball::new(radius);
        let ball_pose = Isometry3::translation(from.x, from.y, from.z);
        let options = ShapeCastOptions {
            max_time_of_impact: 1.0,
            target_distance: 0.0,
            stop_at_penetration: true,
            compute_impact_geometry_on_penetration: false,
        };
        for &i in &scratch.candidates {
            let o = &self.obstacles[i as usize];
            if !o.aabb.intersects(&swept) {
                continue;
            }
            let hit = query::cast_shapes(
                &ball_pose,
                &delta,
                &ball,
                &o.pose,
                &Vector3::zeros(),
                &*o.shape,
                options,
            );
            match hit {
                Ok(Some(h)) => consider(h.time_of_impact, Contact::Obstacle(i as usize), &mut best),
                Ok(None) => {}
                Err(_) => {
                    // Every shape we generate is convex and supported; a
                    // custom one falls back to a conservative box test.
                    consider(0.0, Contact::Obstacle(i as usize), &mut best);
                }
            }
        }
        best
    }

    /// Whether a sphere of `radius` at `center` is clear of every obstacle
    /// and inside the frame.
    pub fn sphere_is_free(&self, center: &Point3<f32>, radius: f32, scratch: &mut Scratch) -> bool {
        if center.z < radius
            || center.z > self.ceiling - radius
            || center.x.abs() > self.half_extent[0] - radius
            || center.y.abs() > self.half_extent[1] - radius
        {
            return false;
        }
        scratch.candidates.clear();
        self.grid.query_rect(
            center.x - radius,
            center.y - radius,
            center.x + radius,
            center.y + radius,
            &mut scratch.candidates,
        );
        let ball = Ball::new(radius);
        let pose = Isometry3::translation(center.x, center.y, center.z);
        let probe = Aabb::new(
            center - Vector3::repeat(radius),
            center + Vector3::repeat(radius),
        );
        !scratch.candidates.iter().any(|&i| {
            let o = &self.obstacles[i as usize];
            o.aabb.intersects(&probe)
                && query::intersection_test(&pose, &ball, &o.pose, &*o.shape).unwrap_or(true)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert!((w.cast_ray_bvh(&o, &d, 10.0) - 5.0).abs() < 1e-4);
        assert!((w.cast_ray_brute_force(&o, &d, 10.0) - 5.0).abs() < 1e-4);
        assert_eq!(w.cast_ray(&o, &-d, 10.0, &mut s), 10.0);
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

    #[test]
    fn swept_sphere_stops_at_trunk_that_end_points_miss() {
        // A 0.4 m trunk; a 3 m step from one side to the other: both end
        // points are clear, the sweep is not.
        let trunk = Obstacle::vertical_cylinder(1.5, 0.0, 0.0, 0.2, 20.0, FamilyKind::Cylinder, 0);
        let w = World::new("trunk", [50.0, 50.0], 100.0, vec![trunk]);
        let mut s = Scratch::default();
        let a = Point3::new(0.0, 0.0, 5.0);
        let b = Point3::new(3.0, 0.0, 5.0);
        assert!(w.sphere_is_free(&a, 0.3, &mut s));
        assert!(w.sphere_is_free(&b, 0.3, &mut s));
        let (t, c) = w.sweep_sphere(&a, &b, 0.3, &mut s).expect("collision");
        assert_eq!(c, Contact::Obstacle(0));
        // Contact when the centre is at x = 1.5 - 0.2 - 0.3 = 1.0.
        assert!((t * 3.0 - 1.0).abs() < 1e-3, "t = {t}");
        // Passing 1 m to the side is clear.
        let a2 = Point3::new(0.0, 1.0, 5.0);
        let b2 = Point3::new(3.0, 1.0, 5.0);
        assert!(w.sweep_sphere(&a2, &b2, 0.3, &mut s).is_none());
    }

    #[test]
    fn swept_sphere_hits_ground_and_boundary() {
        let w = World::empty([50.0, 50.0], 100.0);
        let mut s = Scratch::default();
        let (t, c) = w
            .sweep_sphere(
                &Point3::new(0.0, 0.0, 2.0),
                &Point3::new(0.0, 0.0, -2.0),
                0.5,
                &mut s,
            )
            .unwrap();
        assert_eq!(c, Contact::Ground);
        assert!((t - 0.375).abs() < 1e-5);
        let (_, c) = w
            .sweep_sphere(
                &Point3::new(48.0, 0.0, 5.0),
                &Point3::new(51.0, 0.0, 5.0),
                0.5,
                &mut s,
            )
            .unwrap();
        assert_eq!(c, Contact::Boundary);
    }
}
