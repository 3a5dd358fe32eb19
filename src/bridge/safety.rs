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
use crate::link::dialect::{MavSeverity, MavState};
use crate::progress::{Progress, NO_PROGRESS_AFTER_S};

/// Default of [`SafetyConfig::arrival_margin_m`]: the harness's own
/// ([`crate::env::ARRIVAL_MARGIN_M`]), so that both believe an arrival alike.
pub use crate::env::ARRIVAL_MARGIN_M;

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

/// Timeouts and limits of the safety rules. Every duration is vehicle
/// time: with `fly --time-scale k` (a SITL at `--speed k`) the monitor
/// counts k vehicle seconds per wall second, and says vehicle seconds.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyConfig {
    /// No range message for longer than this: brake until they return.
    pub stale_ranges: Duration,
    /// No HEARTBEAT for longer than this: the link is lost.
    pub heartbeat_timeout: Duration,
    /// No position or attitude for longer than this: telemetry is bad.
    pub stale_state: Duration,
    /// No progress toward the goal ([`crate::progress`]) for this long:
    /// "no_progress".
    pub no_progress_after: Duration,
    /// The goal not reached this long after the engage (or a new goal):
    /// "trapped", the harness's time limit; `None`: the env's
    /// `max_time_s` (300 s), set by the flight.
    pub max_time: Option<Duration>,
    /// The box the vehicle must stay in.
    pub geofence: Geofence,
    /// Arrival radius, m (the env's `goal_radius_m`, as the harness).
    pub goal_radius_m: f32,
    /// How far inside the arrival radius the position estimate must be, m:
    /// the harness judges arrival on the true position, the bridge can only
    /// judge it on the estimate, so it asks for this margin of the
    /// estimate's error before it says "success".
    pub arrival_margin_m: f32,
    /// A speed above this is absurd telemetry, m/s.
    pub absurd_speed_mps: f32,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            stale_ranges: Duration::from_millis(500),
            heartbeat_timeout: Duration::from_secs(HEARTBEAT_TIMEOUT_S),
            stale_state: Duration::from_secs(1),
            no_progress_after: Duration::from_secs_f32(NO_PROGRESS_AFTER_S),
            max_time: None,
            geofence: Geofence::default(),
            goal_radius_m: 2.0,
            arrival_margin_m: ARRIVAL_MARGIN_M,
            absurd_speed_mps: 60.0,
        }
    }
}

/// The default heartbeat timeout, s (vehicle time): five missed 1 Hz
/// heartbeats, as MAVLink's heartbeat protocol says RF links count ("four
/// or five messages", mavlink.io/en/services/heartbeat.html). Three (the
/// old default, MAVSDK's) end about one 300 s flight in 30 at 5 % loss:
/// P(3 in a row) = 1.25e-4 a second (docs/deploy.md, "The heartbeat
/// timeout").
pub const HEARTBEAT_TIMEOUT_S: u64 = 5;

/// How recent an alarm must be to explain a mode change or a disarm as a
/// crash (vehicle time): the autopilot says it, then acts.
pub const ALARM_WINDOW: Duration = Duration::from_secs(5);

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

/// The rules' memory: the mode we engaged in, when the current goal was
/// set and the progress so far.
#[derive(Debug, Clone)]
pub struct Monitor {
    cfg: SafetyConfig,
    /// Vehicle seconds per wall second.
    scale: f32,
    engaged: Option<u32>,
    goal_since: Option<Instant>,
    /// When the progress clock started (its times are vehicle seconds
    /// from here).
    epoch: Option<Instant>,
    progress: Progress,
}

fn finite(p: &Point3<f32>) -> bool {
    p.iter().all(|v| v.is_finite())
}

/// Whether a heartbeat's MAV_STATE says the autopilot lost the vehicle:
/// PX4 sends FLIGHT_TERMINATION after a lockdown or termination
/// (`src/modules/mavlink/streams/HEARTBEAT.hpp`), EMERGENCY when "it lost
/// control ... and is going down" (common.xml).
fn lost_vehicle(status: MavState) -> bool {
    matches!(
        status,
        MavState::MAV_STATE_EMERGENCY | MavState::MAV_STATE_FLIGHT_TERMINATION
    )
}

impl Monitor {
    /// A monitor with `cfg` on a real vehicle (time scale 1), not yet engaged.
    pub fn new(cfg: SafetyConfig) -> Self {
        Monitor::at_time_scale(cfg, 1.0)
    }

