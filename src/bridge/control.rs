//! The control loop: every control period the safety rules judge the latest
//! telemetry and the pilot turns it into the one current setpoint; mode
//! changes wake the loop at once; ground-station goal changes are answered
//! in between. Then [`Flight::finish`] leaves the vehicle holding (or
//! landing) unless someone else has it.

use std::time::Duration;

use nalgebra::Point3;
use tokio::sync::watch;
use tokio::time::{Instant, MissedTickBehavior};

use super::connection::InboundCommand;
use super::end::FlightEnd;
use super::flight::Flight;
use super::offboard::Setpoint;
use super::safety::{Hazard, Verdict};
use super::telemetry::TelemetryCache;
use crate::link::dialect::{MavCmd, MavResult, MavSeverity};
use crate::link::Mode;

impl Flight {
    /// Flies until the rules end the flight; returns how and why.
    pub(super) async fn control(
        &mut self,
        mut mode_changes: watch::Receiver<u32>,
    ) -> (FlightEnd, String) {
        let mut control =
            tokio::time::interval(self.scaled(Duration::from_secs_f32(self.cfg.env.dt_s)));
        control.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let mut safety = tokio::time::interval(self.scaled(Duration::from_millis(50)));
        safety.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let mut braking: Option<Hazard> = None;
        let mut last_pos: Option<Point3<f32>> = None;
        loop {
            let control_step = tokio::select! {
                _ = control.tick() => true,
                _ = safety.tick() => false,
                r = mode_changes.changed() => {
                    if r.is_err() {
                        return (FlightEnd::LinkLost, "link lost: receive task ended".into());
                    }
                    false
                }
                Some(cmd) = self.inbound.recv() => { self.inbound_command(cmd).await; continue; }
            };
            let t = self.tel();
            self.track(&t, &mut last_pos);
            if let (true, Some(e)) = (control_step, t.estimator) {
                self.log.estimator.observe(&e.value);
            }
            match self.monitor.check(Instant::now(), &t, &self.goal) {
                Verdict::End(o, why) => {
                    if o.may_command() {
                        self.hold();
                    } else {
                        // Let go at once, before anything else.
                        self.setpoint.send_replace(None);
                    }
                    return (o, why);
                }
                Verdict::Brake(h) => self.brake(h, &mut braking).await,
                Verdict::Go if braking.take().is_some() => {
                    self.pilot.get_mut().expect("pilot lock").resume();
                    let text = "navbridge: inputs back: resuming".into();
                    self.event(MavSeverity::MAV_SEVERITY_INFO, text).await;
                    // Resume on the next control step; keep holding till then.
                }
                Verdict::Go if control_step => self.step(&t, &mut braking).await,
                Verdict::Go => {}
            }
        }
    }

    /// Adds the distance since `last` to the path length.
    fn track(&mut self, t: &TelemetryCache, last: &mut Option<Point3<f32>>) {
        let Some(k) = t.kinematics else { return };
        let p = k.value.position;
        if p.iter().all(|v| v.is_finite()) {
            if let Some(q) = *last {
                self.log.path_length_m += (p - q).norm();
            }
            *last = Some(p);
        }
    }

    /// Zero velocity at the last heading.
    fn hold(&self) {
        self.setpoint
            .send_replace(Some(Setpoint::hold(self.last_yaw)));
    }

    /// Holds, and says why once per hazard.
    async fn brake(&mut self, h: Hazard, braking: &mut Option<Hazard>) {
        self.hold();
        if braking.as_ref() == Some(&h) {
            return;
        }
        let text = match &h {
            Hazard::StaleRanges => "navbridge: range data stale: braking".to_string(),
            Hazard::BadTelemetry(why) => format!("navbridge: bad telemetry ({why}): braking"),
        };
        self.event(MavSeverity::MAV_SEVERITY_WARNING, text).await;
        *braking = Some(h);
    }

    /// One controller step: the pilot's setpoint, or a brake if the
    /// observation cannot be built.
    async fn step(&mut self, t: &TelemetryCache, braking: &mut Option<Hazard>) {
        let decided = self
            .pilot
            .get_mut()
            .expect("pilot lock")
            .decide(t, &self.goal);
        match decided {
            Ok(sp) => {
                self.log.steps += 1;
                self.last_yaw = sp.yaw;
                self.setpoint.send_replace(Some(sp));
                if let Some(k) = t.kinematics {
                    self.log.trajectory.push(k.value.position);
                }
            }
            Err(e) => {
                self.hold();
                let text = format!("navbridge: bad observation ({e}): braking");
                self.event(MavSeverity::MAV_SEVERITY_WARNING, text).await;
                *braking = Some(Hazard::BadTelemetry(e.to_string()));
            }
        }
    }

