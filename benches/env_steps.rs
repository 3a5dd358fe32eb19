//! Benchmarks of the simulation core (issue 2, "Benchmarks"):
//!
//! - `env_step/ENV-*`: full `Env::step` (vehicle, swept-sphere collision,
//!   35-beam scan, observation, reward) per second in each environment, with a
//!   fixed, seeded action sequence; a finished episode is restarted at the
//!   next of a fixed list of free start/goal pairs in the same world (no world
//!   generation inside the loop). `env_step/ENV-*-parry` is the same loop
//!   with the footprint beams on parry's path (`World::with_parry_footprint`,
//!   the implementation before the closed forms), measured in the same run;
//!   `env_step/sparse-ENV-{II,IV}` the same on the sparse worlds of
//!   `sitl/sparse` (the built-ins before issue 8 recalibrated them).
//! - `rays/ENV-*/{grid_scan,grid_scan_footprint,grid_cast_ray,bvh,brute_force}`:
//!   the same 35-beam scans from the same free origins (3-20 m altitude) in
//!   the same world, through the grid (`World::scan`; `World::scan_footprint`
//!   with the sensor's default 0.5 m footprint, which is what `Env::step`
//!   uses, and `grid_scan_footprint_parry`, the same through parry's path;
//!   `World::cast_ray` one beam at a time), parry's `Bvh`
//!   (`BvhIndex::cast_ray`, the tree built once outside the timing) and brute
//!   force (`World::cast_ray_brute_force`), all thin rays except the footprint
//!   row. Throughput is rays, so criterion prints rays/s; ns per ray is the
//!   time per iteration divided by 35.
//! - `generate/ENV-*`: world generation time; `generate/ENV-IV+bvh` adds
//!   building the `BvhIndex`, which every `World::new` did before the tree
//!   moved out of `World`.
//!
//! Run: `cargo bench --bench env_steps` (docs/benchmarks.md has the numbers).

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use navbridge::env::{Env, EnvConfig, EpisodeSpec};
use navbridge::observation::NUM_BEAMS;
use navbridge::prior::align::Aligner;
use navbridge::prior::PriorMap;
use navbridge::sensing::SensorConfig;
use navbridge::vehicle::Action;
use navbridge::world::generate::Knobs;
use navbridge::world::{generate, BvhIndex, EnvKind, Scenario, Scratch, World};

const WORLD_SEED: u64 = 1;
const RANGE_M: f32 = 10.0;

fn world_of(kind: EnvKind) -> World {
    generate(&kind.scenario(), WORLD_SEED, Knobs::default())
}

/// `n` free points (a 3 m sphere around each is clear) at 3-20 m altitude,
/// away from the boundary.
fn free_points(world: &World, n: usize, rng: &mut ChaCha8Rng) -> Vec<Point3<f32>> {
    let mut scratch = Scratch::default();
    let [hx, hy] = world.half_extent;
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let p = Point3::new(
            rng.random_range(-hx + 20.0..hx - 20.0),
            rng.random_range(-hy + 20.0..hy - 20.0),
            rng.random_range(3.0..20.0),
        );
        if world.sphere_is_free(&p, 3.0, &mut scratch) {
            out.push(p);
        }
    }
    out
}

/// Start/goal pairs 100-300 m apart, both free, in `world`.
fn episode_specs(world: &World, n: usize, seed: u64) -> Vec<EpisodeSpec> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut scratch = Scratch::default();
    let [hx, hy] = world.half_extent;
    let mut specs = Vec::with_capacity(n);
    let starts = free_points(world, 4 * n, &mut rng);
    for (k, start) in starts.into_iter().enumerate() {
        if specs.len() == n {
            break;
        }
        let dist = rng.random_range(100.0..300.0f32);
        let bearing = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        let goal = Point3::new(
            start.x + dist * bearing.cos(),
            start.y + dist * bearing.sin(),
            rng.random_range(3.0..20.0),
        );
        if goal.x.abs() > hx - 10.0
            || goal.y.abs() > hy - 10.0
            || !world.sphere_is_free(&goal, 3.0, &mut scratch)
        {
            continue;
        }
        specs.push(EpisodeSpec {
            seed: k as u64,
            scenario: 0,
            world_seed: WORLD_SEED,
            start,
            heading: rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
            goal,
        });
    }
    specs
}

/// A fixed action sequence: mostly forward, wandering steering and climb.
fn action_sequence(n: usize, seed: u64) -> Vec<Action> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            [
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.3..1.0),
                rng.random_range(-0.3..0.3),
            ]
        })
        .collect()
}

