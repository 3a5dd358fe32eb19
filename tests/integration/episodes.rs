//! Episode-level behaviour of the simulation core: determinism, beams,
//! swept collisions, outcomes, the reactive baseline and the harness.

use std::sync::Arc;

use nalgebra::Point3;
use navbridge::controller::Controller;
use navbridge::env::{Env, EnvConfig, EpisodeSpec, Outcome};
use navbridge::eval::{self, EvalConfig};
use navbridge::reactive::Reactive;
use navbridge::sensing::{beam_angles, beam_index, SensorConfig, FORWARD_BEAM};
use navbridge::world::generate::Knobs;
use navbridge::world::{generate, EnvKind, FamilyKind, Obstacle, Scratch, World};

fn spec(start: Point3<f32>, heading: f32, goal: Point3<f32>) -> EpisodeSpec {
    EpisodeSpec {
        seed: 0,
        scenario: 0,
        world_seed: 0,
        start,
        heading,
        goal,
    }
}

fn env() -> Env {
    Env::paper(EnvConfig::default(), &EnvKind::ALL, Knobs::default()).unwrap()
}

fn reactive(cfg: &EnvConfig) -> Reactive {
    Reactive::for_env(cfg)
}

#[test]
fn same_seed_same_episode_and_trajectory() {
    let fly = |seed: u64| {
        let mut e = env();
        let mut c = reactive(e.config());
        let mut obs = e.reset(seed).unwrap();
        let mut traj = vec![(e.state().position, obs.0)];
        for _ in 0..60 {
            let s = e.step(c.act(&obs)).unwrap();
            obs = s.observation;
            traj.push((e.state().position, obs.0));
            if s.outcome.is_done() {
                break;
            }
        }
        (e.spec().clone(), traj, e.world().obstacles().len())
    };
    let (a, ta, na) = fly(11);
    let (b, tb, nb) = fly(11);
    assert_eq!(a, b);
    assert_eq!(ta, tb);
    assert_eq!(na, nb);
    let (c, _, _) = fly(12);
    assert_ne!(a, c);
}

#[test]
fn wall_ahead_reads_five_metres_and_nothing_behind() {
    // Wall face at x = 5 m, 60 m tall, 40 m wide; vehicle at 10 m altitude.
    let wall = Obstacle::cuboid_on_ground(5.5, 0.0, 0.0, [0.5, 20.0, 30.0], FamilyKind::Wall, 0);
    let world = World::new("wall", [200.0, 200.0], 100.0, vec![wall]);
    let sensor = SensorConfig::default();
    let mut s = Scratch::default();
    let p = Point3::new(0.0, 0.0, 10.0);
    let facing = sensor.scan(&world, &p, 0.0, &mut s);
    assert!(
        (facing.ranges_m()[FORWARD_BEAM] - 5.0).abs() < 1e-3,
        "{:?}",
        facing.ranges_m()
    );
    // The ±90 beams run parallel to the wall and see nothing.
    assert_eq!(facing.ranges_m()[beam_index(0, 2)], 10.0);
    assert_eq!(facing.ranges_m()[beam_index(6, 2)], 10.0);
    // Turned around, no beam faces the wall.
    let away = sensor.scan(&world, &p, std::f32::consts::PI, &mut s);
    assert!(
        away.ranges_m().iter().all(|&r| r == 10.0),
        "{:?}",
        away.ranges_m()
    );
    // Thin rays agree on the true range.
    let thin = SensorConfig {
        beam_radius_m: 0.0,
        ..SensorConfig::default()
    };
    assert!((thin.scan(&world, &p, 0.0, &mut s).ranges_m()[FORWARD_BEAM] - 5.0).abs() < 1e-4);
}

#[test]
fn beam_indices_follow_the_design_layout() {
    // A small ball 5 m along beam i's direction is seen by beam i alone.
    let sensor = SensorConfig::default();
    let p = Point3::new(0.0, 0.0, 50.0);
    let heading = 0.7f32;
    let dirs = SensorConfig::beam_directions(heading);
    for (i, dir) in dirs.iter().enumerate() {
        let (az, el) = beam_angles(i);
        assert_eq!(az.to_degrees().round() as i32, -90 + 30 * (i / 5) as i32);
        assert_eq!(el.to_degrees().round() as i32, -60 + 30 * (i % 5) as i32);
        let c = p + dir * 5.0;
        let world = World::new(
            "ball",
            [200.0, 200.0],
            100.0,
            vec![Obstacle::ball(c.x, c.y, c.z, 0.3, FamilyKind::Ball, 0)],
        );
        let scan = sensor.scan(&world, &p, heading, &mut Scratch::default());
        for (j, &r) in scan.ranges_m().iter().enumerate() {
            if j == i {
                assert!((r - 4.7).abs() < 0.05, "beam {i} reads {r}");
            } else {
                assert_eq!(r, 10.0, "beam {j} sees the ball placed on beam {i}");
            }
        }
    }
}

