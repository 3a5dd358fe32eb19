//! Obstacles: an exact parry shape at a pose, and the constructors the
//! generator uses to stand boxes, cylinders, cones and balls in the world.

use nalgebra::{Isometry3, Translation3, Vector3};
use parry3d::bounding_volume::Aabb;
use parry3d::shape::SharedShape;

use super::FamilyKind;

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

    /// A box of half extents `half` whose bottom is at `z0`, centred at
    /// `(x, y)` and turned by `yaw`: slabs, bridge decks, overhangs.
    pub fn cuboid_from(
        x: f32,
        y: f32,
        z0: f32,
        yaw: f32,
        half: [f32; 3],
        family: FamilyKind,
        structure: u32,
    ) -> Self {
        let pose = Isometry3::new(Vector3::new(x, y, z0 + half[2]), Vector3::z() * yaw);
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

    /// The half extents of a building standing on the ground (a box of a
    /// family [`FamilyKind::is_building`] counts, its bottom on the
    /// ground; not a slab or a bridge deck, which float): what the built
    /// area counts ([`crate::world::WorldStats`]) and a map of footprints
    /// holds ([`crate::prior::PriorMap::of_world`]). `None` for the rest.
    pub fn standing_building(&self) -> Option<Vector3<f32>> {
        let b = self.shape.as_cuboid()?;
        (self.family.is_building() && self.aabb.mins.z <= 0.01).then_some(b.half_extents)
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
