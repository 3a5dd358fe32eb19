//! The static 3D world: obstacles above a ground plane, under a ceiling,
//! inside a rectangular boundary; and the two geometric questions everything
//! else asks of it: how far does a beam reach, and does a sphere swept along a
//! step touch anything.
//!
//! Frame: x north, y east, z altitude above ground (m). The boundary is
//! `[-half_x, half_x] x [-half_y, half_y]`, the ground `z = 0`, the ceiling
//! `z = ceiling`. A world is immutable once built and shared by reference.

mod beam;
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

    /// The pose that stands a parry shape whose axis is y (cylinders, cones)
    /// upright at `(x, y)`, from `z0` to `z0 + height`.
    fn upright(x: f32, y: f32, z0: f32, height: f32) -> Isometry3<f32> {
        Isometry3::new(
            Vector3::new(x, y, z0 + height / 2.0),
            Vector3::x() * std::f32::consts::FRAC_PI_2,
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
        let shape = SharedShape::cylinder(height / 2.0, radius);
        Obstacle::new(shape, Self::upright(x, y, z0, height), family, structure)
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
        let shape = SharedShape::cone(height / 2.0, radius);
        Obstacle::new(shape, Self::upright(x, y, z0, height), family, structure)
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
    beams: Vec<Candidate>,
}

/// A cheap, conservative stand-in for an obstacle's exact shape, used to
/// skip parry's exact test when a beam cannot touch the obstacle. Only for
/// the shapes whose exact test is expensive.
#[derive(Debug, Clone, Copy)]
enum Cull {
    /// No cheaper test than the bounding box.
    None,
    /// A vertical circle `(x, y, r)` around the footprint of a vertical
    /// cylinder or cone at every height (margin included).
    Circle([f32; 3]),
    /// A cuboid: its half extents in its own frame (the pose is the
    /// obstacle's).
    Cuboid(Vector3<f32>),
}

/// What a ray cast needs of one candidate obstacle, packed together so that
/// the per-beam loop reads one small contiguous array.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    /// The obstacle's box, grown by the beam's footprint radius.
    aabb: Aabb,
    cull: Cull,
    index: u32,
}

/// Margin of every culling test (m): far beyond the tolerance of parry's
/// GJK-based tests, so that a beam a culling test rejects cannot be a hit
/// that parry would report.
const CULL_MARGIN_M: f32 = 1e-2;

/// The culling stand-in of an obstacle (see [`Cull`]).
fn cull_of(shape: &SharedShape, pose: &Isometry3<f32>) -> Cull {
    if let Some(c) = shape.as_cuboid() {
        return Cull::Cuboid(c.half_extents);
    }
    let (half_height, radius) = if let Some(c) = shape.as_cylinder() {
        (c.half_height, c.radius)
    } else if let Some(c) = shape.as_cone() {
        (c.half_height, c.radius)
    } else {
        return Cull::None;
    };
    // The axis is local y; a tilted axis moves its end points sideways by
    // half_height * sin(tilt), the horizontal part of the unit axis.
    let axis = pose.rotation * Vector3::y();
    let sin_tilt = (axis.x * axis.x + axis.y * axis.y).sqrt();
    // A NaN (a degenerate pose) fails the test too.
    if sin_tilt.is_nan() || sin_tilt >= 0.01 {
        return Cull::None;
    }
    let r = radius + half_height * sin_tilt + CULL_MARGIN_M;
    Cull::Circle([pose.translation.x, pose.translation.y, r])
}

/// Whether the horizontal projection of the ray segment `origin + t dir`,
/// `t` in `[0, len]`, stays farther than `r` from `(cx, cy)` (then the ray
/// cannot touch what that vertical cylinder contains).
#[inline]
fn misses_circle(
    origin: &Point3<f32>,
    dir: &Vector3<f32>,
    len: f32,
    [cx, cy, r]: [f32; 3],
) -> bool {
    let (wx, wy) = (cx - origin.x, cy - origin.y);
    let dh2 = dir.x * dir.x + dir.y * dir.y;
    let t = if dh2 > 1e-12 {
        ((wx * dir.x + wy * dir.y) / dh2).clamp(0.0, len)
    } else {
        0.0
    };
    let (ex, ey) = (wx - t * dir.x, wy - t * dir.y);
    ex * ex + ey * ey > r * r
}