    /// A monitor for a vehicle whose time runs `scale` times the wall
    /// clock (a SITL at `--speed scale`).
    pub fn at_time_scale(cfg: SafetyConfig, scale: f32) -> Self {
        Monitor {
            cfg,
            scale,
            engaged: None,
            goal_since: None,
            epoch: None,
            progress: Progress::default(),
        }
    }

    /// The timeouts and limits it applies.
    pub fn config(&self) -> &SafetyConfig {
        &self.cfg
    }

    /// Vehicle time between `then` and `now` (tokio's wall clock).
    fn since(&self, now: Instant, then: Instant) -> Duration {
        now.duration_since(then).mul_f32(self.scale)
    }

    /// From now on, any other custom mode than `custom_mode` means someone
    /// else took the vehicle; the time limit counts from here.
    pub fn engage(&mut self, custom_mode: u32) {
        self.engaged = Some(custom_mode);
        self.goal_since = None;
    }

    /// A new goal: the progress and the time limit start again.
    pub fn reset_progress(&mut self) {
        self.progress.restart();
        self.goal_since = None;
    }

    /// Decides for `now`, flying to `goal` (local frame).
    pub fn check(&mut self, now: Instant, t: &TelemetryCache, goal: &Point3<f32>) -> Verdict {
        if let Some(end) = self.link(now, t).or_else(|| self.autopilot(now, t)) {
            return end;
        }
        let p = match self.state(now, t) {
            Ok(p) => p,
            Err(v) => return v,
        };
        let accuracy = t.estimator.and_then(|e| e.value.horiz_accuracy_m);
        self.mission(now, &p, goal, accuracy)
            .unwrap_or_else(|| self.ranges(now, t))
    }

    /// The heartbeat's age: the link.
    fn link(&self, now: Instant, t: &TelemetryCache) -> Option<Verdict> {
        let Some(hb) = t.heartbeat else {
            return Some(Verdict::End(
                FlightEnd::LinkLost,
                "link lost: no heartbeat from the vehicle".into(),
            ));
        };
        let age = self.since(now, hb.at);
        (age > self.cfg.heartbeat_timeout).then(|| {
            Verdict::End(
                FlightEnd::LinkLost,
                format!(
                    "link lost: no heartbeat for {:.1} s: stopped commanding",
                    age.as_secs_f32()
                ),
            )
        })
    }

    /// What the autopilot did once engaged: a crash it reports, or someone
    /// else's mode change or disarm.
    fn autopilot(&self, now: Instant, t: &TelemetryCache) -> Option<Verdict> {
        let mode = self.engaged?;
        let hb = t.heartbeat?.value;
        // EMERGENCY only: PX4 and ArduPilot say CRITICAL for failsafes
        // (an offboard loss) that are no crash.
        let alarm = t
            .alarm
            .as_ref()
            .filter(|a| a.value.severity == MavSeverity::MAV_SEVERITY_EMERGENCY)
            .filter(|a| self.since(now, a.at) <= ALARM_WINDOW)
            .map(|a| a.value.text.clone());
        let took = hb.custom_mode != mode || !hb.armed;
        if lost_vehicle(hb.system_status) || (took && alarm.is_some()) {
            let said = alarm.map_or(String::new(), |a| format!(": \"{a}\""));
            return Some(Verdict::End(
                FlightEnd::Mission(Outcome::Collision),
                format!(
                    "collision: the autopilot reports a crash (system status {}{said}): released control",
                    status_name(hb.system_status)
                ),
            ));
        }
        if hb.custom_mode != mode {
            return Some(Verdict::End(
                FlightEnd::Released,
                format!(
                    "mode changed to {} by someone else: released control",
                    hb.flavour.mode_name(hb.flavour.decode(hb.custom_mode))
                ),
            ));
        }
        (!hb.armed).then(|| {
            Verdict::End(
                FlightEnd::Released,
                "vehicle disarmed by someone else: released control".into(),
            )
        })
    }

