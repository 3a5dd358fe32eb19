//! `navbridge demo`: SITL and bridge over loopback UDP, one mission, a
//! picture, exit 0 on success.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;

use navbridge::demo::{self, DemoConfig, DemoReport};
use navbridge::fsutil;
use navbridge::sitl::SitlConfig;
use navbridge::world::{EnvKind, Scenario};

use super::common::{self, Autopilot, ControllerArgs, RealismArg, ResponseArg};
use super::security::SigningArgs;

/// SITL + bridge over loopback UDP: one mission, a picture, exit 0 on success.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Environment I, II, III or IV.
    #[arg(long, default_value = "I")]
    env: String,
    /// A scenario file (TOML, see sitl/) instead of a built-in environment.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Episode seed. The default, 1, is a mission the bundled FRSVG(0)
    /// flies (docs/deploy.md, "The demo's mission", says why not 0); the
    /// harness's rates are `eval`'s to give.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    controller: ControllerArgs,
    /// Autopilot flavour of the SITL: px4 or ardupilot.
    #[arg(long, value_enum, ignore_case = true, default_value = "px4")]
    autopilot: Autopilot,
    /// Vehicle response: ideal or lag (default: the realism's).
    #[arg(long, value_enum)]
    response: Option<ResponseArg>,
    #[command(flatten)]
    realism: RealismArg,
    /// Simulated seconds per wall second.
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    speed: f32,
    /// Where to write the trajectory picture.
    #[arg(long, default_value = "out/demo.png")]
    png: PathBuf,
    /// Both ends sign with this key (see `fly --signing-key`).
    #[command(flatten)]
    signing: SigningArgs,
    /// The bridge sends OBSTACLE_DISTANCE to the SITL (as `fly --forward-obstacles`).
    #[arg(long)]
    forward_obstacles: bool,
    /// The bridge shows the controller the mission's buildings before it
    /// flies, as `sitl --prior-map` + `fly --prior-map` (docs/prior-map.md).
    #[arg(long)]
    known_buildings: bool,
}

/// Flies the mission, prints both sides' summaries; exit 0 on success.
pub fn run(a: Args) -> Result<ExitCode> {
    let scenario = match &a.scenario {
        Some(path) => Scenario::load(path)?,
        None => a.env.parse::<EnvKind>()?.scenario(),
    };
    let mut sitl = SitlConfig::new(scenario, a.seed);
    sitl.flavour = a.autopilot.into();
    sitl.env = a.realism.apply(sitl.env)?;
    sitl.response = a
        .response
        .map_or_else(|| sitl.env.realism().response(), Into::into);
    sitl.speed = a.speed;
    sitl.signing = a.signing.setup()?;
    let controller = a.controller.blind_choice()?.build(&sitl.env)?;
    let controller = a.controller.wrap(controller, &sitl.env);
    if let Some(dir) = a.png.parent().filter(|d| !d.as_os_str().is_empty()) {
        common::create_dir(dir)?;
    }
    fsutil::check_writable(&a.png)?;
    println!("controller: {}", controller.name());
    let cfg = DemoConfig {
        sitl,
        png: Some(a.png.clone()),
        time_limit_s: 400.0,
        forward_obstacles: a.forward_obstacles,
        no_progress_after_s: a.controller.aids().no_progress_after_s(),
        known_buildings: a.known_buildings,
    };
    let r = common::runtime()?.block_on(demo::run(cfg, controller, common::signals()))?;
    print_report(&r);
    Ok(if r.success() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn print_report(r: &DemoReport) {
    print!("{}", r.mission.describe());
    common::print_flight(&r.flight);
    println!(
        "simulator: {:.1} m flown in {:.0} s, goal {}, {}",
        r.sitl.path_length_m,
        r.sitl.sim_time_s,
        if r.sitl.reached_goal {
            "reached"
        } else {
            "not reached"
        },
        common::collision_text(r.sitl.collision.as_deref()),
    );
    if r.sitl.obstacles.received > 0 {
        println!("simulator: {}", r.sitl.obstacles.summary());
    }
    if let Some(p) = &r.png {
        println!("wrote {}", p.display());
    }
    println!("demo: {}", if r.success() { "SUCCESS" } else { "FAILED" });
}
