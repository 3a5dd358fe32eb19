//! Flying a mission: the plan (a file, or downloaded from the autopilot
//! over the MAVLink mission protocol) becomes legs in the local frame, and
//! the same control loop as a single-goal flight flies each leg to its
//! waypoint; on arrival the bridge sends MISSION_ITEM_REACHED, holds for the
//! item's loiter time, sends MISSION_CURRENT for the next item and goes on.
//! A land item lands there; return-to-launch flies home with the controller
//! (never the autopilot's straight line through the obstacles) and lands.
//! docs/missions.md has the frame mapping.

use std::time::Duration;

use nalgebra::Point3;
use serde::Serialize;
use tokio::sync::{broadcast, watch};
use tokio::time::{Instant, MissedTickBehavior};

use super::connection::Connection;
use super::end::FlightEnd;
use super::error::BridgeError;
use super::flight::Flight;
use super::safety::Verdict;
use crate::error::InputError;
use crate::link::dialect::{self, MavMissionResult, MavMissionType, MavSeverity, MissionState};
use crate::link::{Flavour, Msg, SysComp};
use crate::mission::{wire, Mission, Step};

/// Where a mission comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum MissionSource {
    /// A checked plan (from `--mission FILE`).
    Plan(Mission),
    /// Downloaded from the autopilot before take-off.
    Autopilot,
}

/// How far a mission got, in the flight report.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MissionProgress {
    /// Items in the plan (MISSION_CURRENT's total).
    pub total: u16,
    /// The item being flown when the flight ended.
    pub current: Option<u16>,
    /// Items reached, in order (MISSION_ITEM_REACHED sent for each).
    pub reached: Vec<u16>,
    /// Whether every leg was flown.
    pub complete: bool,
}

/// One leg in the local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Leg {
    /// Fly to `to`, then hold `hold_s` seconds (vehicle time).
    Goto {
        /// The item.
        seq: u16,
        /// North, east, altitude above home, m.
        to: Point3<f32>,
        /// Loiter time, s.
        hold_s: f32,
    },
    /// Land where the vehicle is.
    Land {
        /// The item.
        seq: u16,
    },
}

/// The legs of `mission` from `home` (lat, lon deg, AMSL m), projected as
/// `flavour` projects; `cruise_alt` is the altitude a return home flies at
/// when no waypoint came before it.
pub(super) fn legs(
    mission: &Mission,
    flavour: Flavour,
    home: [f64; 3],
    cruise_alt: f32,
) -> Vec<Leg> {
    let mut out = Vec::new();
    let mut alt = cruise_alt;
    for item in &mission.items {
        let seq = item.seq;
        match item.step {
            Step::Takeoff { .. } => {}
            Step::Waypoint { at, hold_s } => {
                let to = at.local(flavour, home);
                alt = to.z;
                out.push(Leg::Goto { seq, to, hold_s });
            }
            Step::Land { at } => {
                if let Some(at) = at {
                    let mut to = at.local(flavour, home);
                    // A land item's altitude is the ground's: arrive at the
                    // cruise altitude above it, then descend.
                    to.z = alt;
                    out.push(Leg::Goto {
                        seq,
                        to,
                        hold_s: 0.0,
                    });
                }
                out.push(Leg::Land { seq });
                break;
            }
            Step::ReturnHome => {
                let to = Point3::new(0.0, 0.0, alt);
                out.push(Leg::Goto {
                    seq,
                    to,
                    hold_s: 0.0,
                });
                out.push(Leg::Land { seq });
                break;
            }
        }
    }
    out
}

/// Downloads the mission from the vehicle over `conn` (waits time-scaled
/// by `scale`). ArduPilot's item 0 is its home and is skipped.
pub async fn download(
    conn: &Connection,
    flavour: Flavour,
    scale: f32,
) -> Result<Mission, BridgeError> {
    let mut rx = conn.mission_messages();
    let vehicle = conn.vehicle();
    let wait = Duration::from_secs(1).div_f32(scale);
    let list = Msg::MISSION_REQUEST_LIST(dialect::MISSION_REQUEST_LIST_DATA {
        target_system: vehicle.system,
        target_component: vehicle.component,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    });
    let count = exchange(conn, &list, &mut rx, vehicle, wait, |m| match m {
        Msg::MISSION_COUNT(c) if c.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION => {
            Some(c.count)
        }
        _ => None,
    })
    .await
    .ok_or_else(|| no_answer("send its mission (MISSION_COUNT)"))?;
    let mut items = Vec::with_capacity(usize::from(count));
    for seq in 0..count {
        let req = Msg::MISSION_REQUEST_INT(dialect::MISSION_REQUEST_INT_DATA {
            seq,
            target_system: vehicle.system,
            target_component: vehicle.component,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        });
        let item = exchange(conn, &req, &mut rx, vehicle, wait, |m| match m {
            Msg::MISSION_ITEM_INT(i) if i.seq == seq => Some(i.clone()),
            _ => None,
        })
        .await
        .ok_or_else(|| no_answer(&format!("send mission item {seq}")))?;
        items.push(item);
    }
    conn.send(&Msg::MISSION_ACK(dialect::MISSION_ACK_DATA {
        target_system: vehicle.system,
        target_component: vehicle.component,
        mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        opaque_id: 0,
    }))
    .await;
    if flavour == Flavour::ArduPilot && !items.is_empty() {
        items.remove(0);
    }
    Ok(wire::mission_from_items(&items, conn.address())?)
}

