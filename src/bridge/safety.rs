//! The bridge's safety rules, as one pure function of the telemetry cache
//! and the clock: it decides whether the controller may fly this instant,
//! must brake (zero velocity) for now, or must end the flight. Time comes
//! from tokio's clock, so the tests below run on a paused one.

use std::time::Duration;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use tokio::time::Instant;

use super::end::FlightEnd;
use super::telemetry::TelemetryCache;
use crate::env::Outcome;

/// A box the vehicle must stay in (local frame, around home).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Geofence {
    /// Lowest altitude above home while flying the mission, m.
    pub min_alt_m: f32,
    /// Highest altitude above home, m.
    pub max_alt_m: f32,
    /// Largest horizontal distance from home, m.
    pub max_radius_m: f32,
}

impl Default for Geofence {
    fn default() -> Self {
        Geofence {
            min_alt_m: 0.3,
            max_alt_m: 120.0,
            max_radius_m: 2000.0,
        }
    }
}

/// Timeouts and limits of the safety rules.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyConfig {
    /// No range message for longer than this: brake until they return.
    pub stale_ranges: Duration,
    /// No HEARTBEAT for longer than this: the link is lost.
    pub heartbeat_timeout: Duration,
    /// No position or attitude for longer than this: telemetry is bad.
    pub stale_state: Duration,
    /// No progress toward the goal for this long: trapped.
    pub trapped_after: Duration,
    /// What counts as progress, m closer than the best so far.
    pub progress_m: f32,
    /// The box the vehicle must stay in.
    pub geofence: Geofence,
    /// Arrival radius, m.
    pub goal_radius_m: f32,
    /// A speed above this is absurd telemetry, m/s.
    pub absurd_speed_mps: f32,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            stale_ranges: Duration::from_millis(500),
            heartbeat_timeout: Duration::from_secs(3),
            stale_state: Duration::from_secs(1),
            trapped_after: Duration::from_secs(60),
            progress_m: 1.0,
            geofence: Geofence::default(),
            goal_radius_m: 2.0,
            absurd_speed_mps: 60.0,
        }
    }
}

impl SafetyConfig {
    /// Every duration divided by `k` (for simulations run `k` times faster
    /// than real time).
    pub fn scaled(mut self, k: f32) -> Self {
        let s = |d: Duration| d.div_f32(k);
        self.stale_ranges = s(self.stale_ranges);
        self.heartbeat_timeout = s(self.heartbeat_timeout);
        self.stale_state = s(self.stale_state);
        self.trapped_after = s(self.trapped_after);
        self
    }
}

/// Why the vehicle must brake for now.
#[derive(Debug, Clone, PartialEq)]
pub enum Hazard {
    /// Range messages stopped.
    StaleRanges,
    /// Position or attitude is missing, stale, NaN or absurd.
    BadTelemetry(String),
}

/// The decision for this instant.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Fly: the inputs are fresh and sane.
    Go,
    /// Command zero velocity until the hazard clears.
    Brake(Hazard),
    /// End the flight.
    End(FlightEnd, String),
}

/// The rules' memory: the mode we engaged in and the progress so far.
#[derive(Debug, Clone)]
pub struct Monitor {
    cfg: SafetyConfig,
    engaged: Option<u32>,
    best: Option<(f32, Instant)>,
}

fn finite(p: &Point3<f32>) -> bool {
    p.iter().all(|v| v.is_finite())
}

impl Monitor {
    /// A monitor with `cfg`, not yet engaged.
    pub fn new(cfg: SafetyConfig) -> Self {
        Monitor {
            cfg,
            engaged: None,
            best: None,
        }
    }

    /// The timeouts and limits it applies.
    pub fn config(&self) -> &SafetyConfig {
        &self.cfg
    }

    /// From now on, any other custom mode than `custom_mode` means someone
    /// else took the vehicle.
    pub fn engage(&mut self, custom_mode: u32) {
        self.engaged = Some(custom_mode);
    }

    /// Forget the progress so far (a new goal).
    pub fn reset_progress(&mut self) {
        self.best = None;
    }