#[test]
fn three_metre_step_across_a_thin_trunk_collides() {
    // Accelerate 0 -> 1 -> 2 -> 3 m/s: positions 1, 3, 6. The trunk (0.4 m
    // across) stands at x = 4.5, between the end points of the 3 m step.
    let trunk = Obstacle::vertical_cylinder(4.5, 0.0, 0.0, 0.2, 30.0, FamilyKind::Cylinder, 0);
    let world = Arc::new(World::new("trunk", [100.0, 100.0], 100.0, vec![trunk]));
    let mut scratch = Scratch::default();
    for x in [3.0, 6.0] {
        assert!(world.sphere_is_free(&Point3::new(x, 0.0, 10.0), 0.4, &mut scratch));
    }
    let mut e = env();
    e.reset_in(
        world,
        spec(
            Point3::new(0.0, 0.0, 10.0),
            0.0,
            Point3::new(80.0, 0.0, 10.0),
        ),
    );
    assert_eq!(e.step([0.0, 1.0, 0.0]).unwrap().outcome, Outcome::Running);
    assert_eq!(e.step([0.0, 1.0, 0.0]).unwrap().outcome, Outcome::Running);
    assert!((e.state().position.x - 3.0).abs() < 1e-4);
    let s = e.step([0.0, 1.0, 0.0]).unwrap();
    assert_eq!(s.outcome, Outcome::Collision);
    assert!(
        e.state().position.x < 4.5 - 0.2 - 0.4 + 1e-3,
        "stopped at the contact, {:?}",
        e.state().position
    );
    assert!(s.terms.terminal < 0.0);
    assert!(e.step([0.0, 0.0, 0.0]).is_err(), "no steps after the end");
}

#[test]
fn straight_flight_in_an_empty_world_succeeds() {
    let world = Arc::new(World::empty([200.0, 200.0], 100.0));
    let mut e = env();
    e.reset_in(
        world,
        spec(
            Point3::new(0.0, 0.0, 10.0),
            0.0,
            Point3::new(60.0, 0.0, 10.0),
        ),
    );
    let mut outcome = Outcome::Running;
    let mut total = 0.0;
    while !outcome.is_done() {
        let s = e.step([0.0, 1.0, 0.0]).unwrap();
        outcome = s.outcome;
        total += s.reward;
    }
    assert_eq!(outcome, Outcome::Success);
    assert!(outcome.is_terminal());
    assert!(e.steps() < 25);
    assert!(total > 100.0, "return {total}");
    assert!(
        (e.path_length_m() - 58.0).abs() < 0.5,
        "flew {}",
        e.path_length_m()
    );
}

#[test]
fn flying_into_a_wall_collides() {
    let wall = Obstacle::cuboid_on_ground(20.5, 0.0, 0.0, [0.5, 20.0, 30.0], FamilyKind::Wall, 0);
    let world = Arc::new(World::new("wall", [200.0, 200.0], 100.0, vec![wall]));
    let mut e = env();
    e.reset_in(
        world,
        spec(
            Point3::new(0.0, 0.0, 10.0),
            0.0,
            Point3::new(60.0, 0.0, 10.0),
        ),
    );
    let mut last = Outcome::Running;
    for _ in 0..40 {
        last = e.step([0.0, 1.0, 0.0]).unwrap().outcome;
        if last.is_done() {
            break;
        }
    }
    assert_eq!(last, Outcome::Collision);
    assert_eq!(
        e.last_contact(),
        Some(navbridge::world::Contact::Obstacle(0))
    );
    assert!(e.state().position.x <= 20.0 - 0.4 + 1e-3);
}

