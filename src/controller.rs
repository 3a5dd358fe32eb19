//! The one interface every way of flying shares: the reactive baseline, the
//! learned policies, and whatever the bridge runs on a real vehicle. A
//! controller sees only observations (never the world), and carries whatever
//! memory it has itself; the one exception is the oracle, which is given
//! the map and the true state through two hooks that every other
//! controller ignores ([`Controller::plan_episode`],
//! [`Controller::see_state`]). The mapper is shown the vehicle's own
//! estimate of its state ([`Controller::see_estimate`]), which `eval` and
//! `fly` both have, and, where they are known before the flight, the
//! buildings' footprints ([`Controller::see_prior`]). [`Choice`] is how a command picks one.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::bug::Bug;
use crate::env::{Env, EnvConfig, EpisodeSpec};
use crate::error::InputError;
use crate::mapper::Mapper;
use crate::observation::Observation;
use crate::oracle::{self, Band, OracleConfig};
use crate::policy::{Policy, PolicyError};
use crate::prior::PriorMap;
use crate::reactive::Reactive;
use crate::vehicle::{Action, VehicleState};
use crate::world::World;

/// Maps observations to actions, one step at a time.
pub trait Controller: Send {
    /// Forgets everything about the previous episode.
    fn reset(&mut self);
    /// Takes the flight back after the bridge held the vehicle (its inputs
    /// went stale): what it remembers of its motion is wrong, what it has
    /// sensed of the world is not. By default it forgets everything, as
    /// [`Controller::reset`]; the mapper keeps its map.
    fn resume(&mut self) {
        self.reset();
    }
    /// Seeds whatever randomness the controller has for the episode about
    /// to start (called after `reset`), so that a stochastic controller
    /// flies the same episode the same way. Deterministic ones ignore it.
    fn seed_episode(&mut self, _seed: u64) {}
    /// Shows the whole map and the mission before the episode flies (after
    /// `seed_episode`): only the oracle looks; controllers that fly blind
    /// ignore it, so nothing they do depends on the map.
    fn plan_episode(&mut self, _world: &Arc<World>, _spec: &EpisodeSpec, _band: Band) {}
    /// Shows the vehicle's true state before each `act`: only the oracle's
    /// path follower looks; the others act on the observation alone.
    fn see_state(&mut self, _state: &VehicleState) {}
    /// Shows the vehicle's own estimate of its state before each `act`
    /// (after `see_state`): the pose the observation was built from, as
    /// the env's realism draws it ([`crate::env::Env::believed_state`]) or
    /// as `fly` reads it from telemetry. The mapper puts its ranges on a
    /// map by it; the others ignore it.
    fn see_estimate(&mut self, _believed: &VehicleState) {}
    /// Shows what is known of the place before the flight (the buildings'
    /// footprints, [`crate::prior`]), in the frame of the estimate: the
    /// mapper marks it on its map; the others ignore it. Not the episode's
    /// memory: `reset` keeps it, the next call replaces it.
    fn see_prior(&mut self, _prior: &Arc<PriorMap>) {}
    /// Whether it steers by the true state it is shown (the oracle)
    /// rather than by the estimate in the observation: the env then
    /// judges its arrival on the truth ([`crate::env::Env::judge_arrival_on_truth`]).
    fn flies_on_true_pose(&self) -> bool {
        false
    }
    /// The action for this step's observation.
    fn act(&mut self, observation: &Observation) -> Action;
    /// The action the vehicle flew after this step's `act`, when it was
    /// not this controller's: a labeller (`[demos] label_by`) acts on
    /// another's flight, and what it integrates from its own commands
    /// (the reactive rule's believed speed) must follow the flown ones.
    fn flown(&mut self, _action: &Action) {}
    /// A short name for reports ("reactive", "frsvg0", ...).
    fn name(&self) -> String;
}