fn no_answer(what: &str) -> BridgeError {
    BridgeError::Refused {
        what: what.into(),
        result: "no answer".into(),
    }
}

/// Sends `msg` up to five times, each followed by `wait` for a reply from
/// `vehicle` that `pick` accepts.
async fn exchange<T>(
    conn: &Connection,
    msg: &Msg,
    rx: &mut broadcast::Receiver<(SysComp, Msg)>,
    vehicle: SysComp,
    wait: Duration,
    mut pick: impl FnMut(&Msg) -> Option<T>,
) -> Option<T> {
    for _ in 0..5 {
        conn.send(msg).await;
        let deadline = Instant::now() + wait;
        loop {
            match tokio::time::timeout_at(deadline, rx.recv()).await {
                Ok(Ok((from, m))) if from == vehicle => {
                    if let Some(v) = pick(&m) {
                        return Some(v);
                    }
                }
                Ok(Ok(_)) | Ok(Err(broadcast::error::RecvError::Lagged(_))) => {}
                Ok(Err(broadcast::error::RecvError::Closed)) => return None,
                Err(_) => break,
            }
        }
    }
    None
}

impl Flight {
    /// Flies the mission's legs, or to the one goal without a mission.
    pub(super) async fn fly_plan(
        &mut self,
        mode_changes: watch::Receiver<u32>,
    ) -> (FlightEnd, String) {
        if self.legs.is_empty() {
            return self.control(mode_changes).await;
        }
        let legs = std::mem::take(&mut self.legs);
        self.fly_legs(legs, mode_changes).await
    }

    /// Gets the mission from `source`, takes its take-off altitude and
    /// turns it into legs from home.
    pub(super) async fn plan_mission(
        &mut self,
        flavour: Flavour,
        source: MissionSource,
    ) -> Result<(), BridgeError> {
        let mission = match source {
            MissionSource::Plan(m) => m,
            MissionSource::Autopilot => download(&self.conn, flavour, self.cfg.time_scale).await?,
        };
        let home = self.home("HOME_POSITION (needed for a mission)").await?;
        if let Some(a) = mission.takeoff_alt(home[2]) {
            if !(a.is_finite() && (1.0..=500.0).contains(&a)) {
                return Err(InputError::invalid(
                    "mission takeoff item",
                    format!("{a:.1} m above home is outside [1, 500]"),
                )
                .into());
            }
            self.cfg.takeoff_alt_m = Some(a);
        }
        let now_alt = self.tel().kinematics.map_or(0.0, |k| k.value.position.z);
        let cruise = self.cfg.takeoff_alt_m.unwrap_or(now_alt).max(2.0);
        self.legs = legs(&mission, flavour, home, cruise);
        if let Some(Leg::Goto { to, .. }) = self.legs.first() {
            self.goal = *to;
        }
        self.log.mission = Some(MissionProgress {
            total: mission.total,
            ..MissionProgress::default()
        });
        let text = format!(
            "navbridge: mission of {} items, {} legs",
            mission.total,
            self.legs.len()
        );
        self.event(MavSeverity::MAV_SEVERITY_INFO, text).await;
        Ok(())
    }

    /// Flies the legs in order; returns how and why the flight ended.
    pub(super) async fn fly_legs(
        &mut self,
        legs: Vec<Leg>,
        mode_changes: watch::Receiver<u32>,
    ) -> (FlightEnd, String) {
        for leg in legs {
            match leg {
                Leg::Goto { seq, to, hold_s } => {
                    self.goal = to;
                    self.monitor.reset_progress();
                    self.mission_current(seq, MissionState::MISSION_STATE_ACTIVE)
                        .await;
                    let (end, why) = self.control(mode_changes.clone()).await;
                    if end != FlightEnd::SUCCESS {
                        return (end, why);
                    }
                    self.reached(seq).await;
                    if hold_s > 0.0 {
                        if let Some(end) = self.loiter(hold_s, mode_changes.clone()).await {
                            return end;
                        }
                    }
                }
                Leg::Land { seq } => {
                    self.cfg.land = true;
                    if let Some(p) = self.log.mission.as_mut() {
                        p.current = Some(seq);
                    }
                    break;
                }
            }
        }
        if let Some(p) = self.log.mission.as_mut() {
            p.complete = true;
        }
        let total = self.log.mission.as_ref().map_or(0, |p| p.total);
        let seq = self
            .log
            .mission
            .as_ref()
            .and_then(|p| p.current)
            .unwrap_or(0);
        self.mission_current(seq, MissionState::MISSION_STATE_COMPLETE)
            .await;
        let end = if self.cfg.land { "landing" } else { "holding" };
        (
            FlightEnd::SUCCESS,
            format!("success: mission complete ({total} items): {end}"),
        )
    }