    /// Decides for `now`, flying to `goal` (local frame).
    pub fn check(&mut self, now: Instant, t: &TelemetryCache, goal: &Point3<f32>) -> Verdict {
        let c = &self.cfg;
        let Some(hb) = t.heartbeat else {
            return Verdict::End(
                FlightEnd::LinkLost,
                "link lost: no heartbeat from the vehicle".into(),
            );
        };
        if now.duration_since(hb.at) > c.heartbeat_timeout {
            return Verdict::End(
                FlightEnd::LinkLost,
                format!(
                    "link lost: no heartbeat for {:.1} s: stopped commanding",
                    now.duration_since(hb.at).as_secs_f32()
                ),
            );
        }
        if let Some(mode) = self.engaged {
            if hb.value.custom_mode != mode {
                return Verdict::End(
                    FlightEnd::Released,
                    format!(
                        "mode changed to {} by someone else: released control",
                        hb.value
                            .flavour
                            .mode_name(hb.value.flavour.decode(hb.value.custom_mode))
                    ),
                );
            }
            if !hb.value.armed {
                return Verdict::End(
                    FlightEnd::Released,
                    "vehicle disarmed by someone else: released control".into(),
                );
            }
        }
        let (Some(k), Some(yaw)) = (t.kinematics, t.heading) else {
            return Verdict::Brake(Hazard::BadTelemetry("no position or attitude yet".into()));
        };
        let age = now.duration_since(k.at).max(now.duration_since(yaw.at));
        if age > c.stale_state {
            return Verdict::Brake(Hazard::BadTelemetry(format!(
                "position/attitude {:.1} s old",
                age.as_secs_f32()
            )));
        }
        let p = k.value.position;
        let v = k.value.velocity;
        if !finite(&p) || !v.iter().all(|x| x.is_finite()) || !yaw.value.is_finite() {
            return Verdict::Brake(Hazard::BadTelemetry(
                "NaN or infinite position, velocity or yaw".into(),
            ));
        }
        if v.norm() > c.absurd_speed_mps || p.coords.norm() > 1.0e5 || yaw.value.abs() > 10.0 {
            return Verdict::Brake(Hazard::BadTelemetry(format!(
                "absurd telemetry: position {:.0} m from home, speed {:.0} m/s, yaw {:.1}",
                p.coords.norm(),
                v.norm(),
                yaw.value
            )));
        }
        let f = &c.geofence;
        let radius = (p.x * p.x + p.y * p.y).sqrt();
        if p.z < f.min_alt_m || p.z > f.max_alt_m || radius > f.max_radius_m {
            return Verdict::End(
                FlightEnd::Geofence,
                format!("geofence: altitude {:.1} m, {:.0} m from home (allowed {}..{} m, {} m): holding", p.z, radius, f.min_alt_m, f.max_alt_m, f.max_radius_m),
            );
        }
        let d = (goal - p).norm();
        if d <= c.goal_radius_m {
            return Verdict::End(
                FlightEnd::SUCCESS,
                format!("success: {d:.1} m from the goal"),
            );
        }
        match self.best {
            Some((best, at)) if d > best - c.progress_m => {
                if now.duration_since(at) > c.trapped_after {
                    return Verdict::End(
                        FlightEnd::Mission(Outcome::Trapped),
                        format!(
                            "trapped: no progress for {:.0} s ({d:.0} m from the goal): holding",
                            now.duration_since(at).as_secs_f32()
                        ),
                    );
                }
            }
            _ => self.best = Some((d, now)),
        }
        match t.ranges.latest {
            Some(at) if now.duration_since(at) <= c.stale_ranges => Verdict::Go,
            _ => Verdict::Brake(Hazard::StaleRanges),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::telemetry::{Heartbeat, Kinematics, Stamped};
    use crate::link::{Flavour, Mode};
    use nalgebra::Vector3;

    fn fresh(now: Instant) -> TelemetryCache {
        let mut t = TelemetryCache::default();
        let mode = Flavour::Px4.encode(Mode::External);
        t.heartbeat = Some(Stamped {
            value: Heartbeat {
                flavour: Flavour::Px4,
                custom_mode: mode,
                mode: Mode::External,
                armed: true,
            },
            at: now,
        });
        t.kinematics = Some(Stamped {
            value: Kinematics {
                position: Point3::new(0.0, 0.0, 5.0),
                velocity: Vector3::zeros(),
            },
            at: now,
        });
        t.heading = Some(Stamped {
            value: 0.0,
            at: now,
        });
        t.ranges.latest = Some(now);
        t
    }

    fn engaged() -> Monitor {
        let mut m = Monitor::new(SafetyConfig::default());
        m.engage(Flavour::Px4.encode(Mode::External));
        m
    }

    const GOAL: Point3<f32> = Point3::new(50.0, 0.0, 5.0);

    #[tokio::test(start_paused = true)]
    async fn stale_ranges_brake_until_they_return() {
        let mut m = engaged();
        let mut t = fresh(Instant::now());
        assert_eq!(m.check(Instant::now(), &t, &GOAL), Verdict::Go);
        tokio::time::advance(Duration::from_millis(400)).await;
        t.heartbeat.as_mut().unwrap().at = Instant::now();
        t.kinematics.as_mut().unwrap().at = Instant::now();
        t.heading.as_mut().unwrap().at = Instant::now();
        assert_eq!(
            m.check(Instant::now(), &t, &GOAL),
            Verdict::Go,
            "0.4 s is fresh"
        );
        tokio::time::advance(Duration::from_millis(200)).await;
        t.heartbeat.as_mut().unwrap().at = Instant::now();
        assert_eq!(
            m.check(Instant::now(), &t, &GOAL),
            Verdict::Brake(Hazard::StaleRanges)
        );
        t.ranges.latest = Some(Instant::now());
        assert_eq!(m.check(Instant::now(), &t, &GOAL), Verdict::Go);
    }

    #[tokio::test(start_paused = true)]
    async fn lost_heartbeat_ends_the_flight() {
        let mut m = engaged();
        let t = fresh(Instant::now());
        tokio::time::advance(Duration::from_millis(2900)).await;
        assert!(!matches!(
            m.check(Instant::now(), &t, &GOAL),
            Verdict::End(FlightEnd::LinkLost, _)
        ));
        tokio::time::advance(Duration::from_millis(200)).await;
        let v = m.check(Instant::now(), &t, &GOAL);
        assert!(matches!(v, Verdict::End(FlightEnd::LinkLost, _)), "{v:?}");
        assert!(!FlightEnd::LinkLost.may_command());
    }

    #[tokio::test(start_paused = true)]
    async fn a_mode_change_releases_at_once() {
        let mut m = engaged();
        let mut t = fresh(Instant::now());
        let hold = Flavour::Px4.encode(Mode::Hold);
        t.heartbeat.as_mut().unwrap().value.custom_mode = hold;
        let v = m.check(Instant::now(), &t, &GOAL);
        assert!(
            matches!(&v, Verdict::End(FlightEnd::Released, s) if s.contains("HOLD")),
            "{v:?}"
        );
        assert!(!FlightEnd::Released.may_command());
    }

    #[tokio::test(start_paused = true)]
    async fn geofence_holds() {
        let mut m = engaged();
        let mut t = fresh(Instant::now());
        t.kinematics.as_mut().unwrap().value.position = Point3::new(0.0, 0.0, 130.0);
        assert!(matches!(
            m.check(Instant::now(), &t, &GOAL),
            Verdict::End(FlightEnd::Geofence, _)
        ));
        t.kinematics.as_mut().unwrap().value.position = Point3::new(1500.0, 1500.0, 10.0);
        assert!(matches!(
            m.check(Instant::now(), &t, &GOAL),
            Verdict::End(FlightEnd::Geofence, _)
        ));
        assert!(FlightEnd::Geofence.may_command());
    }

    #[tokio::test(start_paused = true)]
    async fn no_progress_is_trapped_and_progress_resets_the_clock() {
        let mut m = engaged();
        let mut t = fresh(Instant::now());
        let tick = |t: &mut TelemetryCache| {
            let now = Instant::now();
            t.heartbeat.as_mut().unwrap().at = now;
            t.kinematics.as_mut().unwrap().at = now;
            t.heading.as_mut().unwrap().at = now;
            t.ranges.latest = Some(now);
        };
        assert_eq!(m.check(Instant::now(), &t, &GOAL), Verdict::Go);
        for _ in 0..50 {
            tokio::time::advance(Duration::from_secs(1)).await;
            tick(&mut t);
            assert_eq!(m.check(Instant::now(), &t, &GOAL), Verdict::Go);
        }
        // Progress at 50 s restarts the 60 s clock.
        t.kinematics.as_mut().unwrap().value.position.x = 10.0;
        assert_eq!(m.check(Instant::now(), &t, &GOAL), Verdict::Go);
        tokio::time::advance(Duration::from_secs(59)).await;
        tick(&mut t);
        assert_eq!(m.check(Instant::now(), &t, &GOAL), Verdict::Go);
        tokio::time::advance(Duration::from_secs(2)).await;
        tick(&mut t);
        let v = m.check(Instant::now(), &t, &GOAL);
        assert!(
            matches!(&v, Verdict::End(FlightEnd::Mission(Outcome::Trapped), s) if s.contains("trapped")),
            "{v:?}"
        );
    }

    #[tokio::test(start_paused = true)]
    async fn nan_and_absurd_telemetry_brake() {
        let mut m = engaged();
        let mut t = fresh(Instant::now());
        t.kinematics.as_mut().unwrap().value.position.x = f32::NAN;
        assert!(matches!(
            m.check(Instant::now(), &t, &GOAL),
            Verdict::Brake(Hazard::BadTelemetry(_))
        ));
        let mut t = fresh(Instant::now());
        t.kinematics.as_mut().unwrap().value.velocity = Vector3::new(500.0, 0.0, 0.0);
        assert!(matches!(
            m.check(Instant::now(), &t, &GOAL),
            Verdict::Brake(Hazard::BadTelemetry(_))
        ));
        let mut t = fresh(Instant::now());
        t.heading.as_mut().unwrap().value = f32::INFINITY;
        assert!(matches!(
            m.check(Instant::now(), &t, &GOAL),
            Verdict::Brake(Hazard::BadTelemetry(_))
        ));
        // Stale position is bad telemetry too.
        let t = fresh(Instant::now());
        tokio::time::advance(Duration::from_millis(1100)).await;
        let mut t2 = t.clone();
        t2.heartbeat.as_mut().unwrap().at = Instant::now();
        assert!(matches!(
            m.check(Instant::now(), &t2, &GOAL),
            Verdict::Brake(Hazard::BadTelemetry(_))
        ));
    }

    #[tokio::test(start_paused = true)]
    async fn reaching_the_goal_is_success() {
        let mut m = engaged();
        let mut t = fresh(Instant::now());
        t.kinematics.as_mut().unwrap().value.position = Point3::new(49.0, 0.5, 5.2);
        assert!(matches!(
            m.check(Instant::now(), &t, &GOAL),
            Verdict::End(FlightEnd::SUCCESS, _)
        ));
    }
}
