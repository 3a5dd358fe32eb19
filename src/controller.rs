//! The one interface every way of flying shares: the reactive baseline, the
//! learned policies, and whatever the bridge runs on a real vehicle. A
//! controller sees only observations (never the world), and carries whatever
//! memory it has itself.

use crate::observation::Observation;
use crate::vehicle::Action;

/// Maps observations to actions, one step at a time.
pub trait Controller: Send {
    /// Forgets everything about the previous episode.
    fn reset(&mut self);
    /// Seeds whatever randomness the controller has for the episode about
    /// to start (called after `reset`), so that a stochastic controller
    /// flies the same episode the same way. Deterministic ones ignore it.
    fn seed_episode(&mut self, _seed: u64) {}
    /// The action for this step's observation.
    fn act(&mut self, observation: &Observation) -> Action;
    /// A short name for reports ("reactive", "frsvg0", ...).
    fn name(&self) -> String;
}
