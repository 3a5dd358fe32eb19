//! World generation: places a scenario's obstacle families with a seeded
//! generator. Each family draws from its own stream, so adding a family at the
//! end does not move the ones before it.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::scenario::{FamilyKind, FamilySpec, Interval, Scenario};
use super::{Obstacle, World};
use crate::error::InputError;
use crate::seed;

mod city;
mod forest;

/// The knobs of the paper's sweeps (Fig. 10: density, Fig. 11: scale).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Knobs {
    /// Multiplies every family's count per km².
    pub density: f32,
    /// Multiplies the ground area (each side by its square root), at the
    /// same density; mission distances grow by the square root too.
    pub scale: f32,
}

impl Default for Knobs {
    fn default() -> Self {
        Knobs {
            density: 1.0,
            scale: 1.0,
        }
    }
}

impl Knobs {
    /// Largest accepted density multiplier.
    pub const MAX_DENSITY: f32 = 8.0;
    /// Largest accepted scale multiplier: 100 km² from the 1 km² ENVs (the
    /// scaling table of docs/benchmarks.md measures up to there).
    pub const MAX_SCALE: f32 = 100.0;

    /// How much longer than at scale 1 an episode may last: the square
    /// root of the scale, as the mission distances grow, and never less
    /// than 1 (a smaller world keeps its limit). With a fixed limit the
    /// oracle itself ran out of time on 9.50 % of the scale ×4 missions
    /// (eval seed 7, px4-like, 400 missions), with this 0.00 %
    /// (docs/results.md, "The time limit at scale ×4").
    pub fn time_factor(self) -> f32 {
        self.scale.sqrt().max(1.0)
    }

    /// An episode's time limit in a world of these knobs, s, for the
    /// unscaled limit `max_time_s`: the one formula the env, `eval`'s
    /// report and a policy card's lineage use.
    pub fn time_limit_s(self, max_time_s: f32) -> f32 {
        max_time_s * self.time_factor()
    }

    /// Checks the knobs, naming the flag that is off.
    pub fn validated(self) -> Result<Self, InputError> {
        if !(self.density.is_finite() && (0.0..=Self::MAX_DENSITY).contains(&self.density)) {
            return Err(InputError::invalid(
                "--density",
                format!("{} is outside [0, {}]", self.density, Self::MAX_DENSITY),
            ));
        }
        if !(self.scale.is_finite() && self.scale >= 0.05 && self.scale <= Self::MAX_SCALE) {
            return Err(InputError::invalid(
                "--scale",
                format!("{} is outside [0.05, {}]", self.scale, Self::MAX_SCALE),
            ));
        }
        Ok(self)
    }
}

/// Footprints already placed, hashed on a coarse grid, for spacing tests.
///
/// A footprint is an axis-aligned rectangle grown by a radius: a circle is
/// a rectangle of zero size (every family before the recalibration), a
/// block or a row is a rectangle of radius zero (its bounding box on the
/// ground). One predicate, the distance between two such shapes, tests
/// both; for two circles it computes exactly what the circle test did, so
/// the sparse worlds are unchanged to the bit.
///
/// Each cell keeps its footprints by value, and the cells are 32 m: a
/// spacing test reads a few short contiguous lists. With 16 m cells holding
/// indices into one array of circles, a 100 km² world spent 2 s of
/// generation on cache misses, against 1.5 ms for 1 km².
struct Placement {
    cell: f32,
    half: [f32; 2],
    dims: [usize; 2],
    cells: Vec<Vec<Spot>>,
}

/// A placed footprint: the rectangle `[x0, x1] x [y0, y1]` grown by `r`.
#[derive(Debug, Clone, Copy)]
struct Spot {
    x: [f32; 2],
    y: [f32; 2],
    r: f32,
}

impl Spot {
    /// A footprint `fp` centred at `(x, y)`.
    fn at(x: f32, y: f32, fp: Footprint) -> Self {
        match fp {
            Footprint::Circle(r) => Spot {
                x: [x, x],
                y: [y, y],
                r,
            },
            Footprint::Rect(h) => Spot {
                x: [x - h[0], x + h[0]],
                y: [y - h[1], y + h[1]],
                r: 0.0,
            },
        }
    }

