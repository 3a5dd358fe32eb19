//! The emulated autopilot: arming, modes, takeoff and landing, the setpoint
//! rules of each flavour, and the vehicle's response. Pure state and time
//! (simulated seconds): no sockets, so it is tested directly.

use nalgebra::{Point3, Vector3};

use crate::link::dialect::MavResult;
use crate::link::{Flavour, Mode};
use crate::realism::wind::Wind;
use crate::vehicle::{wrap_angle, Command, Motion, VehicleConfig};
use crate::world::{Contact, Scratch, World};

/// The response model lives beside eq. 7 (`crate::vehicle::response`):
/// one model for the env and the SITL.
pub use crate::vehicle::Response;

/// A velocity setpoint as received (world frame: north, east, up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityTarget {
    /// Velocity, m/s (north, east, up).
    pub velocity: Vector3<f32>,
    /// Yaw to hold, rad, if given.
    pub yaw: Option<f32>,
    /// Yaw rate, rad/s, if given instead.
    pub yaw_rate: Option<f32>,
}

/// Landed state, as EXTENDED_SYS_STATE reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Landed {
    /// On the ground.
    OnGround,
    /// Climbing out.
    Takeoff,
    /// Airborne, after the take-off climb.
    InAir,
    /// Descending to land.
    Landing,
}

/// What happened during a step that the outside should hear about.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Text for a STATUSTEXT, with "critical" severity or not.
    Text(bool, String),
}

/// Seconds without setpoints after which PX4 leaves OFFBOARD, unless
/// COM_OF_LOSS_T says otherwise ([`Autopilot::offboard_loss_s`]).
pub const PX4_OFFBOARD_LOSS_S: f64 = 1.0;
/// Seconds without velocity commands after which ArduPilot GUIDED stops.
pub const ARDUPILOT_GUIDED_TIMEOUT_S: f64 = 3.0;
/// PX4 grants OFFBOARD only if a setpoint arrived this recently.
pub const PX4_OFFBOARD_ENTRY_S: f64 = 0.5;
const CLIMB_MPS: f32 = 1.5;
const DESCENT_MPS: f32 = 1.0;
const RTL_MPS: f32 = 3.0;

/// Autopilot and vehicle state.
#[derive(Debug, Clone)]
pub struct Autopilot {
    /// The flavour it emulates.
    pub flavour: Flavour,
    /// Whether armed.
    pub armed: bool,
    /// Current mode.
    pub mode: Mode,
    /// Landed state.
    pub landed: Landed,
    /// Position, world frame (x north, y east, z up), m.
    pub position: Point3<f32>,
    /// Velocity, world frame, m/s.
    pub velocity: Vector3<f32>,
    /// Heading, rad.
    pub heading: f32,
    /// Yaw rate, rad/s.
    pub yaw_rate: f32,
    /// Home (the take-off point), world frame.
    pub home: Point3<f32>,
    /// Altitude a takeoff climbs to, m above home.
    pub takeoff_target: Option<f32>,
    /// The latest velocity setpoint and when it came (sim s).
    pub setpoint: Option<(f64, VelocityTarget)>,
    /// Set once the vehicle has hit something: it stays where it stopped.
    pub crashed: Option<Contact>,
    /// When it touched down (for the auto-disarm), sim s.
    touchdown_at: Option<f64>,
    /// Vehicle limits (speed clamps) and radius.
    pub vehicle: VehicleConfig,
    /// Response model.
    pub response: Response,
    /// Wind and gusts (realism), if any.
    pub wind: Option<Wind>,
    /// Action latency (realism): a setpoint takes effect this long after it
    /// arrives, vehicle time, s.
    pub latency_s: f64,
    /// Setpoints received but not yet in effect (latency), oldest first:
    /// when each takes effect, when it arrived, the setpoint.
    pending: std::collections::VecDeque<(f64, f64, VelocityTarget)>,
    /// Default takeoff altitude (NaN in the command), m above home.
    pub default_takeoff_alt: f32,
    /// PX4's lowest takeoff altitude (MIS_TAKEOFF_ALT), m above home;
    /// `default_takeoff_alt` until the SITL sets it from its parameters.
    pub min_takeoff_alt: f32,
    /// What the last takeoff has to say (PX4's minimum-altitude notice).
    pub takeoff_note: Option<Event>,
    /// PX4's offboard-loss timeout (COM_OF_LOSS_T), s of vehicle time;
    /// [`PX4_OFFBOARD_LOSS_S`] until the SITL sets it from its parameters.
    pub offboard_loss_s: f64,
    scratch: Scratch,
}