/// One environment kept running: steps through the action sequence and
/// restarts at the next spec when an episode ends.
struct Runner {
    env: Env,
    world: Arc<World>,
    specs: Vec<EpisodeSpec>,
    actions: Vec<Action>,
    next_spec: usize,
    next_action: usize,
    episodes: u64,
}

impl Runner {
    fn new(scenario: Scenario, parry: bool) -> Self {
        let world = generate(&scenario, WORLD_SEED, Knobs::default());
        let world = Arc::new(if parry {
            world.with_parry_footprint()
        } else {
            world
        });
        let specs = episode_specs(&world, 64, 11);
        let actions = action_sequence(4096, 12);
        let env = Env::new(EnvConfig::default(), vec![scenario], Knobs::default()).expect("env");
        let mut r = Runner {
            env,
            world,
            specs,
            actions,
            next_spec: 0,
            next_action: 0,
            episodes: 0,
        };
        r.restart();
        r
    }

    fn restart(&mut self) {
        let spec = self.specs[self.next_spec].clone();
        self.next_spec = (self.next_spec + 1) % self.specs.len();
        self.episodes += 1;
        black_box(self.env.reset_in(self.world.clone(), spec));
    }

    #[inline]
    fn step(&mut self) -> f32 {
        let a = self.actions[self.next_action];
        self.next_action = (self.next_action + 1) % self.actions.len();
        let r = self.env.step(a).expect("running episode");
        if r.outcome.is_done() {
            self.restart();
        }
        r.reward
    }
}

fn bench_env_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("env_step");
    group.throughput(Throughput::Elements(1));
    group.sample_size(20);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(2));
    // The built-ins, and the sparse ENV-II and ENV-IV (the built-ins before
    // issue 8) beside them, so that one run compares the two.
    let sparse = |file: &str| {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("sitl/sparse")
            .join(file);
        Scenario::load(&path).expect("sparse scenario")
    };
    let runs = EnvKind::ALL
        .into_iter()
        .flat_map(|k| {
            [false, true].map(|parry| {
                let name = format!("ENV-{k}{}", if parry { "-parry" } else { "" });
                (k.scenario(), parry, name)
            })
        })
        .chain([
            (sparse("env-ii.toml"), false, "sparse-ENV-II".to_string()),
            (sparse("env-iv.toml"), false, "sparse-ENV-IV".to_string()),
        ]);
    for (scenario, parry, name) in runs {
        let mut runner = Runner::new(scenario, parry);
        // Say how long the episodes of this action sequence last, so that
        // the share of resets in the loop is known.
        let (e0, n) = (runner.episodes, 20_000u64);
        for _ in 0..n {
            runner.step();
        }
        eprintln!(
            "env_step/{name}: {} obstacles, {:.1} steps per episode",
            runner.world.obstacles().len(),
            n as f64 / (runner.episodes - e0).max(1) as f64
        );
        group.bench_function(BenchmarkId::from_parameter(name), |b| {
            b.iter(|| black_box(runner.step()))
        });
    }
    group.finish();
}

/// Origins and their 35 world-frame beam directions (random headings).
fn scans(world: &World, n: usize, seed: u64) -> Vec<(Point3<f32>, [Vector3<f32>; NUM_BEAMS])> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    free_points(world, n, &mut rng)
        .into_iter()
        .map(|p| {
            let heading = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
            (p, SensorConfig::beam_directions(heading))
        })
        .collect()
}