impl Candidate {
    /// Whether `ray` (within `max`) may touch the obstacle grown by
    /// `radius`: `false` only where it certainly cannot. `exact_is_cheap`
    /// skips the cuboid test (parry's thin-ray cuboid test is analytic).
    #[inline]
    fn may_touch(
        &self,
        obstacle: &Obstacle,
        ray: &Ray,
        max: f32,
        radius: f32,
        exact_is_cheap: bool,
    ) -> bool {
        match self.cull {
            Cull::None => true,
            Cull::Circle([x, y, r]) => {
                !misses_circle(&ray.origin, &ray.dir, max, [x, y, r + radius])
            }
            Cull::Cuboid(_) if exact_is_cheap => true,
            Cull::Cuboid(half) => {
                // The grown cuboid lies inside the cuboid grown by `radius`
                // on every side: a slab test in the cuboid's frame.
                let local = ray.inverse_transform_by(&obstacle.pose);
                let h = half.add_scalar(radius + CULL_MARGIN_M);
                let inv_d = Vector3::new(inv(local.dir.x), inv(local.dir.y), inv(local.dir.z));
                let b = Aabb::new((-h).into(), h.into());
                ray_aabb(&local.origin, &inv_d, &b, max).is_some()
            }
        }
    }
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
    /// Per obstacle: its culling stand-in.
    culls: Vec<Cull>,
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
        let culls = obstacles
            .iter()
            .map(|o| cull_of(&o.shape, &o.pose))
            .collect();
        World {
            name: name.into(),
            half_extent,
            ceiling,
            obstacles,
            grid,
            bvh,
            culls,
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
    fn frame_exit(&self, origin: &Point3<f32>, dir: &Vector3<f32>) -> f32 {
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

    /// Fills `scratch.beams` with the candidates of `scratch.candidates`
    /// whose box, grown by `radius`, comes within `reach` of `origin`.
    fn gather_beam_candidates(
        &self,
        origin: &Point3<f32>,
        reach: f32,
        radius: f32,
        scratch: &mut Scratch,
    ) {
        scratch.beams.clear();
        // A little slack so that rounding never drops a box at the limit.
        let reach2 = reach * reach * (1.0 + 1e-4) + 1e-6;
        for &i in &scratch.candidates {
            let o = &self.obstacles[i as usize];
            let aabb = if radius > 0.0 {
                o.aabb.loosened(radius)
            } else {
                o.aabb
            };
            // Squared distance from the origin to the box.
            let mut d2 = 0.0f32;
            for k in 0..3 {
                let e = (aabb.mins[k] - origin[k])
                    .max(origin[k] - aabb.maxs[k])
                    .max(0.0);
                d2 += e * e;
            }
            if d2 <= reach2 {
                scratch.beams.push(Candidate {
                    aabb,
                    cull: self.culls[i as usize],
                    index: i,
                });
            }
        }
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
                    let bvh = w.cast_ray_bvh(&p, &d, 10.0);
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
    fn culling_circle_contains_vertical_cylinders_and_cones() {
        let c = Obstacle::vertical_cylinder(3.0, -2.0, 0.0, 0.3, 12.0, FamilyKind::Cylinder, 0);
        let Cull::Circle([x, y, r]) = cull_of(&c.shape, &c.pose) else {
            panic!("a vertical cylinder has a circle")
        };
        assert!((x - 3.0).abs() < 1e-6 && (y + 2.0).abs() < 1e-6);
        assert!((0.3..0.3 + 2e-2).contains(&r), "r = {r}");
        let k = Obstacle::vertical_cone(0.0, 0.0, 0.0, 2.0, 10.0, FamilyKind::Cone, 0);
        assert!(matches!(cull_of(&k.shape, &k.pose), Cull::Circle([_, _, r]) if r >= 2.0));
        // Nothing for shapes with cheap exact tests.
        let b = Obstacle::ball(0.0, 0.0, 5.0, 1.0, FamilyKind::Ball, 0);
        assert!(matches!(cull_of(&b.shape, &b.pose), Cull::None));
        // A beam passing 0.31 m from the trunk axis misses, 0.29 m does not.
        let o = Point3::new(0.0, -2.31, 5.0);
        assert!(misses_circle(&o, &Vector3::x(), 10.0, [3.0, -2.0, 0.3]));
        let o = Point3::new(0.0, -2.29, 5.0);
        assert!(!misses_circle(&o, &Vector3::x(), 10.0, [3.0, -2.0, 0.3]));
        // Too short to reach it.
        assert!(misses_circle(&o, &Vector3::x(), 2.0, [3.0, -2.0, 0.3]));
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