/// Shows `c` what `env` knows of the step about to be flown, before its
/// `act`: the true state (the oracle's) and the vehicle's estimate (the
/// mapper's). Every loop that flies a controller in the env calls it.
pub fn show_step(c: &mut dyn Controller, env: &Env) {
    c.see_state(env.state());
    c.see_estimate(env.believed_state());
}

/// What may be added round the controller that flies (`--escape`,
/// `--governor`): the mapper's escape inside ([`crate::escape`]), the
/// speed governor outside ([`crate::governor`]), so that the governor caps
/// whichever of the two flies. The same in `eval`, `fly`, `demo`, `serve`
/// and Python's `evaluate`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Aids {
    /// Hand a stalled flight to the mapper braking through the loop.
    pub escape: bool,
    /// Cap the speed at what the velocity loop stops short of the beams ahead.
    pub governor: bool,
    /// With the escape: the controller flies towards the escape's planned
    /// path rather than straight at the goal ([`crate::escape`]).
    pub guide: bool,
}

impl Aids {
    /// Refuses the guide without the escape, whose mapper it steers by;
    /// `guide` and `escape` name the two as the caller spells them.
    pub fn check(self, guide: &str, escape: &str) -> Result<(), InputError> {
        if self.guide && !self.escape {
            return Err(InputError::invalid(
                guide,
                format!("needs {escape}: it steers by the escape's mapper"),
            ));
        }
        Ok(())
    }

    /// `fly`'s default give-up time under these aids, vehicle seconds
    /// (`--no-progress-after` overrides it).
    pub fn no_progress_after_s(self) -> f32 {
        if self.escape {
            crate::progress::ESCAPING_NO_PROGRESS_AFTER_S
        } else {
            crate::progress::NO_PROGRESS_AFTER_S
        }
    }

    /// `controller` with these aids for `env`'s vehicle.
    pub fn wrap(self, controller: Box<dyn Controller>, env: &EnvConfig) -> Box<dyn Controller> {
        let escaping = if self.escape {
            crate::escape::Escape::wrap(controller, env, self.guide)
        } else {
            controller
        };
        if self.governor {
            crate::governor::Governed::wrap(escaping, env)
        } else {
            escaping
        }
    }
}

/// The policy that flies when no controller is named: FRSVG(0) as shipped,
/// built into the binary ([`Policy::bundled`]).
pub const BUNDLED_POLICY: &str = crate::policy::BUNDLED_PATH;

/// The `--controller` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Kind {
    /// The reactive baseline (no learning, no memory).
    Reactive,
    /// The Bug baseline: the reactive rule plus boundary following, with
    /// five numbers of memory (no learning).
    Bug,
    /// A learned policy from --policy FILE.
    Policy,
    /// The oracle: plans on the whole map, follows its path (`eval` only).
    Oracle,
    /// The mapping baseline: plans on a map of its own range readings
    /// placed by its pose estimate, flies the path with the reactive rule.
    Mapper,
    /// The mapper braking through the vehicle's velocity loop: faster in
    /// the cities, more crashes in the forests.
    MapperLoop,
}

/// Which controller flies: what `--controller` and `--policy` asked for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Choice {
    /// The reactive baseline.
    Reactive,
    /// The Bug baseline.
    Bug,
    /// A policy file the user named.
    Policy(PathBuf),
    /// [`BUNDLED_POLICY`], built into the binary.
    Bundled,
    /// The oracle (needs the simulator's map: `eval` only).
    Oracle,
    /// The mapping baseline.
    Mapper,
    /// The mapper braking through the velocity loop.
    MapperLoop,
}

/// A loaded controller that can be copied, one per worker.
#[derive(Debug, Clone)]
pub enum Flier {
    /// The reactive baseline.
    Reactive(Reactive),
    /// The Bug baseline.
    Bug(Bug),
    /// The oracle's planner and path follower (boxed: its tracker's state
    /// is large beside the reactive controller).
    Oracle(Box<oracle::Follower>),
    /// The mapping baseline (boxed: its map is large).
    Mapper(Box<Mapper>),
    /// A policy and the file it came from.
    Policy {
        /// Its weights file.
        path: PathBuf,
        /// The policy, ready to fly (boxed: it is large beside the reactive controller).
        policy: Box<Policy>,
    },
}