    /// Whether `self` and `o` are closer than `gap`.
    fn near(&self, o: &Spot, gap: f32) -> bool {
        let dx = (o.x[0] - self.x[1]).max(self.x[0] - o.x[1]).max(0.0);
        let dy = (o.y[0] - self.y[1]).max(self.y[0] - o.y[1]).max(0.0);
        let need = self.r + o.r + gap;
        dx.powi(2) + dy.powi(2) < need * need
    }
}

impl Placement {
    fn new(half: [f32; 2]) -> Self {
        let cell = 32.0;
        let dims = [
            ((2.0 * half[0] / cell).ceil() as usize).max(1),
            ((2.0 * half[1] / cell).ceil() as usize).max(1),
        ];
        Placement {
            cell,
            half,
            dims,
            cells: vec![Vec::new(); dims[0] * dims[1]],
        }
    }

    /// The cells that `s` grown by `pad` touches.
    fn range(
        &self,
        s: &Spot,
        pad: f32,
    ) -> (
        std::ops::RangeInclusive<usize>,
        std::ops::RangeInclusive<usize>,
    ) {
        let f =
            |v: f32, h: f32, n: usize| (((v + h) / self.cell).floor().max(0.0) as usize).min(n - 1);
        let r = s.r + pad;
        (
            f(s.x[0] - r, self.half[0], self.dims[0])..=f(s.x[1] + r, self.half[0], self.dims[0]),
            f(s.y[0] - r, self.half[1], self.dims[1])..=f(s.y[1] + r, self.half[1], self.dims[1]),
        )
    }

    fn is_free(&self, s: &Spot, gap: f32) -> bool {
        let (ri, rj) = self.range(s, gap);
        for i in ri {
            for j in rj.clone() {
                if self.cells[i * self.dims[1] + j]
                    .iter()
                    .any(|o| s.near(o, gap))
                {
                    return false;
                }
            }
        }
        true
    }

    fn insert(&mut self, s: Spot) {
        let (ri, rj) = self.range(&s, 0.0);
        for i in ri {
            for j in rj.clone() {
                self.cells[i * self.dims[1] + j].push(s);
            }
        }
    }
}

/// What a structure occupies on the ground plane, about its centre.
#[derive(Debug, Clone, Copy)]
enum Footprint {
    /// A disc of this radius.
    Circle(f32),
    /// An axis-aligned rectangle of these half extents (the bounding box
    /// of a turned one).
    Rect([f32; 2]),
}

impl Footprint {
    /// The rectangle of half extents `h` turned by `yaw`, as its bounding box.
    fn turned(h: [f32; 2], yaw: f32) -> Self {
        let (s, c) = yaw.sin_cos();
        Footprint::Rect([
            c.abs() * h[0] + s.abs() * h[1],
            s.abs() * h[0] + c.abs() * h[1],
        ])
    }

    /// Half its extent along x and y.
    fn half(self) -> [f32; 2] {
        match self {
            Footprint::Circle(r) => [r, r],
            Footprint::Rect(h) => h,
        }
    }
}

fn draw(rng: &mut ChaCha8Rng, iv: Interval) -> f32 {
    if iv.hi() > iv.lo() {
        rng.random_range(iv.lo()..=iv.hi())
    } else {
        iv.lo()
    }
}

/// A wall from local point `a` to `b` (m), `thickness` thick and `height`
/// tall, in a structure centred at `(x, y)` and turned by `yaw`.
#[allow(clippy::too_many_arguments)]
fn wall_part(
    x: f32,
    y: f32,
    yaw: f32,
    a: [f32; 2],
    b: [f32; 2],
    thickness: f32,
    height: f32,
    family: FamilyKind,
    structure: u32,
) -> Obstacle {
    let (s, c) = yaw.sin_cos();
    let mid = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
    let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    let part_yaw = (b[1] - a[1]).atan2(b[0] - a[0]);
    let wx = x + c * mid[0] - s * mid[1];
    let wy = y + s * mid[0] + c * mid[1];
    Obstacle::cuboid_on_ground(
        wx,
        wy,
        yaw + part_yaw,
        [0.5 * (len + thickness), 0.5 * thickness, 0.5 * height],
        family,
        structure,
    )
}

/// Builds the parts of a structure once its centre `(x, y)` is chosen.
type Builder = Box<dyn Fn(f32, f32) -> Vec<Obstacle>>;

/// The draws every structure makes first, whatever its kind.
#[derive(Debug, Clone, Copy)]
struct Drawn {
    yaw: f32,
    size: f32,
    height: f32,
    length: f32,
    thick: f32,
    gate: f32,
}

