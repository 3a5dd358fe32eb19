//! The subcommands, one module each: its flags (`Args`) and its `run`.
//! `world` and `eval` drive the simulation core, `train` the learners,
//! `sitl`, `fly`, `serve` and `demo` the MAVLink edge.

pub mod common;
pub mod demo;
pub mod eval;
pub mod fly;
pub mod security;
pub mod serve;
pub mod sitl;
pub mod train;
pub mod world;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// The command line.
#[derive(Parser, Debug)]
#[command(
    name = "navbridge",
    version,
    about = "Fly a drone through cluttered 3D worlds with a learned recurrent policy, over MAVLink"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Generate a world and draw its top view.
    World(world::Args),
    /// Evaluate a controller over many episodes (the paper's Table I).
    Eval(eval::Args),
    /// The SITL emulator: a MAVLink vehicle (PX4 or ArduPilot flavour) flying in a generated world.
    Sitl(sitl::Args),
    /// The bridge: fly a vehicle to a goal over MAVLink with a controller.
    Fly(fly::Args),
    /// The daemon: wait for goals and mission starts from the ground station, fly them, reconnect after link loss.
    Serve(serve::Args),
    /// SITL + bridge over loopback UDP: one mission, a picture, exit 0 on success.
    Demo(demo::Args),
    /// Train a policy (FRSVG(0), RSVG(0) or DDPG) and write it to DIR.
    Train(train::Args),
}

impl Cli {
    /// Runs the chosen subcommand.
    pub fn run(self) -> anyhow::Result<ExitCode> {
        match self.command {
            Command::World(a) => world::run(a),
            Command::Eval(a) => eval::run(a),
            Command::Sitl(a) => sitl::run(a),
            Command::Fly(a) => fly::run(a),
            Command::Serve(a) => serve::run(a),
            Command::Demo(a) => demo::run(a),
            Command::Train(a) => train::run(a),
        }
    }
}