    /// Holds for `secs` of vehicle time; `Some` if the flight ended meanwhile.
    async fn loiter(
        &mut self,
        secs: f32,
        mut mode_changes: watch::Receiver<u32>,
    ) -> Option<(FlightEnd, String)> {
        self.setpoint
            .send_replace(Some(super::offboard::Setpoint::hold(self.last_yaw)));
        let until = Instant::now() + self.scaled(Duration::from_secs_f32(secs));
        let mut safety = tokio::time::interval(self.scaled(Duration::from_millis(50)));
        safety.set_missed_tick_behavior(MissedTickBehavior::Delay);
        while Instant::now() < until {
            tokio::select! {
                _ = safety.tick() => {}
                _ = tokio::time::sleep_until(until) => {}
                r = mode_changes.changed() => {
                    if r.is_err() {
                        return Some((FlightEnd::LinkLost, "link lost: receive task ended".into()));
                    }
                }
            }
            let t = self.tel();
            // Within the goal radius is where a loiter should be; only the
            // other endings count here.
            if let Verdict::End(o, why) = self.monitor.check(Instant::now(), &t, &self.goal) {
                if o != FlightEnd::SUCCESS {
                    if !o.may_command() {
                        self.setpoint.send_replace(None);
                    }
                    return Some((o, why));
                }
            }
        }
        None
    }

    /// MISSION_ITEM_REACHED for `seq`, an event, and the progress.
    async fn reached(&mut self, seq: u16) {
        if let Some(p) = self.log.mission.as_mut() {
            p.reached.push(seq);
        }
        self.conn
            .send(&Msg::MISSION_ITEM_REACHED(
                dialect::MISSION_ITEM_REACHED_DATA { seq },
            ))
            .await;
        self.event(
            MavSeverity::MAV_SEVERITY_INFO,
            format!("navbridge: reached mission item {seq}"),
        )
        .await;
    }

    /// MISSION_CURRENT for `seq` in `state`.
    async fn mission_current(&mut self, seq: u16, state: MissionState) {
        let total = match self.log.mission.as_mut() {
            Some(p) => {
                p.current = Some(seq);
                p.total
            }
            None => 0,
        };
        let msg = Msg::MISSION_CURRENT(dialect::MISSION_CURRENT_DATA {
            seq,
            total,
            mission_state: state,
            mission_mode: 1,
            mission_id: 0,
            fence_id: 0,
            rally_points_id: 0,
        });
        self.conn.send(&msg).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::{wpl, Altitude, Item, Position};

    #[test]
    fn legs_in_the_local_frame() {
        let home = [47.397742, 8.545594, 488.0];
        let text = "QGC WPL 110\n\
0\t1\t0\t16\t0\t0\t0\t0\t0\t0\t0\t1\n\
1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t8\t1\n\
2\t0\t3\t16\t3\t0\t0\t0\t47.397832\t8.545594\t9\t1\n\
3\t0\t0\t16\t0\t0\t0\t0\t47.397742\t8.545727\t498\t1\n\
4\t0\t2\t20\t0\t0\t0\t0\t0\t0\t0\t1\n\
5\t0\t3\t16\t0\t0\t0\t0\t47.5\t8.5\t9\t1\n";
        let m = wpl::parse(text, "t").unwrap();
        let l = legs(&m, Flavour::Px4, home, 5.0);
        assert_eq!(l.len(), 4, "{l:?}");
        let Leg::Goto { seq, to, hold_s } = l[0] else {
            panic!()
        };
        assert_eq!((seq, hold_s), (2, 3.0));
        assert!(
            (to.x - 10.0).abs() < 0.1 && to.y.abs() < 0.01 && to.z == 9.0,
            "{to:?}"
        );
        let Leg::Goto { to, .. } = l[1] else { panic!() };
        assert!(to.x.abs() < 0.01 && (to.y - 10.0).abs() < 0.1 && (to.z - 10.0).abs() < 1e-3);
        assert_eq!(
            l[2],
            Leg::Goto {
                seq: 4,
                to: Point3::new(0.0, 0.0, 10.0),
                hold_s: 0.0
            }
        );
        assert_eq!(l[3], Leg::Land { seq: 4 }, "nothing after the return home");
        let land_there = Mission {
            items: vec![Item {
                seq: 0,
                step: Step::Land {
                    at: Some(Position {
                        lat: 47.397832,
                        lon: 8.545594,
                        alt: Altitude::AboveHome(0.0),
                    }),
                },
            }],
            total: 1,
        };
        let l = legs(&land_there, Flavour::Px4, home, 6.0);
        assert!(matches!(l[0], Leg::Goto { to, .. } if to.z == 6.0));
        assert_eq!(l[1], Leg::Land { seq: 0 });
    }
}
