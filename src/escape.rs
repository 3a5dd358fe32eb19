//! `--escape`: a controller (the policy) that hands the flight to the
//! mapper braking through the loop ([`Mapper::braking_through_loop`]) when
//! it stalls, and takes it back once the mapper has made progress. The
//! mapper keeps its map of the ranges all along, so at the handover it
//! plans on everything the flight has seen, which the policy's 32-step
//! recurrent state has forgotten (docs/results.md, "The policy with the
//! mapper's escape"). While the policy flies, each of its actions goes
//! through the mapper's dynamic window ([`Mapper::vet`]), which halved
//! its collisions on the tuning seeds (docs/results.md, "A dynamic window
//! on the mapper's actions").
//!
//! With `guide` (`--guide`) the controller is shown, while it flies, the
//! goal the way the mapper's path leaves, so that it flies the mapper's
//! plan: with the buildings known that plan goes through a courtyard's
//! gate (docs/results.md, "What a map of the buildings is worth").
//!
//! The mapper places its ranges by the vehicle's pose estimate, which
//! `eval` and `fly` both have, so the escape flies over MAVLink as it flies
//! in `eval` (`fly`, `demo` and `serve` take the flag too).

use std::sync::Arc;

use nalgebra::Point3;

use crate::controller::Controller;
use crate::env::{EnvConfig, EpisodeSpec};
use crate::mapper::Mapper;
use crate::observation::{Normalisation, Observation};
use crate::oracle::Band;
use crate::prior::PriorMap;
use crate::progress::Progress;
use crate::vehicle::{Action, VehicleState};
use crate::world::World;

/// Hand over after this long without [`crate::progress::PROGRESS_M`] of
/// progress, vehicle seconds: the best of 10-80 s on the tuning seeds
/// (docs/results.md, "The policy with the mapper's escape").
pub const ESCAPE_AFTER_S: f32 = 20.0;
/// Hand back once the mapper has come this much closer to the goal than
/// where it took over, m (the best of 10, 20 and 50 m on the tuning seeds).
pub const RESUME_AFTER_M: f32 = 10.0;

/// Who flies, by the goal distances seen: the inner controller until it
/// stalls for [`ESCAPE_AFTER_S`], the mapper until it is more than
/// [`RESUME_AFTER_M`] closer than its best at the handover.
#[derive(Debug, Clone, Default)]
struct Handover {
    progress: Progress,
    t_s: f32,
    /// The best goal distance when the mapper took over.
    escaping_from: Option<f32>,
}

impl Handover {
    /// Whether the mapper flies this step, `distance_m` from the goal,
    /// `dt_s` after the previous call.
    fn escaping(&mut self, distance_m: f32, dt_s: f32) -> bool {
        let stalled_s = self.progress.stalled_s(self.t_s, distance_m);
        self.t_s += dt_s;
        let best_m = self.progress.best_m().unwrap_or(distance_m);
        match self.escaping_from {
            Some(from) if best_m < from - RESUME_AFTER_M => {
                self.escaping_from = None;
                false
            }
            Some(_) => true,
            None if stalled_s >= ESCAPE_AFTER_S => {
                self.escaping_from = Some(best_m);
                true
            }
            None => false,
        }
    }
}

/// `inner` with the mapper's escape from dead ends.
pub struct Escape {
    inner: Box<dyn Controller>,
    mapper: Mapper,
    /// Whether `inner` is shown the mapper's bearing as its goal's
    /// (`--guide`).
    guide: bool,
    normalisation: Normalisation,
    dt_s: f32,
    handover: Handover,
    /// The goal the handover's stall is counted towards (the mapper's).
    goal: Option<Point3<f32>>,
}

impl Escape {
    /// `inner` escaping through [`Mapper::braking_through_loop`] for `env`;
    /// `guide`: flying towards the mapper's path while it flies.
    pub fn wrap(inner: Box<dyn Controller>, env: &EnvConfig, guide: bool) -> Box<dyn Controller> {
        Box::new(Escape {
            inner,
            mapper: Mapper::braking_through_loop(env),
            guide,
            normalisation: env.normalisation.clone(),
            dt_s: env.dt_s,
            handover: Handover::default(),
            goal: None,
        })
    }
}

