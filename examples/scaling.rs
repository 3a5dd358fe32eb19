//! One cell of the scaling table (docs/benchmarks.md, "Scaling"): generates
//! one world and measures what it costs, printing one JSON line.
//!
//! `cargo run --release --example scaling -- --env IV --scale 100 --density 1`
//!
//! - `generate_s`: wall time of `world::generate` (seed 1);
//! - `world_mib`: resident memory the world adds (VmRSS after minus before,
//!   the world alive), `peak_mib`: the process's peak (VmHWM);
//! - `step_us`: one `Env::step` in that world, median of 5 batches of
//!   `--steps` steps, with the fixed seeded wandering actions of
//!   `benches/env_steps.rs`, restarting at the next of 64 free start/goal
//!   pairs when an episode ends (no world generated inside the timing).
//!
//! `scripts/scaling.sh` runs it over the table's cells next to `eval`.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use navbridge::env::{Env, EnvConfig, EpisodeSpec};
use navbridge::vehicle::Action;
use navbridge::world::generate::Knobs;
use navbridge::world::{generate, EnvKind, Scratch, World};

/// The table's cell: which world, how large, how dense.
#[derive(clap::Parser, Debug)]
struct Args {
    /// Environment (I, II, III, IV).
    #[arg(long, default_value = "IV")]
    env: EnvKind,
    /// Area multiplier (the ENVs are 1 km²).
    #[arg(long, default_value_t = 1.0)]
    scale: f32,
    /// Density multiplier.
    #[arg(long, default_value_t = 1.0)]
    density: f32,
    /// Steps per timed batch.
    #[arg(long, default_value_t = 20_000)]
    steps: usize,
}

/// A `/proc/self/status` field in MiB (Linux).
fn status_mib(field: &str) -> Result<f64> {
    let text = std::fs::read_to_string("/proc/self/status").context("/proc/self/status")?;
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix(field) {
            let kib: f64 = rest
                .trim_start_matches(':')
                .trim()
                .trim_end_matches("kB")
                .trim()
                .parse()?;
            return Ok(kib / 1024.0);
        }
    }
    bail!("no {field} in /proc/self/status")
}

/// Start/goal pairs 100-300 m apart, both with 3 m clear around them.
fn episode_specs(world: &World, n: usize, seed: u64) -> Vec<EpisodeSpec> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut scratch = Scratch::default();
    let [hx, hy] = world.half_extent;
    let mut specs = Vec::with_capacity(n);
    let mut free = |p: Point3<f32>| {
        p.x.abs() < hx - 10.0
            && p.y.abs() < hy - 10.0
            && world.sphere_is_free(&p, 3.0, &mut scratch)
    };
    while specs.len() < n {
        let start = Point3::new(
            rng.random_range(-hx + 20.0..hx - 20.0),
            rng.random_range(-hy + 20.0..hy - 20.0),
            rng.random_range(3.0..20.0),
        );
        let dist = rng.random_range(100.0..300.0f32);
        let bearing = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        let goal = Point3::new(
            start.x + dist * bearing.cos(),
            start.y + dist * bearing.sin(),
            rng.random_range(3.0..20.0),
        );
        if free(start) && free(goal) {
            specs.push(EpisodeSpec {
                seed: specs.len() as u64,
                scenario: 0,
                world_seed: 1,
                start,
                heading: rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
                goal,
            });
        }
    }
    specs
}

/// Median µs per `Env::step` over 5 batches of `steps` steps.
fn step_us(kind: EnvKind, world: Arc<World>, knobs: Knobs, steps: usize) -> Result<f64> {
    let specs = episode_specs(&world, 64, 11);
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let actions: Vec<Action> = (0..4096)
        .map(|_| {
            [
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.3..1.0),
                rng.random_range(-0.3..0.3),
            ]
        })
        .collect();
    let mut env = Env::paper(EnvConfig::default(), &[kind], knobs)?;
    let (mut next_spec, mut next_action) = (0, 0);
    env.reset_in(world.clone(), specs[0].clone());
    let mut batch = || -> Result<f64> {
        let t = Instant::now();
        for _ in 0..steps {
            let r = env.step(actions[next_action % actions.len()])?;
            next_action += 1;
            if r.outcome.is_done() {
                next_spec += 1;
                env.reset_in(world.clone(), specs[next_spec % specs.len()].clone());
            }
        }
        Ok(t.elapsed().as_secs_f64() * 1e6 / steps as f64)
    };
    batch()?; // warm-up
    let mut times = (0..5).map(|_| batch()).collect::<Result<Vec<f64>>>()?;
    times.sort_by(f64::total_cmp);
    Ok(times[2])
}

fn main() -> Result<()> {
    let a: Args = clap::Parser::parse();
    let knobs = Knobs {
        density: a.density,
        scale: a.scale,
    }
    .validated()?;
    let scenario = a.env.scenario();
    let before = status_mib("VmRSS")?;
    let t = Instant::now();
    let world = generate(&scenario, 1, knobs);
    let generate_s = t.elapsed().as_secs_f64();
    let world_mib = status_mib("VmRSS")? - before;
    let peak_mib = status_mib("VmHWM")?;
    let obstacles = world.obstacles().len();
    let area_km2 = world.area_m2() / 1e6;
    let step = step_us(a.env, Arc::new(world), knobs, a.steps)?;
    println!(
        "{}",
        serde_json::json!({
            "env": format!("ENV-{}", a.env),
            "scale": a.scale,
            "density": a.density,
            "area_km2": area_km2,
            "obstacles": obstacles,
            "generate_s": generate_s,
            "world_mib": world_mib,
            "peak_mib": peak_mib,
            "step_us": step,
        })
    );
    Ok(())
}