fn bench_rays(c: &mut Criterion) {
    for kind in [EnvKind::IV, EnvKind::II] {
        let world = world_of(kind);
        let scans = scans(&world, 512, 21);
        let mut group = c.benchmark_group(format!("rays/ENV-{kind}"));
        group.throughput(Throughput::Elements(NUM_BEAMS as u64));
        group.warm_up_time(Duration::from_millis(300));
        group.measurement_time(Duration::from_millis(1500));
        group.sample_size(20);
        let mut scratch = Scratch::default();
        let mut out = [0.0f32; NUM_BEAMS];
        let mut k = 0;
        group.bench_function("grid_scan", |b| {
            b.iter(|| {
                let (o, dirs) = &scans[k % scans.len()];
                k += 1;
                world.scan(o, dirs, RANGE_M, &mut out, &mut scratch);
                black_box(out[0])
            })
        });
        // What `Env::step` uses: beams with the default footprint (0.5 m).
        let footprint = SensorConfig::default().beam_radius_m;
        group.bench_function("grid_scan_footprint", |b| {
            b.iter(|| {
                let (o, dirs) = &scans[k % scans.len()];
                k += 1;
                world.scan_footprint(o, dirs, RANGE_M, footprint, &mut out, &mut scratch);
                black_box(out[0])
            })
        });
        group.bench_function("grid_scan_footprint_parry", |b| {
            b.iter(|| {
                let (o, dirs) = &scans[k % scans.len()];
                k += 1;
                world.scan_footprint_parry(o, dirs, RANGE_M, footprint, &mut out, &mut scratch);
                black_box(out[0])
            })
        });
        group.bench_function("grid_cast_ray", |b| {
            b.iter(|| {
                let (o, dirs) = &scans[k % scans.len()];
                k += 1;
                dirs.iter()
                    .map(|d| world.cast_ray(o, d, RANGE_M, &mut scratch))
                    .sum::<f32>()
            })
        });
        let bvh = BvhIndex::new(&world);
        group.bench_function("bvh", |b| {
            b.iter(|| {
                let (o, dirs) = &scans[k % scans.len()];
                k += 1;
                dirs.iter()
                    .map(|d| bvh.cast_ray(o, d, RANGE_M))
                    .sum::<f32>()
            })
        });
        group.sample_size(10);
        group.bench_function("brute_force", |b| {
            b.iter(|| {
                let (o, dirs) = &scans[k % scans.len()];
                k += 1;
                dirs.iter()
                    .map(|d| world.cast_ray_brute_force(o, d, RANGE_M))
                    .sum::<f32>()
            })
        });
        group.finish();
    }
}

fn bench_generate(c: &mut Criterion) {
    let mut group = c.benchmark_group("generate");
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(300));
    group.measurement_time(Duration::from_secs(2));
    for kind in EnvKind::ALL {
        let scenario = kind.scenario();
        group.bench_function(BenchmarkId::from_parameter(format!("ENV-{kind}")), |b| {
            b.iter(|| black_box(generate(&scenario, WORLD_SEED, Knobs::default())))
        });
    }
    let scenario = EnvKind::IV.scenario();
    group.bench_function("ENV-IV+bvh", |b| {
        b.iter(|| {
            let world = generate(&scenario, WORLD_SEED, Knobs::default());
            black_box(BvhIndex::new(&world).cast_ray(&Point3::origin(), &Vector3::x(), RANGE_M))
        })
    });
    group.finish();
}

/// A map of the buildings on a flight: rastering ENV-IV's footprints for
/// the alignment (once a flight) and one new hit cell's votes (once a
/// distinct cell the beams hit), beside the world's generation.
fn bench_prior(c: &mut Criterion) {
    let world = world_of(EnvKind::IV);
    let prior = PriorMap::of_world(&world, [0.0, 0.0]);
    // What the mapper keeps: hits within 2 m of the flight altitude.
    let mut scratch = Scratch::default();
    let mut hits = Vec::new();
    for (p, dirs) in scans(&world, 512, 22) {
        for d in &dirs {
            let r = world.cast_ray(&p, d, RANGE_M, &mut scratch);
            let q = p + d * r;
            if r < 0.98 * RANGE_M && (q.z - p.z).abs() <= 2.0 {
                hits.push([q.x, q.y]);
            }
        }
    }
    eprintln!(
        "prior: {} buildings, {} hits from 512 scans",
        prior.buildings.len(),
        hits.len()
    );
    let mut group = c.benchmark_group("prior");
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(300));
    group.measurement_time(Duration::from_secs(2));
    group.bench_function("aligner_new/ENV-IV", |b| {
        b.iter(|| black_box(Aligner::new(&prior, None)))
    });
    // A mission's map: 250 m between start and goal, 200 m round them.
    let mission = Some([[-325.0, -325.0], [325.0, 325.0]]);
    group.bench_function("aligner_new/ENV-IV-mission", |b| {
        b.iter(|| black_box(Aligner::new(&prior, mission)))
    });
    group.throughput(Throughput::Elements(hits.len() as u64));
    group.bench_function("add_hits/ENV-IV", |b| {
        b.iter_batched(
            || Aligner::new(&prior, None),
            |mut a| {
                for &h in &hits {
                    a.add_hit(h);
                }
                black_box(a.better_shift([0, 0]))
            },
            criterion::BatchSize::LargeInput,
        )
    });
    group.finish();
}

criterion_group!(
    benches,
    bench_env_steps,
    bench_rays,
    bench_generate,
    bench_prior
);
criterion_main!(benches);