impl Controller for Escape {
    fn reset(&mut self) {
        self.inner.reset();
        self.mapper.reset();
        self.handover = Handover::default();
        self.goal = None;
    }
    /// Both take the flight back as they would; the handover keeps its
    /// count (the vehicle was held, no step was flown).
    fn resume(&mut self) {
        self.inner.resume();
        self.mapper.resume();
    }
    fn seed_episode(&mut self, seed: u64) {
        self.inner.seed_episode(seed);
        self.mapper.seed_episode(seed);
    }
    fn plan_episode(&mut self, world: &Arc<World>, spec: &EpisodeSpec, band: Band) {
        self.inner.plan_episode(world, spec, band);
    }
    fn see_state(&mut self, state: &VehicleState) {
        self.inner.see_state(state);
    }
    fn see_prior(&mut self, prior: &Arc<PriorMap>) {
        self.inner.see_prior(prior);
        self.mapper.see_prior(prior);
    }
    fn see_estimate(&mut self, believed: &VehicleState) {
        self.inner.see_estimate(believed);
        self.mapper.see_estimate(believed);
    }
    /// The inner controller's (the estimate's, for every controller the
    /// escape takes): the mapper steers by the estimate too, and before it
    /// did, judging its flights on the truth hid 15 points of believed
    /// arrivals under harsh that were not (docs/results.md, "The policy
    /// with the mapper's escape").
    fn flies_on_true_pose(&self) -> bool {
        self.inner.flies_on_true_pose()
    }
    fn act(&mut self, obs: &Observation) -> Action {
        let distance_m = self.normalisation.goal(obs).distance_m;
        // The map and the path kept up while the inner controller flies.
        let bearing = self.mapper.bearing(obs);
        // Guided, the inner controller's goal lies the way the mapper's
        // path leaves (its distance is the goal's): it flies the plan.
        let seen = match bearing {
            Some(b) if self.guide => self.normalisation.with_goal_bearing(obs, b),
            _ => *obs,
        };
        // The inner controller acts every step, so its recurrent state has
        // seen the whole flight when it takes over again.
        let inner = self.inner.act(&seen);
        // A new goal (a mission's next leg) is a new flight: the stall
        // and the progress count afresh, the policy flies.
        if self.mapper.goal() != self.goal {
            self.goal = self.mapper.goal();
            self.handover = Handover::default();
        }
        // The mapper brakes by the measured speed (mapper-loop), so it
        // needs no history of the inner's throttle.
        if self.handover.escaping(distance_m, self.dt_s) {
            return self.mapper.fly_bearing(obs, bearing);
        }
        // The inner controller flies what the mapper's dynamic window lets
        // through: its stops and turns are vetted against the map too.
        self.mapper.vet(obs, inner)
    }
    fn flown(&mut self, action: &Action) {
        self.inner.flown(action);
        self.mapper.flown(action);
    }
    fn name(&self) -> String {
        let guide = if self.guide { "+guide" } else { "" };
        format!("{}+escape{guide}", self.inner.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Env, Outcome};
    use crate::governor::tests::Dash;
    use crate::oracle::follow::tests::{escapes_the_u_trap_under_px4_like, fly, u_trap};
    use crate::reactive::Reactive;
    use crate::world::generate::Knobs;
    use crate::world::EnvKind;

    #[test]
    fn hands_over_after_the_stall_and_back_after_the_progress() {
        let mut h = Handover::default();
        for _ in 0..10 {
            assert!(!h.escaping(50.0, 1.0), "closing in, the inner flies");
        }
        assert!(!h.escaping(40.0, 1.0));
        let stall_steps = (1..100).find(|_| h.escaping(40.5, 1.0)).unwrap();
        assert_eq!(stall_steps as f32, ESCAPE_AFTER_S, "steps stalled");
        assert!(h.escaping(45.0, 1.0), "backing off round the wall");
        assert!(h.escaping(31.0, 1.0), "9 m is not yet enough");
        assert!(h.escaping(30.0, 1.0), "nor is 10 m");
        assert!(!h.escaping(29.0, 1.0), "11 m is: the inner takes it back");
        for _ in 1..20 {
            assert!(!h.escaping(29.0, 1.0), "the stall counts afresh");
        }
        assert!(h.escaping(29.0, 1.0), "and hands over again at its end");
    }

    /// An inner controller that always asks for the same thing.
    struct Fixed;

    const FIXED: Action = [0.31, 0.27, -0.11];

    impl Controller for Fixed {
        fn reset(&mut self) {}
        fn act(&mut self, _: &Observation) -> Action {
            FIXED
        }
        fn name(&self) -> String {
            "fixed".into()
        }
    }

    /// A stalled flight is the mapper's; the next leg of a mission (a new
    /// goal) is the policy's again, its stall counted afresh.
    #[test]
    fn a_new_goal_hands_the_flight_back_to_the_policy() {
        use crate::observation::{BodyVelocity, GoalVector, RangeScan, NUM_BEAMS};
        let cfg = EnvConfig::default();
        let mut e = Escape::wrap(Box::new(Fixed), &cfg, false);
        let s = VehicleState::at_rest(Point3::new(0.0, 0.0, 10.0), 0.0);
        let mut step = |goal: Point3<f32>| {
            let obs = cfg.normalisation.observe(
                &RangeScan::from_measurements([10.0; NUM_BEAMS], 10.0).unwrap(),
                &GoalVector::new(&s.position, s.heading, &goal).unwrap(),
                &BodyVelocity::default(),
                10.0,
            );
            e.see_estimate(&s);
            e.act(&obs)
        };
        let first = Point3::new(100.0, 0.0, 10.0);
        let flown: Vec<Action> = (0..25).map(|_| step(first)).collect();
        assert!(flown[..20].iter().all(|&a| a == FIXED), "{flown:?}");
        assert_ne!(flown[24], FIXED, "the stall is the mapper's");
        let next = Point3::new(0.0, 150.0, 10.0);
        assert_eq!(step(next), FIXED, "the next leg is the policy's");
    }

    /// Guided (`--guide`), the inner controller is shown the goal the way
    /// the mapper's path leaves: out of a courtyard through the gate behind
    /// the vehicle when the buildings are known; unguided, the goal itself
    /// (ahead, through the wall).
    #[test]
    fn guided_the_inner_controller_is_shown_the_mappers_way() {
        use crate::observation::{BodyVelocity, GoalVector, RangeScan, NUM_BEAMS};
        use std::sync::Mutex;
        struct Seen(Arc<Mutex<f32>>);
        impl Controller for Seen {
            fn reset(&mut self) {}
            fn act(&mut self, obs: &Observation) -> Action {
                *self.0.lock().unwrap() = obs.0[NUM_BEAMS + 2] * std::f32::consts::PI;
                [0.0; 3]
            }
            fn name(&self) -> String {
                "seen".into()
            }
        }
        let cfg = EnvConfig::default();
        let prior = Arc::new(crate::prior::tests::courtyard());
        let s = VehicleState::at_rest(Point3::new(0.0, 0.0, 8.0), 0.0);
        let obs = cfg.normalisation.observe(
            &RangeScan::from_measurements([10.0; NUM_BEAMS], 10.0).unwrap(),
            &GoalVector::new(&s.position, s.heading, &Point3::new(60.0, 0.0, 8.0)).unwrap(),
            &BodyVelocity::default(),
            10.0,
        );
        let shown = |guide: bool| {
            let bearing = Arc::new(Mutex::new(f32::NAN));
            let mut e = Escape::wrap(Box::new(Seen(Arc::clone(&bearing))), &cfg, guide);
            e.see_prior(&prior);
            e.see_estimate(&s);
            e.act(&obs);
            let b = *bearing.lock().unwrap();
            (b, e.name())
        };
        let (straight, name) = shown(false);
        assert!(
            straight.abs() < 1e-3 && name == "seen+escape",
            "{straight} {name}"
        );
        let (guided, name) = shown(true);
        assert!(guided.abs() > std::f32::consts::FRAC_PI_2, "{guided}");
        assert_eq!(name, "seen+escape+guide");
    }

    /// The U trap, and an env that flies it under px4-like.
    fn u_trap_under_px4_like() -> (Arc<World>, EpisodeSpec, EnvConfig, Env) {
        let (world, spec) = u_trap();
        let cfg = EnvConfig::default()
            .with_realism_preset(Some(crate::realism::Preset::Px4Like))
            .unwrap();
        let env = Env::paper(cfg.clone(), &[EnvKind::I], Knobs::default()).unwrap();
        (world, spec, cfg, env)
    }

    /// The dynamic window stops a controller that dashes at a wall before
    /// it hits, under px4-like's lag, where alone it crashes.
    #[test]
    fn the_mapper_window_stops_a_controller_flying_at_a_wall() {
        let (world, spec, cfg, mut env) = u_trap_under_px4_like();
        for seed in [1, 2] {
            let spec = EpisodeSpec {
                seed,
                ..spec.clone()
            };
            let (alone, _) = fly(&mut env, &mut Dash, &world, &spec);
            assert_eq!(alone, Outcome::Collision, "episode seed {seed}");
            let mut vetted = Escape::wrap(Box::new(Dash), &cfg, false);
            let (o, _) = fly(&mut env, vetted.as_mut(), &world, &spec);
            assert_ne!(o, Outcome::Collision, "episode seed {seed}");
        }
    }

    #[test]
    fn the_reactive_rule_escapes_the_u_trap_with_the_mapper() {
        let (world, spec, cfg, mut env) = u_trap_under_px4_like();
        let mut alone = Reactive::for_env(&cfg);
        let (o, _) = fly(&mut env, &mut alone, &world, &spec);
        assert_ne!(o, Outcome::Success, "the trap should hold the rule alone");
        escapes_the_u_trap_under_px4_like(|cfg| {
            Escape::wrap(Box::new(Reactive::for_env(cfg)), cfg, false)
        });
    }
}