impl Choice {
    /// The choice that `--controller` and `--policy` make together; a
    /// policy file alone means `policy`, neither means [`Choice::Bundled`].
    pub fn from_flags(kind: Option<Kind>, policy: Option<PathBuf>) -> Result<Choice, InputError> {
        match (kind, policy) {
            (None, None) => Ok(Choice::Bundled),
            (Some(Kind::Reactive), None) => Ok(Choice::Reactive),
            (Some(Kind::Bug), None) => Ok(Choice::Bug),
            (Some(Kind::Oracle), None) => Ok(Choice::Oracle),
            (Some(Kind::Mapper), None) => Ok(Choice::Mapper),
            (Some(Kind::MapperLoop), None) => Ok(Choice::MapperLoop),
            (Some(Kind::Policy) | None, Some(p)) => Ok(Choice::Policy(p)),
            (Some(Kind::Policy), None) => Err(InputError::invalid(
                "--controller",
                "`policy` needs --policy FILE",
            )),
            (
                Some(
                    k @ (Kind::Reactive
                    | Kind::Bug
                    | Kind::Oracle
                    | Kind::Mapper
                    | Kind::MapperLoop),
                ),
                Some(_),
            ) => {
                let name = clap::ValueEnum::to_possible_value(&k).map(|v| v.get_name().to_owned());
                Err(InputError::invalid(
                    "--policy",
                    format!("given with --controller {}", name.unwrap_or_default()),
                ))
            }
        }
    }

    /// Loads the controller for the episodes of `env`; a policy must have
    /// been made for them ([`crate::policy::PolicyCard::check_env`]).
    pub fn load(&self, env: &EnvConfig) -> Result<Flier, PolicyError> {
        let (path, policy) = match self {
            Choice::Reactive => return Ok(Flier::Reactive(Reactive::for_env(env))),
            Choice::Bug => return Ok(Flier::Bug(Bug::for_env(env))),
            Choice::Oracle => {
                let f = oracle::Follower::for_env(env, OracleConfig::default());
                return Ok(Flier::Oracle(Box::new(f)));
            }
            Choice::Mapper => return Ok(Flier::Mapper(Box::new(Mapper::for_env(env)))),
            Choice::MapperLoop => {
                return Ok(Flier::Mapper(Box::new(Mapper::braking_through_loop(env))))
            }
            Choice::Policy(p) => (p.as_path(), Policy::load(p)?),
            Choice::Bundled => (Path::new(BUNDLED_POLICY), Policy::bundled()?),
        };
        policy.card().check_env(path, env)?;
        Ok(Flier::Policy {
            path: path.to_path_buf(),
            policy: Box::new(policy),
        })
    }

    /// Refuses the oracle where no simulator exists (`fly`, `demo`,
    /// `serve`: the controller flies over MAVLink on what the vehicle
    /// senses and estimates, and only the oracle needs the world's map).
    pub fn check_flies_blind(&self) -> Result<(), InputError> {
        match self {
            Choice::Oracle => Err(InputError::invalid(
                "--controller",
                "`oracle` plans on the simulator's map, so it flies only in `eval`",
            )),
            _ => Ok(()),
        }
    }

    /// Refuses the planners as the controller that `--escape` (`flag`:
    /// the flag's name where it is given) hands to the mapper when it
    /// stalls ([`crate::escape`]): a planner has no stall to escape by
    /// another one.
    pub fn check_escapable(&self, flag: &str) -> Result<(), InputError> {
        match self {
            Choice::Oracle | Choice::Mapper | Choice::MapperLoop => Err(InputError::invalid(
                flag,
                "hands a stalled controller to the mapper: give it a policy, `reactive` or `bug`, not a planner",
            )),
            _ => Ok(()),
        }
    }