#[test]
fn descending_into_the_ground_collides() {
    let world = Arc::new(World::empty([200.0, 200.0], 100.0));
    let mut e = env();
    e.reset_in(
        world,
        spec(
            Point3::new(0.0, 0.0, 3.0),
            0.0,
            Point3::new(60.0, 0.0, 10.0),
        ),
    );
    assert_eq!(e.step([0.0, 0.0, -1.0]).unwrap().outcome, Outcome::Running);
    assert_eq!(
        e.step([0.0, 0.0, -1.0]).unwrap().outcome,
        Outcome::Collision
    );
}

#[test]
fn an_idle_vehicle_is_trapped_at_the_time_limit() {
    let world = Arc::new(World::empty([200.0, 200.0], 100.0));
    let mut e = env();
    e.reset_in(
        world,
        spec(
            Point3::new(0.0, 0.0, 10.0),
            0.0,
            Point3::new(60.0, 0.0, 10.0),
        ),
    );
    let limit = e.max_steps();
    assert_eq!(limit, 300);
    for k in 1..=limit {
        let s = e.step([0.0, -1.0, 0.0]).unwrap();
        if k < limit {
            assert_eq!(s.outcome, Outcome::Running);
        } else {
            assert_eq!(s.outcome, Outcome::Trapped);
            assert!(
                !s.outcome.is_terminal(),
                "the time limit truncates, it does not terminate"
            );
        }
    }
}

#[test]
fn bad_actions_are_refused() {
    let mut e = env();
    e.reset(3).unwrap();
    assert!(e.step([f32::NAN, 0.0, 0.0]).is_err());
    assert!(e.step([0.0, f32::INFINITY, 0.0]).is_err());
    // Out-of-range but finite actions are clamped.
    assert!(e.step([5.0, -7.0, 0.0]).is_ok());
}

#[test]
fn missions_start_and_end_in_free_space_within_the_distance_range() {
    let mut e = env();
    let mut scratch = Scratch::default();
    for seed in 0..40 {
        let s = e.draw(seed).unwrap();
        let m = &e.scenarios()[s.scenario].mission;
        let d = (s.goal - s.start).norm();
        assert!(
            d >= m.distance_m.lo() - 1e-3 && d <= m.distance_m.hi() + 1e-3,
            "distance {d}"
        );
        let world = generate(&e.scenarios()[s.scenario], s.world_seed, Knobs::default());
        assert!(world.sphere_is_free(&s.start, m.clearance_m, &mut scratch));
        assert!(world.sphere_is_free(&s.goal, m.clearance_m, &mut scratch));
    }
}

fn eval_cfg(envs: &[EnvKind], episodes: usize) -> EvalConfig {
    EvalConfig {
        scenarios: envs.iter().map(|e| e.scenario()).collect(),
        episodes,
        seed: 5,
        knobs: Knobs::default(),
        env: EnvConfig::default(),
        keep_trajectories: 0,
        prior: None,
    }
}

fn run(cfg: &EvalConfig, threads: usize) -> eval::Report {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let env_cfg = cfg.env.clone();
    let records = pool
        .install(|| {
            eval::evaluate(
                cfg,
                || Box::new(reactive(&env_cfg)) as Box<dyn Controller>,
                &|| {},
            )
        })
        .unwrap();
    eval::summarize(cfg, "reactive", "reactive", &records)
}

#[test]
fn evaluation_does_not_depend_on_thread_count() {
    let cfg = eval_cfg(&[EnvKind::II, EnvKind::IV], 6);
    assert_eq!(run(&cfg, 1), run(&cfg, 3));
}

/// The sparse worlds (the built-ins before the recalibration of issue 8).
fn sparse(file: &str) -> navbridge::world::Scenario {
    navbridge::world::Scenario::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(file))
        .unwrap()
}

#[test]
fn reactive_solves_sparse_env_i_and_gets_trapped_more_in_sparse_env_iv() {
    let mut cfg = eval_cfg(&[], 40);
    cfg.scenarios = vec![
        sparse("sitl/sparse/env-i.toml"),
        sparse("sitl/sparse/env-iv.toml"),
    ];
    let r = run(&cfg, 2);
    let (one, four) = (&r.envs[0], &r.envs[1]);
    assert!(
        one.success_rate >= 0.85,
        "ENV-I success {}",
        one.success_rate
    );
    assert!(
        four.trapped_rate > one.trapped_rate + 0.05,
        "trapped I {} vs IV {}",
        one.trapped_rate,
        four.trapped_rate
    );
    for row in &r.envs {
        let sum = row.success_rate + row.collision_rate + row.trapped_rate;
        assert!((sum - 1.0).abs() < 1e-9);
    }
}