    /// DO_REPOSITION moves the goal; every other command is unsupported.
    async fn inbound_command(&mut self, c: InboundCommand) {
        let command = c.args.command;
        let result = match self.reposition(&c) {
            Err(result) => result,
            Ok(goal) => {
                self.goal = goal;
                self.monitor.reset_progress();
                MavResult::MAV_RESULT_ACCEPTED
            }
        };
        self.conn.ack(c.from, command, result).await;
        if result == MavResult::MAV_RESULT_ACCEPTED {
            let g = self.goal;
            let text = format!(
                "navbridge: new goal N {:.0} E {:.0} alt {:.0}",
                g.x, g.y, g.z
            );
            self.event(MavSeverity::MAV_SEVERITY_INFO, text).await;
        }
    }

    /// The local goal a DO_REPOSITION asks for, or the result refusing it.
    fn reposition(&self, c: &InboundCommand) -> Result<Point3<f32>, MavResult> {
        if c.args.command != MavCmd::MAV_CMD_DO_REPOSITION {
            return Err(MavResult::MAV_RESULT_UNSUPPORTED);
        }
        let (Some(home), Some(flavour)) = (self.telemetry.borrow().home, self.log.flavour) else {
            return Err(MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
        };
        let [_, _, _, _, lat, lon, alt] = c.args.params;
        let alt = reposition_altitude(&c.args, alt, home[2], self.goal.z);
        let valid = lat.is_finite() && lon.is_finite() && alt.is_finite();
        if !(valid && lat.abs() <= 90.0 && lon.abs() <= 180.0) {
            return Err(MavResult::MAV_RESULT_DENIED);
        }
        let (n, e) = flavour.global_to_local(home, lat, lon);
        Ok(Point3::new(n as f32, e as f32, alt as f32))
    }

    /// Leaves the vehicle holding (or landing), unless someone else has it.
    pub(super) async fn finish(&mut self, outcome: &FlightEnd, why: &str) {
        let severity = if outcome.is_ok() {
            MavSeverity::MAV_SEVERITY_INFO
        } else {
            MavSeverity::MAV_SEVERITY_WARNING
        };
        if !outcome.may_command() {
            self.setpoint.send_replace(None);
            self.event(severity, format!("navbridge: {why}")).await;
            return;
        }
        self.event(severity, format!("navbridge: {why}")).await;
        let Some(flavour) = self.log.flavour else {
            return;
        };
        if self.log.engaged_at.is_none() {
            self.setpoint.send_replace(None);
            return;
        }
        let left = if *outcome == FlightEnd::SUCCESS && self.cfg.land {
            self.action.land().await
        } else {
            self.action.set_mode(flavour, Mode::Hold).await
        };
        if let Err(e) = left {
            tracing::warn!("{e}");
        }
        self.setpoint.send_replace(None);
    }
}

/// DO_REPOSITION's altitude above home, m: COMMAND_LONG's param7 is AMSL
/// (as PX4's navigator reads it, `src/modules/navigator/navigator_main.cpp`),
/// so is COMMAND_INT's z in MAV_FRAME_GLOBAL(_INT); the relative frames are
/// above home already. NaN keeps the goal's altitude (common.xml: "NaN to
/// use the current altitude").
pub(super) fn reposition_altitude(
    args: &crate::link::CommandArgs,
    alt: f64,
    home_amsl: f64,
    goal_alt: f32,
) -> f64 {
    if alt.is_nan() {
        f64::from(goal_alt)
    } else if args.frame.is_none() || args.is_amsl() {
        alt - home_amsl
    } else {
        alt
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reposition_altitude_is_amsl_in_command_long_and_global_frames() {
        use crate::link::dialect::{self, MavCmd, MavFrame};
        use crate::link::CommandArgs;
        let long = CommandArgs::from_long(&dialect::COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_DO_REPOSITION,
            ..Default::default()
        });
        assert_eq!(reposition_altitude(&long, 498.0, 488.0, 5.0), 10.0);
        assert_eq!(reposition_altitude(&long, f64::NAN, 488.0, 5.0), 5.0);
        let int = |frame| {
            CommandArgs::from_int(&dialect::COMMAND_INT_DATA {
                command: MavCmd::MAV_CMD_DO_REPOSITION,
                frame,
                ..Default::default()
            })
        };
        assert_eq!(
            reposition_altitude(&int(MavFrame::MAV_FRAME_GLOBAL), 498.0, 488.0, 5.0),
            10.0
        );
        assert_eq!(
            reposition_altitude(
                &int(MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT),
                12.0,
                488.0,
                5.0
            ),
            12.0
        );
    }
}