    /// [`Choice::load`], boxed for a single flight.
    pub fn build(&self, env: &EnvConfig) -> Result<Box<dyn Controller>, PolicyError> {
        Ok(self.load(env)?.boxed())
    }
}

impl Flier {
    /// A fresh copy to fly.
    pub fn boxed(&self) -> Box<dyn Controller> {
        match self {
            Flier::Reactive(r) => Box::new(r.clone()),
            Flier::Bug(b) => Box::new(b.clone()),
            Flier::Oracle(o) => o.clone(),
            Flier::Mapper(m) => m.clone(),
            Flier::Policy { policy, .. } => Box::new(Policy::clone(policy)),
        }
    }

    /// What an evaluation report calls it: (`policy`, `algo`), the file
    /// and the card's algorithm, or "reactive" twice.
    pub fn report_names(&self) -> (String, String) {
        match self {
            Flier::Policy { path, policy } => {
                (path.display().to_string(), policy.card().algorithm.clone())
            }
            Flier::Reactive(_) => ("reactive".to_string(), "reactive".to_string()),
            Flier::Bug(_) => ("bug".to_string(), "bug".to_string()),
            Flier::Oracle(_) => ("oracle".to_string(), "oracle".to_string()),
            Flier::Mapper(m) => (m.name(), m.name()),
        }
    }

    /// The policy, if this is one.
    pub fn policy(&self) -> Option<&Policy> {
        match self {
            Flier::Reactive(_) | Flier::Bug(_) | Flier::Oracle(_) | Flier::Mapper(_) => None,
            Flier::Policy { policy, .. } => Some(&**policy),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_combine_into_one_choice() {
        let p = || Some(PathBuf::from("p.safetensors"));
        assert_eq!(Choice::from_flags(None, None).unwrap(), Choice::Bundled);
        assert_eq!(
            Choice::from_flags(Some(Kind::Reactive), None).unwrap(),
            Choice::Reactive
        );
        assert_eq!(
            Choice::from_flags(None, p()).unwrap(),
            Choice::Policy("p.safetensors".into())
        );
        assert_eq!(
            Choice::from_flags(Some(Kind::Policy), p()).unwrap(),
            Choice::Policy("p.safetensors".into())
        );
        let e = Choice::from_flags(Some(Kind::Policy), None).unwrap_err();
        assert!(e.to_string().contains("--controller"), "{e}");
        let e = Choice::from_flags(Some(Kind::Reactive), p()).unwrap_err();
        assert!(e.to_string().contains("--policy"), "{e}");
        assert_eq!(
            Choice::from_flags(Some(Kind::Bug), None).unwrap(),
            Choice::Bug
        );
        let e = Choice::from_flags(Some(Kind::Bug), p()).unwrap_err();
        assert!(e.to_string().contains("--controller bug"), "{e}");
        assert!(Choice::Bug.check_flies_blind().is_ok());
        assert!(Choice::MapperLoop.check_flies_blind().is_ok());
        let e = Choice::Oracle.check_flies_blind().unwrap_err();
        assert!(e.to_string().contains("`oracle`"), "{e}");
    }

    #[test]
    fn reactive_needs_no_file() {
        let env = EnvConfig::default();
        let c = Choice::Reactive.build(&env).unwrap();
        assert_eq!(c.name(), "reactive");
        let names = Choice::Reactive.load(&env).unwrap().report_names();
        assert_eq!(names, ("reactive".into(), "reactive".into()));
        let names = Choice::Bug.load(&env).unwrap().report_names();
        assert_eq!(names, ("bug".into(), "bug".into()));
        let names = Choice::Bundled.load(&env).unwrap().report_names();
        assert_eq!(names, (BUNDLED_POLICY.into(), "frsvg0".into()));
    }
}
