//! What one oracle plan costs, today's planner beside the planner of main
//! 6c12fab (`legacy.rs`), on the same missions in the same process:
//!
//! `cargo run --release --bin oracle_cost -- EPISODES FILE...`
//!
//! (A binary, not an example: examples build the dev-dependencies too,
//! and with them a second copy of the crate.)
//!
//! Per scenario file, the missions `eval --scenario FILE --seed 0` flies
//! (episode seeds `eval_episode_seed(0, 0, i)`); each is planned by both,
//! one after the other, on one thread. Every segment of every returned
//! path is checked by `World::sweep_sphere` at the inflated radius
//! (vehicle radius + margin) in the planner's 8 m pieces, and whole at
//! the vehicle radius; `grazing` counts the segments that one
//! whole-segment sweep at the inflated radius finds touching (parry's
//! tolerance on long grazing sweeps). Prints per file the mean, median and
//! largest plan time of each, and today's path length over the old one.
//! `ORACLE_COST_ONLY=old` (or `new`) runs one of them (for a profiler).

mod legacy;

use std::time::Instant;

use anyhow::{bail, Context, Result};
use nalgebra::Point3;

use navbridge::env::{Env, EnvConfig};
use navbridge::oracle::{self, Band, OracleConfig};
use navbridge::seed::eval_episode_seed;
use navbridge::world::generate::Knobs;
use navbridge::world::{Scenario, Scratch, World};

/// The old planner's configuration (its defaults at 6c12fab).
fn legacy_config() -> OracleConfig {
    OracleConfig {
        cell_m: 1.0,
        margin_m: 0.3,
        region_margin_m: 25.0,
        regions: 3,
        max_cells: 64_000_000,
        ..OracleConfig::default()
    }
}

/// Whether every segment of `points` is clear for a ball of `r`, swept in
/// the planner's 8 m pieces.
fn sound(world: &World, points: &[Point3<f32>], r: f32, s: &mut Scratch) -> bool {
    points
        .windows(2)
        .all(|w| legacy::clear(world, s, &w[0], &w[1], r))
}

/// Segments of `points` that one whole-segment sweep of radius `r` finds
/// touching something (parry's tolerance on long grazing sweeps).
fn grazing(world: &World, points: &[Point3<f32>], r: f32, s: &mut Scratch) -> usize {
    points
        .windows(2)
        .filter(|w| world.sweep_sphere(&w[0], &w[1], r, s).is_some())
        .count()
}

fn stats(ms: &mut [f64]) -> (f64, f64, f64) {
    ms.sort_by(f64::total_cmp);
    let mean = ms.iter().sum::<f64>() / ms.len() as f64;
    (mean, ms[ms.len() / 2], ms[ms.len() - 1])
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((n, files)) = args.split_first() else {
        bail!("usage: oracle_cost EPISODES FILE...");
    };
    let n: usize = n.parse().context("EPISODES")?;
    let cfg = EnvConfig::default();
    let radius = cfg.vehicle.radius_m;
    let new_cfg = OracleConfig::default();
    let old_cfg = legacy_config();
    // For profiling one of them: ORACLE_COST_ONLY=old or new.
    let only = std::env::var("ORACLE_COST_ONLY").ok();
    let only = only.as_deref();
    println!(
        "| world | episodes | old mean ms | old p50 | old max | new mean ms | new p50 | new max | speed-up | length new/old mean, max | unsolved old/new | grazing old/new |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for file in files {
        let scenario = Scenario::load(std::path::Path::new(file))?;
        let band = Band::of(&scenario);
        let mut env = Env::new(cfg.clone(), vec![scenario], Knobs::default())?;
        let mut scratch = Scratch::default();
        let (mut old_ms, mut new_ms, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
        let (mut old_none, mut new_none) = (0, 0);
        let (mut old_graze, mut new_graze) = (0, 0);
        for i in 0..n {
            let spec = env.draw(eval_episode_seed(0, 0, i))?;
            let world = env.world().clone();
            let t = Instant::now();
            let old = (only != Some("new"))
                .then(|| legacy::plan(&world, &spec.start, &spec.goal, band, radius, &old_cfg))
                .flatten();
            old_ms.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            let new = (only != Some("old"))
                .then(|| oracle::plan(&world, &spec.start, &spec.goal, band, radius, &new_cfg))
                .flatten();
            new_ms.push(t.elapsed().as_secs_f64() * 1e3);
            let r_old = radius + old_cfg.margin_m;
            let r_new = radius + new_cfg.margin_m;
            if let Some(p) = &old {
                assert!(
                    sound(&world, &p.points, r_old, &mut scratch),
                    "old, {file} #{i}"
                );
                assert_eq!(grazing(&world, &p.points, radius, &mut scratch), 0);
                old_graze += grazing(&world, &p.points, r_old, &mut scratch);
            }
            if let Some(p) = &new {
                assert!(
                    sound(&world, &p.points, r_new, &mut scratch),
                    "new, {file} #{i}"
                );
                assert_eq!(grazing(&world, &p.points, radius, &mut scratch), 0);
                new_graze += grazing(&world, &p.points, r_new, &mut scratch);
                assert_eq!(p.points[0], spec.start);
                assert_eq!(*p.points.last().unwrap(), spec.goal);
            }
            if let (Some(o), Some(p)) = (&old, &new) {
                ratios.push((p.length_m() / o.length_m()) as f64);
            }
            old_none += usize::from(old.is_none());
            new_none += usize::from(new.is_none());
        }
        let (om, o50, omax) = stats(&mut old_ms);
        let (nm, n50, nmax) = stats(&mut new_ms);
        let rmean = ratios.iter().sum::<f64>() / ratios.len().max(1) as f64;
        let rmax = ratios.iter().cloned().fold(0.0, f64::max);
        println!(
            "| {file} | {n} | {om:.1} | {o50:.1} | {omax:.0} | {nm:.1} | {n50:.1} | {nmax:.0} | {:.1}x | {rmean:.4}, {rmax:.4} | {old_none}/{new_none} | {old_graze}/{new_graze} |",
            om / nm
        );
    }
    Ok(())
}