impl Autopilot {
    /// A disarmed vehicle on the ground at `home`, facing `heading`.
    pub fn new(
        flavour: Flavour,
        home: Point3<f32>,
        heading: f32,
        vehicle: VehicleConfig,
        response: Response,
        default_takeoff_alt: f32,
    ) -> Self {
        Autopilot {
            flavour,
            armed: false,
            mode: match flavour {
                Flavour::Px4 => Mode::Hold,
                Flavour::ArduPilot => Mode::Manual,
            },
            landed: Landed::OnGround,
            position: home,
            velocity: Vector3::zeros(),
            heading: wrap_angle(heading),
            yaw_rate: 0.0,
            home,
            takeoff_target: None,
            setpoint: None,
            crashed: None,
            touchdown_at: None,
            vehicle,
            response,
            wind: None,
            latency_s: 0.0,
            pending: Default::default(),
            default_takeoff_alt,
            min_takeoff_alt: default_takeoff_alt,
            takeoff_note: None,
            offboard_loss_s: PX4_OFFBOARD_LOSS_S,
            scratch: Scratch::default(),
        }
    }

    /// Height above home, m.
    pub fn altitude(&self) -> f32 {
        self.position.z - self.home.z
    }

    /// Arm (`true`) or disarm; `force` disarms in the air.
    pub fn arm(&mut self, arm: bool, force: bool) -> MavResult {
        if arm {
            if self.crashed.is_some() {
                return MavResult::MAV_RESULT_DENIED;
            }
            self.armed = true;
            MavResult::MAV_RESULT_ACCEPTED
        } else if self.landed == Landed::OnGround || force {
            self.armed = false;
            self.takeoff_target = None;
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            MavResult::MAV_RESULT_DENIED
        }
    }