/// A local point `(lx, ly)` of a structure at `(x, y)` turned by `yaw`, in
/// the world.
fn to_world(x: f32, y: f32, yaw: f32, lx: f32, ly: f32) -> [f32; 2] {
    let (s, c) = yaw.sin_cos();
    [x + c * lx - s * ly, y + s * lx + c * ly]
}

/// The parts of one structure of `spec` at `(x, y)`, and its footprint on
/// the ground plane, drawn from `rng`. The first draws (yaw, size, height,
/// length, thickness, canopy, gate) are the same for every kind, in this
/// order, so that the sparse worlds stay what they were; the new kinds
/// draw more after them.
fn structure(spec: &FamilySpec, rng: &mut ChaCha8Rng, structure: u32) -> (Footprint, Builder) {
    let kind = spec.kind;
    let yaw = if spec.aligned {
        [
            0.0,
            std::f32::consts::FRAC_PI_2,
            std::f32::consts::PI,
            -std::f32::consts::FRAC_PI_2,
        ][rng.random_range(0..4)]
    } else {
        rng.random_range(-std::f32::consts::PI..std::f32::consts::PI)
    };
    let size = draw(rng, spec.size_m);
    let height = draw(rng, spec.height_m);
    let length = draw(rng, spec.length_m.unwrap_or(spec.size_m));
    let thick = draw(rng, spec.thickness_m.unwrap_or(Interval([0.4, 1.0])));
    let canopy = draw(rng, spec.canopy_m.unwrap_or(Interval([1.5, 3.5])));
    let gate = draw(rng, spec.gate_m.unwrap_or(Interval([5.0, 8.0])));
    let id = structure;
    let circle = |r: f32, b: Builder| (Footprint::Circle(r), b);
    let d = Drawn {
        yaw,
        size,
        height,
        length,
        thick,
        gate,
    };
    match kind {
        FamilyKind::Row
        | FamilyKind::Block
        | FamilyKind::UBlock
        | FamilyKind::Slab
        | FamilyKind::Bridge => city::structure(spec, d, rng, id),
        FamilyKind::Thicket | FamilyKind::Bay => forest::structure(spec, d, rng, id),
        FamilyKind::Cylinder => circle(
            size,
            Box::new(move |x, y| {
                vec![Obstacle::vertical_cylinder(
                    x, y, 0.0, size, height, kind, id,
                )]
            }),
        ),
        FamilyKind::Cone => circle(
            size,
            Box::new(move |x, y| vec![Obstacle::vertical_cone(x, y, 0.0, size, height, kind, id)]),
        ),
        FamilyKind::Tree => circle(
            size.max(canopy),
            Box::new(move |x, y| {
                vec![
                    Obstacle::vertical_cylinder(x, y, 0.0, size, height, kind, id),
                    Obstacle::ball(x, y, height + 0.5 * canopy, canopy, kind, id),
                ]
            }),
        ),
        FamilyKind::Ball => {
            let z = height.max(size);
            circle(
                size,
                Box::new(move |x, y| vec![Obstacle::ball(x, y, z, size, kind, id)]),
            )
        }
        FamilyKind::Cuboid => circle(
            0.5 * (size * size + length * length).sqrt(),
            Box::new(move |x, y| {
                vec![Obstacle::cuboid_on_ground(
                    x,
                    y,
                    yaw,
                    [0.5 * size, 0.5 * length, 0.5 * height],
                    kind,
                    id,
                )]
            }),
        ),
        FamilyKind::Wall => circle(
            0.5 * (size + thick),
            Box::new(move |x, y| {
                vec![wall_part(
                    x,
                    y,
                    yaw,
                    [-0.5 * size, 0.0],
                    [0.5 * size, 0.0],
                    thick,
                    height,
                    kind,
                    id,
                )]
            }),
        ),
        FamilyKind::LWall => {
            // Corner at local (-a/2, -b/2); arms along +x and +y.
            let (a, b) = (size, length);
            let c = [-0.5 * a, -0.5 * b];
            circle(
                0.5 * (a * a + b * b).sqrt() + thick,
                Box::new(move |x, y| {
                    vec![
                        wall_part(x, y, yaw, c, [0.5 * a, c[1]], thick, height, kind, id),
                        wall_part(x, y, yaw, c, [c[0], 0.5 * b], thick, height, kind, id),
                    ]
                }),
            )
        }
        FamilyKind::UWall => {
            // Back wall at local x = -d/2, opening towards +x.
            let (w, d) = (size, length);
            circle(
                0.5 * (w * w + d * d).sqrt() + thick,
                Box::new(move |x, y| {
                    let (bx, fx, hy) = (-0.5 * d, 0.5 * d, 0.5 * w);
                    vec![
                        wall_part(x, y, yaw, [bx, -hy], [bx, hy], thick, height, kind, id),
                        wall_part(x, y, yaw, [bx, -hy], [fx, -hy], thick, height, kind, id),
                        wall_part(x, y, yaw, [bx, hy], [fx, hy], thick, height, kind, id),
                    ]
                }),
            )
        }
        FamilyKind::Courtyard => {
            let h = 0.5 * size;
            let g = 0.5 * gate.min(0.6 * size);
            circle(
                h * std::f32::consts::SQRT_2 + thick,
                Box::new(move |x, y| {
                    vec![
                        wall_part(x, y, yaw, [-h, -h], [-h, h], thick, height, kind, id),
                        wall_part(x, y, yaw, [-h, -h], [h, -h], thick, height, kind, id),
                        wall_part(x, y, yaw, [-h, h], [h, h], thick, height, kind, id),
                        wall_part(x, y, yaw, [h, -h], [h, -g], thick, height, kind, id),
                        wall_part(x, y, yaw, [h, g], [h, h], thick, height, kind, id),
                    ]
                }),
            )
        }
    }
}

