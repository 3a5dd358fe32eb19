//! A controller aimed by the mapper: the inner controller (a policy) flies
//! as it learned to, but the goal bearing it sees is the bearing along the
//! mapper's path on its own map of the ranges, not the straight line to
//! the goal. The policy keeps its local avoidance; the map adds the memory
//! of dead ends that a 32-step recurrent state does not carry.

use std::sync::Arc;

use crate::controller::Controller;
use crate::env::{EnvConfig, EpisodeSpec};
use crate::mapper::Mapper;
use crate::observation::{Normalisation, Observation};
use crate::oracle::Band;
use crate::vehicle::{Action, VehicleState};
use crate::world::World;

/// A controller whose goal bearing is the mapper's path bearing.
pub struct Guided {
    inner: Box<dyn Controller>,
    mapper: Mapper,
    normalisation: Normalisation,
    best_m: f32,
    since_best: u32,
    handed: bool,
    handed_at: f32,
}

impl Guided {
    /// `inner` aimed along [`Mapper::for_env`]'s path.
    pub fn wrap(inner: Box<dyn Controller>, env: &EnvConfig) -> Box<dyn Controller> {
        Box::new(Guided {
            inner,
            mapper: Mapper::braking_through_loop(env),
            normalisation: env.normalisation.clone(),
            best_m: f32::INFINITY,
            since_best: 0,
            handed: false,
            handed_at: 0.0,
        })
    }

    /// [`Guided::wrap`] when `guided`, else `inner` as it is.
    pub fn wrap_if(guided: bool, inner: Box<dyn Controller>, env: &EnvConfig) -> Box<dyn Controller> {
        if guided {
            Guided::wrap(inner, env)
        } else {
            inner
        }
    }
}

impl Controller for Guided {
    fn reset(&mut self) {
        self.inner.reset();
        self.mapper.reset();
        self.best_m = f32::INFINITY;
        self.since_best = 0;
        self.handed = false;
    }
    fn seed_episode(&mut self, seed: u64) {
        self.inner.seed_episode(seed);
    }
    fn plan_episode(&mut self, world: &Arc<World>, spec: &EpisodeSpec, band: Band) {
        self.inner.plan_episode(world, spec, band);
        self.mapper.plan_episode(world, spec, band);
    }
    fn see_state(&mut self, state: &VehicleState) {
        self.inner.see_state(state);
        self.mapper.see_state(state);
    }
    fn flies_on_true_pose(&self) -> bool {
        true
    }
    fn act(&mut self, obs: &Observation) -> Action {
        let stall: u32 = std::env::var("GUIDE_STALL").ok().and_then(|v| v.parse().ok()).unwrap_or(0);
        if stall > 0 {
            let d = self.normalisation.goal(obs).distance_m;
            if d < self.best_m - 1.0 {
                self.best_m = d;
                self.since_best = 0;
            } else {
                self.since_best += 1;
            }
            let back: f32 = std::env::var("GUIDE_BACK").ok().and_then(|v| v.parse().ok()).unwrap_or(0.0);
            if !self.handed && self.since_best >= stall {
                self.handed = true;
                self.handed_at = self.best_m;
            }
            if self.handed && back > 0.0 && self.best_m < self.handed_at - back {
                self.handed = false;
            }
            if self.handed {
                let _ = self.inner.act(obs);
                return self.mapper.act(obs);
            }
            let _ = self.mapper.bearing(obs);
            let a = self.inner.act(obs);
            self.mapper.flown(&a);
            return a;
        }
        let look = std::env::var("GUIDE_LOOK").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
        let ratio: f32 = std::env::var("GUIDE_DETOUR").ok().and_then(|v| v.parse().ok()).unwrap_or(0.0);
        match self.mapper.bearing_ahead(obs, look) {
            Some((b, d)) if d >= ratio => self.inner.act(&self.normalisation.with_goal_bearing(obs, b)),
            _ => self.inner.act(obs),
        }
    }
    fn flown(&mut self, action: &Action) {
        self.inner.flown(action);
        self.mapper.flown(action);
    }
    fn name(&self) -> String {
        format!("{}+guide", self.inner.name())
    }
}