    /// The position, if the state is fresh and sane; otherwise a brake
    /// (or the geofence's end).
    #[allow(clippy::result_large_err)]
    fn state(&self, now: Instant, t: &TelemetryCache) -> Result<Point3<f32>, Verdict> {
        let c = &self.cfg;
        let bad = |why: String| Err(Verdict::Brake(Hazard::BadTelemetry(why)));
        let (Some(k), Some(yaw)) = (t.kinematics, t.heading) else {
            return bad("no position or attitude yet".into());
        };
        let age = self.since(now, k.at).max(self.since(now, yaw.at));
        if age > c.stale_state {
            return bad(format!("position/attitude {:.1} s old", age.as_secs_f32()));
        }
        let (p, v) = (k.value.position, k.value.velocity);
        if !finite(&p) || !v.iter().all(|x| x.is_finite()) || !yaw.value.is_finite() {
            return bad("NaN or infinite position, velocity or yaw".into());
        }
        if v.norm() > c.absurd_speed_mps || p.coords.norm() > 1.0e5 || yaw.value.abs() > 10.0 {
            return bad(format!(
                "absurd telemetry: position {:.0} m from home, speed {:.0} m/s, yaw {:.1}",
                p.coords.norm(),
                v.norm(),
                yaw.value
            ));
        }
        if let Some(why) = t.estimator.and_then(|e| e.value.distrust()) {
            return bad(why);
        }
        let f = &c.geofence;
        let radius = (p.x * p.x + p.y * p.y).sqrt();
        if p.z < f.min_alt_m || p.z > f.max_alt_m || radius > f.max_radius_m {
            return Err(Verdict::End(
                FlightEnd::Geofence,
                format!("geofence: altitude {:.1} m, {:.0} m from home (allowed {}..{} m, {} m): holding", p.z, radius, f.min_alt_m, f.max_alt_m, f.max_radius_m),
            ));
        }
        Ok(p)
    }

    /// The mission's rules at `p`: arrival, the time limit, progress. The
    /// estimator's claimed horizontal `accuracy` goes into the success
    /// message (the arrival is believed on the estimate).
    fn mission(
        &mut self,
        now: Instant,
        p: &Point3<f32>,
        goal: &Point3<f32>,
        accuracy: Option<f32>,
    ) -> Option<Verdict> {
        let c = &self.cfg;
        let d = (goal - p).norm();
        if d <= c.goal_radius_m - c.arrival_margin_m {
            let claimed = accuracy.map_or(String::new(), |a| {
                format!(" (the estimator claims {a:.1} m horizontal accuracy)")
            });
            return Some(Verdict::End(
                FlightEnd::SUCCESS,
                format!("success: {d:.1} m from the goal{claimed}"),
            ));
        }
        let since = *self.goal_since.get_or_insert(now);
        let limit = c.max_time.unwrap_or(Duration::from_secs(300));
        let flown = self.since(now, since);
        if flown >= limit {
            return Some(Verdict::End(
                FlightEnd::Mission(Outcome::Trapped),
                format!(
                    "trapped: the goal not reached within the time limit of {:.0} s ({d:.0} m from the goal): holding",
                    limit.as_secs_f32()
                ),
            ));
        }
        let epoch = *self.epoch.get_or_insert(now);
        let t = self.since(now, epoch).as_secs_f32();
        let stuck = self.progress.stalled_s(t, d);
        (stuck > c.no_progress_after.as_secs_f32()).then(|| {
            Verdict::End(
                FlightEnd::NoProgress,
                format!("no progress for {stuck:.0} s ({d:.0} m from the goal): holding"),
            )
        })
    }

    /// Fresh ranges: fly; stale: brake.
    fn ranges(&self, now: Instant, t: &TelemetryCache) -> Verdict {
        match t.ranges.latest {
            Some(at) if self.since(now, at) <= self.cfg.stale_ranges => Verdict::Go,
            _ => Verdict::Brake(Hazard::StaleRanges),
        }
    }
}

