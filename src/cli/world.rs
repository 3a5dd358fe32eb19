//! `navbridge world`: generate a world and draw its top view.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;

use navbridge::error::InputError;
use navbridge::plot::MapPlot;
use navbridge::world::{generate, WorldStats};

use super::common::WorldArgs;

/// Generate a world and draw its top view.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    world: WorldArgs,
    /// World seed.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    seed: u64,
    /// Where to write the PNG.
    #[arg(long)]
    png: PathBuf,
    /// Picture size in pixels (square).
    #[arg(long, default_value_t = 1200)]
    size: u32,
}

/// Prints the world's obstacle counts and writes its picture.
pub fn run(a: Args) -> Result<ExitCode> {
    let scenario = a.world.scenario()?;
    let knobs = a.world.knobs()?;
    if !(64..=8192).contains(&a.size) {
        return Err(
            InputError::invalid("--size", format!("{} px is outside [64, 8192]", a.size)).into(),
        );
    }
    let world = generate(&scenario, a.seed, knobs);
    let mut counts = BTreeMap::new();
    for o in world.obstacles() {
        *counts.entry(format!("{:?}", o.family)).or_insert(0usize) += 1;
    }
    println!(
        "{}: {:.2} km², {} obstacle shapes, coverage {:.1} %",
        world.name,
        world.area_m2() / 1e6,
        world.obstacles().len(),
        100.0 * world.coverage()
    );
    for (k, v) in counts {
        println!("  {k:<10} {v}");
    }
    let st = WorldStats::of(&world);
    println!(
        "  built area {:.1} % (buildings' footprints, union, {} m raster); stems in stands {} (median {:.0} per ha within 8 m of each); cylinders {:.0} per ha; operating band {}",
        100.0 * st.built_area,
        st.raster_m,
        st.stand_stems,
        st.stems_per_ha,
        st.cylinders_per_ha,
        match world.fence() {
            Some(top) => format!("0-{top} m AGL (above: fence collision)"),
            None => format!("0-{} m (the ceiling)", world.ceiling),
        }
    );
    MapPlot {
        world: &world,
        title: format!(
            "{} seed {} density {} scale {}",
            world.name, a.seed, knobs.density, knobs.scale
        ),
        start_goal: None,
        tracks: vec![],
        view: None,
        size_px: (a.size, a.size),
    }
    .render_png(&a.png)?;
    println!("wrote {}", a.png.display());
    Ok(ExitCode::SUCCESS)
}