/// Generates the world of `scenario` for `seed` under `knobs`.
pub fn generate(scenario: &Scenario, seed: u64, knobs: Knobs) -> World {
    let side = knobs.scale.sqrt();
    let half = [
        0.5 * scenario.size_m[0] * side,
        0.5 * scenario.size_m[1] * side,
    ];
    let area_km2 = 4.0 * half[0] * half[1] / 1e6;
    let mut placement = Placement::new(half);
    let mut obstacles = Vec::new();
    let mut next_structure = 0u32;
    for (fi, spec) in scenario.families.iter().enumerate() {
        let mut rng = seed::world_family(seed, fi);
        let count = (spec.per_km2 * area_km2 * knobs.density).round() as usize;
        for _ in 0..count {
            let (footprint, build) = structure(spec, &mut rng, next_structure);
            let ext = footprint.half();
            for _attempt in 0..30 {
                let mx = (half[0] - ext[0]).max(0.0);
                let my = (half[1] - ext[1]).max(0.0);
                let x = rng.random_range(-mx..=mx);
                let y = rng.random_range(-my..=my);
                let spot = Spot::at(x, y, footprint);
                if placement.is_free(&spot, spec.gap_m) {
                    placement.insert(spot);
                    obstacles.extend(build(x, y));
                    next_structure += 1;
                    break;
                }
            }
        }
    }
    World::new(scenario.name.clone(), half, scenario.ceiling_m, obstacles)
        .with_fence(scenario.mission.ceiling_agl_m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::EnvKind;

    /// A digest of every obstacle's family, structure, pose and bounding box
    /// (their bits), so two worlds agree only if they are the same.
    fn digest(w: &World) -> String {
        use sha2::{Digest, Sha256};
        let mut h = Sha256::new();
        for o in w.obstacles() {
            h.update(format!("{:?}{}", o.family, o.structure).as_bytes());
            let t = o.pose.translation.vector;
            let q = o.pose.rotation.coords;
            let (a, b) = (o.aabb.mins, o.aabb.maxs);
            for v in [
                t.x, t.y, t.z, q.x, q.y, q.z, q.w, a.x, a.y, a.z, b.x, b.y, b.z,
            ] {
                h.update(v.to_bits().to_le_bytes());
            }
        }
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    /// The files under sitl/sparse/ generate exactly the worlds the
    /// built-ins generated before the recalibration (digests computed on
    /// main at 6406bcc, seeds 0 and 12345).
    #[test]
    fn sparse_files_reproduce_the_old_worlds() {
        let files = [
            include_str!("../../sitl/sparse/env-i.toml"),
            include_str!("../../sitl/sparse/env-ii.toml"),
            include_str!("../../sitl/sparse/env-iii.toml"),
            include_str!("../../sitl/sparse/env-iv.toml"),
        ];
        let mut got = Vec::new();
        for f in files {
            let s = Scenario::from_toml_str(f, std::path::Path::new("sparse")).unwrap();
            for seed in [0, 12345] {
                got.push(digest(&generate(&s, seed, Knobs::default()))[..16].to_string());
            }
        }
        assert_eq!(got, SPARSE_DIGESTS, "{got:?}");
    }

    const SPARSE_DIGESTS: [&str; 8] = [
        "5291049a883843c6",
        "6fa8dbe9929136e9",
        "f939c8d2a67ba5cf",
        "15c13bac83d20b6b",
        "166d8c7e380469ca",
        "11bf7261a353ffa3",
        "c4f20474df59b3ba",
        "ce4cc8ca1bef36cd",
    ];

    #[test]
    fn same_seed_same_world_other_seed_other_world() {
        let s = EnvKind::IV.scenario();
        let a = generate(&s, 7, Knobs::default());
        let b = generate(&s, 7, Knobs::default());
        let c = generate(&s, 8, Knobs::default());
        assert_eq!(a.obstacles().len(), b.obstacles().len());
        for (p, q) in a.obstacles().iter().zip(b.obstacles()) {
            assert_eq!(p.pose, q.pose);
            assert_eq!(p.aabb, q.aabb);
        }
        let differs = a.obstacles().len() != c.obstacles().len()
            || a.obstacles()
                .iter()
                .zip(c.obstacles())
                .any(|(p, q)| p.pose != q.pose);
        assert!(differs);
    }

    #[test]
    fn new_envs_have_the_densities_they_promise() {
        use crate::world::WorldStats;
        for e in EnvKind::ALL {
            let s = e.scenario();
            let w = generate(&s, 1, Knobs::default());
            assert!(w.area_m2() >= 1.0e6, "{} is {} m²", w.name, w.area_m2());
            assert_eq!(w.fence(), s.mission.ceiling_agl_m);
            // ENV-I keeps the 100 m ceiling (docs/worlds.md says why).
            assert_eq!(w.fence().is_some(), e != EnvKind::I, "{}", w.name);
            let st = WorldStats::of(&w);
            match e {
                // The median within 8 m errs low at the stands' edges:
                // ENV-II's lattice is 400 stems/ha, ENV-I's 300.
                EnvKind::I => assert!(st.stems_per_ha >= 150.0, "{}: {st:?}", w.name),
                EnvKind::II => assert!(st.stems_per_ha >= 250.0, "{}: {st:?}", w.name),
                EnvKind::III => assert!(st.built_area >= 0.25, "{}: {st:?}", w.name),
                EnvKind::IV => assert!(st.built_area >= 0.30, "{}: {st:?}", w.name),
            }
        }
    }

    #[test]
    fn missions_are_drawable_in_the_new_envs() {
        use crate::env::{Env, EnvConfig};
        let mut env = Env::paper(EnvConfig::default(), &EnvKind::ALL, Knobs::default()).unwrap();
        for seed in 0..24 {
            let spec = env.draw(seed).expect("a free start and goal");
            let top = env.scenarios()[spec.scenario].band_top_m();
            assert!(spec.start.z < top && spec.goal.z < top);
        }
    }

    /// The sparse ENV-I (the built-in before issue 8): its families are
    /// far from saturating the ground, so counts follow the knobs.
    pub(crate) fn sparse_i() -> Scenario {
        let text = include_str!("../../sitl/sparse/env-i.toml");
        Scenario::from_toml_str(text, std::path::Path::new("sitl/sparse/env-i.toml")).unwrap()
    }

    #[test]
    fn density_and_scale_change_counts() {
        let s = sparse_i();
        let base = generate(&s, 3, Knobs::default()).obstacles().len() as f32;
        let dense = generate(
            &s,
            3,
            Knobs {
                density: 2.0,
                scale: 1.0,
            },
        )
        .obstacles()
        .len() as f32;
        let big = generate(
            &s,
            3,
            Knobs {
                density: 1.0,
                scale: 2.0,
            },
        );
        assert!(dense > 1.7 * base, "{dense} vs {base}");
        assert!(big.obstacles().len() as f32 > 1.7 * base);
        assert!((big.area_m2() - 2.0e6).abs() < 1.0);
        assert!(Knobs {
            density: -1.0,
            scale: 1.0
        }
        .validated()
        .is_err());
        assert!(Knobs {
            density: 1.0,
            scale: f32::NAN
        }
        .validated()
        .is_err());
        assert!(Knobs {
            density: 1.0,
            scale: 1000.0
        }
        .validated()
        .is_err());
    }
}