/// MAV_STATE's name without its prefix ("EMERGENCY").
fn status_name(s: MavState) -> String {
    format!("{s:?}")
        .trim_start_matches("MAV_STATE_")
        .to_string()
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
                system_status: MavState::MAV_STATE_ACTIVE,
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
        // Four missed 1 Hz heartbeats are a lossy radio, not a lost link.
        tokio::time::advance(Duration::from_millis(4900)).await;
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

    /// Everything fresh at the (paused) clock's now.
    fn tick(t: &mut TelemetryCache) {
        let now = Instant::now();
        t.heartbeat.as_mut().unwrap().at = now;
        t.kinematics.as_mut().unwrap().at = now;
        t.heading.as_mut().unwrap().at = now;
        t.ranges.latest = Some(now);
    }

    #[tokio::test(start_paused = true)]
    async fn no_progress_ends_the_flight_and_progress_resets_the_clock() {
        let mut m = engaged();
        let mut t = fresh(Instant::now());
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
            matches!(&v, Verdict::End(FlightEnd::NoProgress, s) if s.contains("no progress for 61 s")),
            "{v:?}"
        );
    }

    /// At time scale 5, 12 s of wall time are 60 s of the vehicle's: the
    /// rules count and say vehicle seconds.
    #[tokio::test(start_paused = true)]
    async fn watchdogs_count_and_say_vehicle_time() {
        let mut m = Monitor::at_time_scale(SafetyConfig::default(), 5.0);
        m.engage(Flavour::Px4.encode(Mode::External));
        let mut t = fresh(Instant::now());
        assert_eq!(m.check(Instant::now(), &t, &GOAL), Verdict::Go);
        tokio::time::advance(Duration::from_millis(11_900)).await;
        tick(&mut t);
        assert_eq!(m.check(Instant::now(), &t, &GOAL), Verdict::Go, "59.5 s");
        tokio::time::advance(Duration::from_millis(300)).await;
        tick(&mut t);
        let v = m.check(Instant::now(), &t, &GOAL);
        assert!(
            matches!(&v, Verdict::End(FlightEnd::NoProgress, s) if s.contains("for 61 s")),
            "{v:?}"
        );
        // 1.1 s of wall time without a heartbeat is 5.5 s of vehicle time.
        let mut m = Monitor::at_time_scale(SafetyConfig::default(), 5.0);
        let t = fresh(Instant::now());
        tokio::time::advance(Duration::from_millis(1100)).await;
        let v = m.check(Instant::now(), &t, &GOAL);
        assert!(
            matches!(&v, Verdict::End(FlightEnd::LinkLost, s) if s.contains("for 5.5 s")),
            "{v:?}"
        );
    }

    /// The harness's time limit: the goal not reached `max_time` after the
    /// engage is "trapped", however the vehicle moves meanwhile.
    #[tokio::test(start_paused = true)]
    async fn the_time_limit_is_trapped_and_a_new_goal_restarts_it() {
        let cfg = SafetyConfig {
            max_time: Some(Duration::from_secs(300)),
            ..SafetyConfig::default()
        };
        let mut m = Monitor::at_time_scale(cfg, 2.0);
        m.engage(Flavour::Px4.encode(Mode::External));
        let mut t = fresh(Instant::now());
        let far = Point3::new(5000.0, 0.0, 5.0);
        for i in 0..149 {
            tokio::time::advance(Duration::from_secs(1)).await;
            tick(&mut t);
            t.kinematics.as_mut().unwrap().value.position.x = 2.0 * i as f32;
            assert_eq!(m.check(Instant::now(), &t, &far), Verdict::Go, "{i}");
        }
        m.reset_progress();
        for _ in 0..149 {
            tokio::time::advance(Duration::from_secs(1)).await;
            tick(&mut t);
            t.kinematics.as_mut().unwrap().value.position.x += 2.0;
            assert_eq!(m.check(Instant::now(), &t, &far), Verdict::Go);
        }
        // 296 s since the new goal; 2 s of wall time more are 300.
        tokio::time::advance(Duration::from_secs(2)).await;
        tick(&mut t);
        t.kinematics.as_mut().unwrap().value.position.x += 2.0;
        let v = m.check(Instant::now(), &t, &far);
        assert!(
            matches!(&v, Verdict::End(FlightEnd::Mission(Outcome::Trapped), s) if s.contains("time limit of 300 s")),
            "{v:?}"
        );
    }

    fn alarm(t: &mut TelemetryCache, severity: MavSeverity, text: &str) {
        use crate::bridge::telemetry::Alarm;
        t.alarm = Some(Stamped {
            value: Alarm {
                severity,
                text: text.into(),
            },
            at: Instant::now(),
        });
    }

    /// A crash as PX4 reports it (FLIGHT_TERMINATION in the heartbeat) and
    /// as ArduPilot does (an EMERGENCY text, then a disarm) is a collision;
    /// a failsafe's CRITICAL text before a mode change is not.
    #[tokio::test(start_paused = true)]
    async fn a_crash_the_autopilot_reports_is_a_collision() {
        let collision =
            |v: &Verdict| matches!(v, Verdict::End(FlightEnd::Mission(Outcome::Collision), _));
        let m = engaged();
        let mut t = fresh(Instant::now());
        t.heartbeat.as_mut().unwrap().value.system_status = MavState::MAV_STATE_FLIGHT_TERMINATION;
        let v = m.clone().check(Instant::now(), &t, &GOAL);
        assert!(
            collision(&v) && format!("{v:?}").contains("FLIGHT_TERMINATION"),
            "{v:?}"
        );
        let mut t = fresh(Instant::now());
        alarm(
            &mut t,
            MavSeverity::MAV_SEVERITY_EMERGENCY,
            "Crash: Disarming",
        );
        assert_eq!(m.clone().check(Instant::now(), &t, &GOAL), Verdict::Go);
        t.heartbeat.as_mut().unwrap().value.armed = false;
        let v = m.clone().check(Instant::now(), &t, &GOAL);
        assert!(
            collision(&v) && format!("{v:?}").contains("Crash: Disarming"),
            "{v:?}"
        );
        assert!(!FlightEnd::Mission(Outcome::Collision).may_command());
        // An old alarm explains nothing.
        tokio::time::advance(ALARM_WINDOW + Duration::from_millis(100)).await;
        tick(&mut t);
        let v = m.clone().check(Instant::now(), &t, &GOAL);
        assert!(matches!(v, Verdict::End(FlightEnd::Released, _)), "{v:?}");
        let mut t = fresh(Instant::now());
        alarm(
            &mut t,
            MavSeverity::MAV_SEVERITY_CRITICAL,
            "Offboard signal lost: holding",
        );
        t.heartbeat.as_mut().unwrap().value.custom_mode = Flavour::Px4.encode(Mode::Hold);
        let v = m.clone().check(Instant::now(), &t, &GOAL);
        assert!(matches!(v, Verdict::End(FlightEnd::Released, _)), "{v:?}");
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

    /// An estimator that disowns its horizontal position brakes the
    /// vehicle, even at the goal, until it owns it again.
    #[tokio::test(start_paused = true)]
    async fn a_disowned_position_brakes_even_at_the_goal() {
        use crate::bridge::estimator::EstimatorReport;
        use crate::link::dialect::{EstimatorStatusFlags as F, ESTIMATOR_STATUS_DATA};
        let status = |flags| {
            Some(Stamped {
                value: EstimatorReport::from_estimator_status(&ESTIMATOR_STATUS_DATA {
                    flags,
                    pos_horiz_accuracy: 0.5,
                    ..Default::default()
                }),
                at: Instant::now(),
            })
        };
        let mut m = engaged();
        let mut t = fresh(Instant::now());
        t.kinematics.as_mut().unwrap().value.position = Point3::new(49.0, 0.0, 5.0);
        t.estimator = status(F::ESTIMATOR_ATTITUDE | F::ESTIMATOR_VELOCITY_HORIZ);
        match m.check(Instant::now(), &t, &GOAL) {
            Verdict::Brake(Hazard::BadTelemetry(why)) => {
                assert!(why.contains("disowns its horizontal position"), "{why}")
            }
            v => panic!("{v:?}"),
        }
        t.estimator = status(F::ESTIMATOR_ATTITUDE | F::ESTIMATOR_POS_HORIZ_ABS);
        let v = m.check(Instant::now(), &t, &GOAL);
        assert!(matches!(v, Verdict::End(FlightEnd::SUCCESS, _)), "{v:?}");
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

    /// An estimate 1.9 m from the goal is inside the 2 m radius but not
    /// inside the margin for its error: the flight goes on, unless the
    /// margin is 0.
    #[tokio::test(start_paused = true)]
    async fn arrival_waits_for_the_estimate_s_margin() {
        let mut t = fresh(Instant::now());
        t.kinematics.as_mut().unwrap().value.position = Point3::new(48.1, 0.0, 5.0);
        assert_eq!(engaged().check(Instant::now(), &t, &GOAL), Verdict::Go);
        let mut m = Monitor::new(SafetyConfig {
            arrival_margin_m: 0.0,
            ..SafetyConfig::default()
        });
        m.engage(Flavour::Px4.encode(Mode::External));
        let v = m.check(Instant::now(), &t, &GOAL);
        assert!(matches!(v, Verdict::End(FlightEnd::SUCCESS, _)), "{v:?}");
    }
}