    /// MAV_CMD_NAV_TAKEOFF: `param7` is AMSL on PX4 (`home_amsl` given),
    /// relative on ArduPilot; NaN means the default altitude. PX4 never
    /// takes off lower than `min_takeoff_alt` (MIS_TAKEOFF_ALT): a lower or
    /// missing altitude climbs to it and says so, as PX4-Autopilot
    /// `src/modules/navigator/takeoff.cpp` does.
    pub fn takeoff(&mut self, param7: f32, home_amsl: f32) -> MavResult {
        if !self.armed || self.crashed.is_some() {
            return MavResult::MAV_RESULT_DENIED;
        }
        let alt = match self.flavour {
            Flavour::Px4 => {
                let min = self.min_takeoff_alt;
                let note = |critical| {
                    Some(Event::Text(
                        critical,
                        format!("Using minimum takeoff altitude: {min:.2} m"),
                    ))
                };
                if param7.is_nan() {
                    self.takeoff_note = note(false);
                    min
                } else {
                    let alt = param7 - home_amsl;
                    if alt < min {
                        if alt < min - 0.1 {
                            self.takeoff_note = note(true);
                        }
                        min
                    } else {
                        alt
                    }
                }
            }
            Flavour::ArduPilot if param7.is_nan() => self.default_takeoff_alt,
            Flavour::ArduPilot => param7,
        };
        if !(alt.is_finite() && alt > 0.5 && alt < 1000.0) {
            self.takeoff_note = None;
            return MavResult::MAV_RESULT_FAILED;
        }
        match self.flavour {
            Flavour::Px4 => self.mode = Mode::Takeoff,
            Flavour::ArduPilot => {
                if self.mode != Mode::External {
                    self.takeoff_note = None;
                    return MavResult::MAV_RESULT_DENIED;
                }
            }
        }
        self.takeoff_target = Some(alt);
        self.landed = Landed::Takeoff;
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// MAV_CMD_NAV_LAND.
    pub fn land(&mut self) -> MavResult {
        if self.crashed.is_some() {
            return MavResult::MAV_RESULT_DENIED;
        }
        self.mode = Mode::Land;
        self.takeoff_target = None;
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// A mode change requested at sim time `now`.
    pub fn set_mode(&mut self, mode: Mode, now: f64) -> MavResult {
        match (self.flavour, mode) {
            (_, Mode::Other(_)) => return MavResult::MAV_RESULT_UNSUPPORTED,
            (Flavour::Px4, Mode::External) => {
                let fresh = self
                    .last_heard()
                    .is_some_and(|t| now - t <= PX4_OFFBOARD_ENTRY_S);
                if !fresh {
                    return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
                }
            }
            (Flavour::Px4, Mode::Takeoff) => return self.takeoff(f32::NAN, 0.0),
            _ => {}
        }
        if mode == Mode::Land {
            return self.land();
        }
        self.mode = mode;
        if mode != Mode::External && self.flavour == Flavour::ArduPilot {
            self.takeoff_target = None;
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// A velocity setpoint arrived at sim time `now`; it takes effect
    /// `latency_s` later.
    pub fn on_setpoint(&mut self, target: VelocityTarget, now: f64) {
        self.on_setpoint_observed(target, now, None);
    }

    /// A velocity setpoint arrived at sim time `now`, decided on the
    /// sensor data of sim time `observed` (if known). The realism's latency
    /// is the env's: from the observation to the effect. So it takes effect
    /// `latency_s` after `observed`, or at once if the wire (the sensor's
    /// sample age, the companion, the link) took longer than that; without
    /// `observed`, `latency_s` after it arrived. Setpoints take effect in
    /// the order they came.
    pub fn on_setpoint_observed(
        &mut self,
        target: VelocityTarget,
        now: f64,
        observed: Option<f64>,
    ) {
        if self.latency_s <= 0.0 {
            self.setpoint = Some((now, target));
            return;
        }
        let due = observed
            .filter(|t| t.is_finite() && *t <= now)
            .map_or(now + self.latency_s, |t| (t + self.latency_s).max(now));
        let due = self.pending.back().map_or(due, |&(d, _, _)| due.max(d));
        self.pending.push_back((due, now, target));
    }

    /// When the latest setpoint arrived (sim s), in effect or still
    /// delayed: the stream is alive while setpoints arrive, whatever the
    /// latency.
    fn last_heard(&self) -> Option<f64> {
        match self.pending.back() {
            Some(&(_, arrived, _)) => Some(arrived),
            None => self.setpoint.map(|(t, _)| t),
        }
    }

    /// Puts the delayed setpoints that are due at `now` into effect (each
    /// as arrived at its due time, for the setpoint timeouts).
    fn apply_due(&mut self, now: f64) {
        while let Some(&(due, _, sp)) = self.pending.front() {
            if due > now {
                break;
            }
            self.pending.pop_front();
            self.setpoint = Some((due, sp));
        }
    }

    /// Setpoint rules that depend on time: PX4 leaves OFFBOARD when the
    /// stream stops.
    fn supervise(&mut self, now: f64, events: &mut Vec<Event>) {
        if self.flavour == Flavour::Px4 && self.mode == Mode::External {
            let lost = self
                .last_heard()
                .is_none_or(|t| now - t > self.offboard_loss_s);
            if lost {
                self.mode = Mode::Hold;
                events.push(Event::Text(true, "Offboard signal lost: holding".into()));
            }
        }
    }

    /// What the vehicle is asked to do now: velocity (north, east, up) and
    /// yaw target or yaw rate.
    fn command(&mut self, now: f64) -> (Vector3<f32>, Option<f32>, f32) {
        if !self.armed || self.crashed.is_some() {
            return (Vector3::zeros(), None, 0.0);
        }
        if let Some(target) = self.takeoff_target {
            if self.mode == Mode::Takeoff
                || (self.flavour == Flavour::ArduPilot && self.mode == Mode::External)
            {
                return (
                    Vector3::new(
                        0.0,
                        0.0,
                        CLIMB_MPS.min((target - self.altitude()) * 2.0 + 0.2),
                    ),
                    None,
                    0.0,
                );
            }
        }
        match self.mode {
            Mode::Land => (Vector3::new(0.0, 0.0, -DESCENT_MPS), None, 0.0),
            Mode::Rtl => {
                let d = self.home - self.position;
                let h = Vector3::new(d.x, d.y, 0.0);
                if h.norm() < 0.5 {
                    self.mode = Mode::Land;
                    (Vector3::zeros(), None, 0.0)
                } else {
                    (h.normalize() * RTL_MPS.min(h.norm()), None, 0.0)
                }
            }
            Mode::External => {
                let timeout = match self.flavour {
                    Flavour::Px4 => self.offboard_loss_s,
                    Flavour::ArduPilot => ARDUPILOT_GUIDED_TIMEOUT_S,
                };
                match self.setpoint {
                    Some((t, sp)) if now - t <= timeout => {
                        let mut v = sp.velocity;
                        let hs = (v.x * v.x + v.y * v.y).sqrt();
                        if hs > self.vehicle.max_speed_mps {
                            let k = self.vehicle.max_speed_mps / hs;
                            v.x *= k;
                            v.y *= k;
                        }
                        v.z =
                            v.z.clamp(-self.vehicle.max_climb_mps, self.vehicle.max_climb_mps);
                        (v, sp.yaw, sp.yaw_rate.unwrap_or(0.0))
                    }
                    _ => (Vector3::zeros(), None, 0.0),
                }
            }
            _ => (Vector3::zeros(), None, 0.0),
        }
    }

    /// Advances `h` simulated seconds at sim time `now`, with collisions
    /// against `world`; what the outside should hear goes to `events`.
    pub fn step(&mut self, world: &World, now: f64, h: f32, events: &mut Vec<Event>) {
        self.apply_due(now);
        self.supervise(now, events);
        let (cmd, yaw, yaw_rate) = self.command(now);
        let m = self.response.track(
            &Motion {
                velocity: self.velocity,
                heading: self.heading,
                yaw_rate: self.yaw_rate,
            },
            &Command {
                velocity: cmd,
                yaw,
                yaw_rate,
            },
            h,
        );
        self.velocity = m.velocity;
        self.heading = m.heading;
        self.yaw_rate = m.yaw_rate;
        // The wind the velocity loop has not rejected yet (realism), only
        // in free flight: on the ground the vehicle does not drift.
        let gusts = match self.wind.as_mut() {
            Some(w) if self.landed == Landed::InAir => w.advance(h),
            _ => Vector3::zeros(),
        };
        if !self.armed || self.crashed.is_some() {
            self.velocity = Vector3::zeros();
            self.yaw_rate = 0.0;
            return;
        }
        let from = self.position;
        let mut to = from + (self.velocity + gusts) * h;
        if to.z <= self.home.z && self.velocity.z <= 0.0 {
            to.z = self.home.z;
        }
        // The ground counts as an obstacle only in free flight.
        let near_ground = matches!(
            self.landed,
            Landed::OnGround | Landed::Takeoff | Landed::Landing
        ) || matches!(self.mode, Mode::Land)
            // Hovering just above the ground (a climb cut short) touches it.
            || self.altitude() < self.vehicle.radius_m + 0.2;
        let contact = world
            .sweep_sphere(&from, &to, self.vehicle.radius_m, &mut self.scratch)
            .filter(|(_, c)| !(near_ground && *c == Contact::Ground));
        let contact = if near_ground && contact.is_some() {
            // A sphere resting on the ground "touches" it; re-test clear of it.
            let lift = Vector3::new(0.0, 0.0, self.vehicle.radius_m + 0.01);
            let (a, b) = (from + lift, to + lift);
            world
                .sweep_sphere(&a, &b, self.vehicle.radius_m, &mut self.scratch)
                .filter(|(_, c)| *c != Contact::Ground)
        } else {
            contact
        };
        let contact = crate::env::fence_contact(world, &from, &to, contact);
        if let Some((t, c)) = contact {
            self.position = from + (to - from) * t;
            self.velocity = Vector3::zeros();
            self.crashed = Some(c);
            self.mode = Mode::Hold;
            events.push(Event::Text(
                true,
                format!("Collision with {c:?}: vehicle stopped"),
            ));
            return;
        }
        self.position = to;
        self.update_landed(now, events);
    }

    fn update_landed(&mut self, now: f64, events: &mut Vec<Event>) {
        let alt = self.altitude();
        match self.landed {
            Landed::Takeoff => {
                let climbing = self.mode == Mode::Takeoff
                    || (self.flavour == Flavour::ArduPilot && self.mode == Mode::External);
                if !climbing {
                    // Another mode took over mid-climb.
                    self.takeoff_target = None;
                }
                if let Some(t) = self.takeoff_target {
                    if alt >= t - 0.05 {
                        self.takeoff_target = None;
                        self.landed = Landed::InAir;
                        if self.flavour == Flavour::Px4 && self.mode == Mode::Takeoff {
                            self.mode = Mode::Hold;
                        }
                        events.push(Event::Text(
                            false,
                            format!("Takeoff complete at {alt:.1} m"),
                        ));
                    }
                } else {
                    self.landed = Landed::InAir;
                }
            }
            Landed::OnGround => {
                if alt > 0.1 {
                    self.landed = Landed::InAir;
                    self.touchdown_at = None;
                } else if self.mode == Mode::Land && self.armed {
                    // Landed: disarm after a second on the ground, as PX4 does.
                    let t = *self.touchdown_at.get_or_insert(now);
                    if now - t > 1.0 {
                        self.armed = false;
                        self.touchdown_at = None;
                        self.mode = match self.flavour {
                            Flavour::Px4 => Mode::Hold,
                            Flavour::ArduPilot => Mode::Land,
                        };
                        events.push(Event::Text(false, "Landed and disarmed".into()));
                    }
                }
            }
            Landed::InAir | Landed::Landing => {
                if self.mode == Mode::Land {
                    self.landed = Landed::Landing;
                }
                if alt <= 0.01 {
                    self.landed = Landed::OnGround;
                    self.velocity = Vector3::zeros();
                    self.touchdown_at = Some(now);
                    events.push(Event::Text(false, "Touchdown".into()));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ap(f: Flavour) -> Autopilot {
        Autopilot::new(
            f,
            Point3::new(0.0, 0.0, 0.0),
            0.0,
            VehicleConfig::default(),
            Response::Ideal,
            5.0,
        )
    }

    /// 2 m/s north, heading north.
    const NORTH: VelocityTarget = VelocityTarget {
        velocity: Vector3::new(2.0, 0.0, 0.0),
        yaw: Some(0.0),
        yaw_rate: None,
    };

    /// A PX4 set up by `setup`, armed, 5 m up after its takeoff, switched to
    /// OFFBOARD on one [`NORTH`] setpoint: the autopilot and the time.
    fn px4_in_offboard(w: &World, setup: impl FnOnce(&mut Autopilot)) -> (Autopilot, f64) {
        let mut a = ap(Flavour::Px4);
        setup(&mut a);
        let mut t = 0.0;
        a.arm(true, false);
        a.takeoff(f32::NAN, 0.0);
        fly(&mut a, w, &mut t, 6.0);
        a.on_setpoint(NORTH, t);
        assert_eq!(
            a.set_mode(Mode::External, t),
            MavResult::MAV_RESULT_ACCEPTED
        );
        (a, t)
    }

    fn fly(a: &mut Autopilot, w: &World, t: &mut f64, secs: f64) -> Vec<Event> {
        let mut ev = Vec::new();
        let h = 0.02;
        let end = *t + secs;
        while *t < end {
            *t += h as f64;
            a.step(w, *t, h, &mut ev);
        }
        ev
    }

    #[test]
    fn px4_takeoff_offboard_and_loss() {
        let w = World::empty([100.0, 100.0], 50.0);
        let mut a = ap(Flavour::Px4);
        let mut t = 0.0;
        assert_eq!(a.takeoff(f32::NAN, 0.0), MavResult::MAV_RESULT_DENIED);
        assert_eq!(a.arm(true, false), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(a.takeoff(f32::NAN, 0.0), MavResult::MAV_RESULT_ACCEPTED);
        fly(&mut a, &w, &mut t, 6.0);
        assert!((a.altitude() - 5.0).abs() < 0.2, "{}", a.altitude());
        assert_eq!(a.mode, Mode::Hold);
        // OFFBOARD needs a live stream first.
        assert_eq!(
            a.set_mode(Mode::External, t),
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        );
        let sp = VelocityTarget {
            velocity: Vector3::new(2.0, 0.0, 0.0),
            yaw: Some(0.0),
            yaw_rate: None,
        };
        a.on_setpoint(sp, t);
        assert_eq!(
            a.set_mode(Mode::External, t),
            MavResult::MAV_RESULT_ACCEPTED
        );
        for _ in 0..10 {
            a.on_setpoint(sp, t);
            fly(&mut a, &w, &mut t, 0.1);
        }
        assert!(a.position.x > 1.5);
        // Stream stops: hold after 1 s.
        let ev = fly(&mut a, &w, &mut t, 1.5);
        assert_eq!(a.mode, Mode::Hold);
        assert!(ev.iter().any(|Event::Text(_, s)| s.contains("Offboard")));
        assert_eq!(a.velocity, Vector3::zeros());
    }

    /// COM_OF_LOSS_T sets how long a silent stream keeps OFFBOARD.
    #[test]
    fn px4_offboard_loss_follows_com_of_loss_t() {
        let w = World::empty([100.0, 100.0], 50.0);
        let (mut a, mut t) = px4_in_offboard(&w, |a| a.offboard_loss_s = 3.0);
        let x0 = a.position.x;
        fly(&mut a, &w, &mut t, 2.5);
        assert_eq!(
            a.mode,
            Mode::External,
            "2.5 s of silence under a 3 s timeout"
        );
        assert!(a.position.x - x0 > 3.0, "still flying the last setpoint");
        fly(&mut a, &w, &mut t, 1.0);
        assert_eq!(a.mode, Mode::Hold);
    }

    #[test]
    fn ardupilot_guided_stops_after_three_seconds() {
        let w = World::empty([100.0, 100.0], 50.0);
        let mut a = ap(Flavour::ArduPilot);
        let mut t = 0.0;
        a.arm(true, false);
        assert_eq!(
            a.takeoff(4.0, 0.0),
            MavResult::MAV_RESULT_DENIED,
            "needs GUIDED"
        );
        a.set_mode(Mode::External, t);
        assert_eq!(a.takeoff(4.0, 0.0), MavResult::MAV_RESULT_ACCEPTED);
        fly(&mut a, &w, &mut t, 5.0);
        assert!((a.altitude() - 4.0).abs() < 0.2);
        a.on_setpoint(
            VelocityTarget {
                velocity: Vector3::new(0.0, 1.0, 0.0),
                yaw: None,
                yaw_rate: None,
            },
            t,
        );
        fly(&mut a, &w, &mut t, 2.0);
        assert!(a.velocity.y > 0.9);
        fly(&mut a, &w, &mut t, 1.5);
        assert_eq!(a.velocity, Vector3::zeros());
        assert_eq!(a.mode, Mode::External, "GUIDED stays");
    }

    /// Realism's latency in vehicle time: a setpoint takes effect
    /// `latency_s` after it arrives, and OFFBOARD still sees the stream.
    #[test]
    fn latency_delays_setpoints_in_vehicle_time() {
        let w = World::empty([100.0, 100.0], 50.0);
        let (mut a, mut t) = px4_in_offboard(&w, |a| a.latency_s = 0.3);
        fly(&mut a, &w, &mut t, 0.2);
        assert_eq!(a.velocity, Vector3::zeros(), "not yet in effect");
        fly(&mut a, &w, &mut t, 0.2);
        assert_eq!(a.velocity.x, 2.0, "in effect after 0.3 s");
    }

    /// The realism's latency counts from the observation, as in the env
    /// (100 ms here): a setpoint decided on 30 ms old ranges takes effect
    /// 70 ms after it arrives, one decided on 200 ms old ranges at once,
    /// one without a known observation 100 ms after it arrives; and a
    /// setpoint never overtakes an earlier one.
    #[test]
    fn latency_counts_from_the_observation() {
        let w = World::empty([100.0, 100.0], 50.0);
        let sp = |vx| VelocityTarget {
            velocity: Vector3::new(vx, 0.0, 0.0),
            yaw: Some(0.0),
            yaw_rate: None,
        };
        let airborne = || {
            let mut a = ap(Flavour::Px4);
            a.latency_s = 0.1;
            let mut t = 0.0;
            a.arm(true, false);
            a.takeoff(f32::NAN, 0.0);
            fly(&mut a, &w, &mut t, 6.0);
            a.on_setpoint(sp(0.0), t);
            assert_eq!(
                a.set_mode(Mode::External, t),
                MavResult::MAV_RESULT_ACCEPTED
            );
            fly(&mut a, &w, &mut t, 0.3);
            (a, t)
        };
        // Two ticks of 20 ms each call.
        let two = |a: &mut Autopilot, t: &mut f64| fly(a, &w, t, 0.03);
        // Observed 30 ms before it arrived: due 70 ms after.
        let (mut a, mut t) = airborne();
        a.on_setpoint_observed(sp(2.0), t, Some(t - 0.03));
        two(&mut a, &mut t);
        assert_eq!(a.velocity, Vector3::zeros(), "40 ms: not yet");
        two(&mut a, &mut t);
        assert_eq!(a.velocity.x, 2.0, "80 ms: in effect");
        // Observed 200 ms before: the wire took longer, at the next tick.
        let (mut a, mut t) = airborne();
        a.on_setpoint_observed(sp(2.0), t, Some(t - 0.2));
        fly(&mut a, &w, &mut t, 0.01);
        assert_eq!(a.velocity.x, 2.0, "20 ms: in effect");
        // Unknown observation: 100 ms after it arrived.
        let (mut a, mut t) = airborne();
        a.on_setpoint_observed(sp(2.0), t, None);
        two(&mut a, &mut t);
        two(&mut a, &mut t);
        assert_eq!(a.velocity, Vector3::zeros(), "80 ms: not yet");
        two(&mut a, &mut t);
        assert_eq!(a.velocity.x, 2.0, "120 ms: in effect");
        // Behind an earlier setpoint, a stale one waits its turn.
        let (mut a, mut t) = airborne();
        a.on_setpoint_observed(sp(1.0), t, None);
        a.on_setpoint_observed(sp(2.0), t, Some(t - 0.2));
        two(&mut a, &mut t);
        two(&mut a, &mut t);
        assert_eq!(a.velocity, Vector3::zeros(), "80 ms: held behind the first");
        two(&mut a, &mut t);
        assert_eq!(a.velocity.x, 2.0, "120 ms: both due, the latest in force");
    }

    #[test]
    fn collisions_stop_the_vehicle() {
        use crate::world::{FamilyKind, Obstacle};
        let wall =
            Obstacle::cuboid_on_ground(5.5, 0.0, 0.0, [0.5, 20.0, 15.0], FamilyKind::Wall, 0);
        let w = World::new("wall", [100.0, 100.0], 50.0, vec![wall]);
        let mut a = ap(Flavour::ArduPilot);
        let mut t = 0.0;
        a.arm(true, false);
        a.set_mode(Mode::External, t);
        a.takeoff(3.0, 0.0);
        fly(&mut a, &w, &mut t, 4.0);
        let mut ev = Vec::new();
        for _ in 0..100 {
            a.on_setpoint(
                VelocityTarget {
                    velocity: Vector3::new(3.0, 0.0, 0.0),
                    yaw: Some(0.0),
                    yaw_rate: None,
                },
                t,
            );
            ev.extend(fly(&mut a, &w, &mut t, 0.1));
        }
        assert!(a.crashed.is_some());
        assert!(
            a.position.x < 5.0 - 0.39 && a.position.x > 4.0,
            "{}",
            a.position.x
        );
        assert!(ev
            .iter()
            .any(|Event::Text(c, s)| *c && s.contains("Collision")));
    }

    #[test]
    fn climbing_above_the_band_crashes_into_the_fence() {
        let w = World::empty([100.0, 100.0], 50.0).with_fence(Some(10.0));
        let mut a = ap(Flavour::ArduPilot);
        let mut t = 0.0;
        a.arm(true, false);
        a.set_mode(Mode::External, t);
        a.takeoff(3.0, 0.0);
        fly(&mut a, &w, &mut t, 4.0);
        assert!(a.crashed.is_none());
        for _ in 0..100 {
            a.on_setpoint(
                VelocityTarget {
                    velocity: Vector3::new(0.0, 0.0, 2.0),
                    yaw: Some(0.0),
                    yaw_rate: None,
                },
                t,
            );
            fly(&mut a, &w, &mut t, 0.1);
        }
        assert_eq!(a.crashed, Some(Contact::Fence));
        assert!(a.altitude() <= 10.0 + 1e-3, "{}", a.altitude());
    }

    #[test]
    fn a_climb_cut_short_near_the_ground_is_no_crash() {
        let w = World::empty([100.0, 100.0], 50.0);
        let mut a = ap(Flavour::Px4);
        let mut t = 0.0;
        a.arm(true, false);
        a.takeoff(f32::NAN, 0.0);
        fly(&mut a, &w, &mut t, 0.04);
        assert!(a.altitude() > 0.0 && a.altitude() < 0.2);
        assert_eq!(a.set_mode(Mode::Manual, t), MavResult::MAV_RESULT_ACCEPTED);
        fly(&mut a, &w, &mut t, 2.0);
        assert!(a.crashed.is_none());
        assert_eq!(a.mode, Mode::Manual);
    }

    #[test]
    fn land_and_disarm() {
        let w = World::empty([100.0, 100.0], 50.0);
        let mut a = ap(Flavour::Px4);
        let mut t = 0.0;
        a.arm(true, false);
        a.takeoff(f32::NAN, 0.0);
        fly(&mut a, &w, &mut t, 6.0);
        assert_eq!(a.arm(false, false), MavResult::MAV_RESULT_DENIED);
        a.land();
        fly(&mut a, &w, &mut t, 8.0);
        assert_eq!(a.landed, Landed::OnGround);
        assert!(!a.armed);
        assert!(a.crashed.is_none());
    }

    #[test]
    fn px4_takeoff_below_home_climbs_to_mis_takeoff_alt() {
        let w = World::empty([100.0, 100.0], 50.0);
        let mut a = ap(Flavour::Px4);
        a.min_takeoff_alt = 3.0;
        a.arm(true, false);
        // Home at 488 m AMSL: 480 m is below it, 489 m is under the minimum.
        for (param7, critical) in [
            (480.0, Some(true)),
            (489.0, Some(true)),
            (f32::NAN, Some(false)),
        ] {
            a.takeoff_note = None;
            assert_eq!(a.takeoff(param7, 488.0), MavResult::MAV_RESULT_ACCEPTED);
            let note = a.takeoff_note.clone();
            assert!(
                matches!(&note, Some(Event::Text(c, s)) if Some(*c) == critical && s.contains("3.00 m")),
                "{param7}: {note:?}"
            );
            assert_eq!(a.takeoff_target, Some(3.0));
        }
        let mut t = 0.0;
        fly(&mut a, &w, &mut t, 12.0);
        assert!((a.altitude() - 3.0).abs() < 0.2, "{}", a.altitude());
        // Above the minimum: the requested altitude, no notice.
        a.takeoff_note = None;
        assert_eq!(a.takeoff(494.0, 488.0), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(a.takeoff_target, Some(6.0));
        assert!(a.takeoff_note.is_none());
    }
}
