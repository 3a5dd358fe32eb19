//! navbridge: fly a multirotor through large, cluttered, unknown 3D worlds
//! with a ring of rangefinders, a goal and a learned recurrent policy.
//!
//! The library holds everything the binary does: the world and its
//! generators ([`world`]), the vehicle ([`vehicle`]), the beams
//! ([`sensing`]), the one observation builder ([`observation`]), the reward
//! ([`reward`]), episodes ([`env`]), controllers ([`controller`],
//! [`reactive`]), and the evaluation harness ([`eval`]) with its pictures
//! ([`plot`]); learning ([`learn`]: FRSVG(0), RSVG(0), DDPG) and the frozen
//! policies it makes ([`policy`]); the MAVLink edge ([`link`]), the SITL emulator ([`sitl`]),
//! what may be known of a place before the flight ([`prior`]: its buildings' footprints),
//! the companion-computer bridge ([`bridge`]) with its missions ([`mission`]), the [`serve`] daemon, and the loopback [`demo`].
//! Shared file helpers are in [`fsutil`], error types in [`error`], the
//! Wilson interval every rate is reported with in [`stats`].
//! docs/architecture.md shows how data flows between them.
#![deny(unused_must_use)]
#![warn(missing_docs)]

pub mod bridge;
pub mod bug;
pub mod controller;
pub mod demo;
pub mod env;
pub mod error;
pub mod escape;
pub mod eval;
pub mod fsutil;
pub mod governor;
pub mod learn;
pub mod link;
pub mod mapper;
pub mod mission;
pub mod observation;
pub mod oracle;
pub mod plot;
pub mod policy;
pub mod prior;
pub mod progress;
pub mod ranges;
pub mod reactive;
pub mod realism;
pub mod reward;
pub mod seed;
pub mod sensing;
pub mod serve;
pub mod sitl;
pub mod stats;
pub mod vehicle;
pub mod window;
pub mod world;

/// Whether `err` (one link of an error chain) is the user's fault: bad
/// input that deserves exit code 2 rather than a runtime failure. The one
/// place that knows which library error types carry that verdict.
pub fn is_input_error(err: &(dyn std::error::Error + 'static)) -> bool {
    use error::Blame;
    let blame: Option<&dyn Blame> = err
        .downcast_ref::<error::InputError>()
        .map(|e| e as &dyn Blame)
        .or_else(|| {
            err.downcast_ref::<policy::PolicyError>()
                .map(|e| e as &dyn Blame)
        })
        .or_else(|| {
            err.downcast_ref::<learn::train::LearnError>()
                .map(|e| e as &dyn Blame)
        })
        .or_else(|| {
            err.downcast_ref::<bridge::BridgeError>()
                .map(|e| e as &dyn Blame)
        })
        .or_else(|| err.downcast_ref::<env::EnvError>().map(|e| e as &dyn Blame));
    blame.is_some_and(Blame::is_input)
}
