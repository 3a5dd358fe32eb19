//! The SITL's side of the MAVLink mission protocol
//! (<https://mavlink.io/en/services/mission.html>): upload (MISSION_COUNT →
//! MISSION_REQUEST_INT per item → MISSION_ITEM_INT → MISSION_ACK), download
//! (MISSION_REQUEST_LIST → MISSION_COUNT → MISSION_REQUEST_INT → MISSION_ITEM_INT
//! → MISSION_ACK), MISSION_CLEAR_ALL, MISSION_SET_CURRENT (and
//! MAV_CMD_DO_SET_MISSION_CURRENT), and MISSION_CURRENT once per second.
//! Items are stored as they came (the bridge, not the SITL, flies them).
//! Pure state and simulated time, like [`super::autopilot`]: it returns the
//! replies, the runner sends them.

use crate::link::dialect::{self, MavMissionResult, MavMissionType, MissionState};
use crate::link::{Msg, SysComp};

/// Seconds (simulated) before an unanswered item request is sent again.
const RETRY_S: f64 = 0.5;
/// Requests sent for one item before the upload is abandoned.
const MAX_TRIES: u32 = 8;

/// An upload in progress.
#[derive(Debug, Clone)]
struct Upload {
    from: SysComp,
    count: u16,
    items: Vec<dialect::MISSION_ITEM_INT_DATA>,
    asked_at: f64,
    tries: u32,
}

/// The stored mission and the transfer in progress.
#[derive(Debug, Clone, Default)]
pub struct MissionStore {
    items: Vec<dialect::MISSION_ITEM_INT_DATA>,
    current: u16,
    upload: Option<Upload>,
    /// Bumped on every change (MISSION_ACK / MISSION_COUNT's opaque id).
    id: u32,
    last_current_s: f64,
}

impl MissionStore {
    /// The stored items.
    pub fn items(&self) -> &[dialect::MISSION_ITEM_INT_DATA] {
        &self.items
    }

    /// The current item.
    pub fn current(&self) -> u16 {
        self.current
    }

    /// Whether `msg` belongs to the mission protocol (the deprecated
    /// MISSION_REQUEST and MISSION_SET_CURRENT are still sent by older GCSs).
    #[allow(deprecated)]
    pub fn handles(msg: &Msg) -> bool {
        matches!(
            msg,
            Msg::MISSION_COUNT(_)
                | Msg::MISSION_ITEM_INT(_)
                | Msg::MISSION_REQUEST_LIST(_)
                | Msg::MISSION_REQUEST_INT(_)
                | Msg::MISSION_REQUEST(_)
                | Msg::MISSION_CLEAR_ALL(_)
                | Msg::MISSION_SET_CURRENT(_)
                | Msg::MISSION_ACK(_)
        )
    }

    /// Answers `msg` from `from` at sim time `now`; the replies go to `out`.
    #[allow(deprecated)]
    pub fn handle(&mut self, from: SysComp, msg: &Msg, now: f64, out: &mut Vec<Msg>) {
        match msg {
            Msg::MISSION_COUNT(c) => self.on_count(from, c, now, out),
            Msg::MISSION_ITEM_INT(i) => self.on_item(from, i, now, out),
            Msg::MISSION_REQUEST_LIST(r) => {
                let count = if r.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION {
                    self.items.len() as u16
                } else {
                    0
                };
                out.push(Msg::MISSION_COUNT(dialect::MISSION_COUNT_DATA {
                    count,
                    target_system: from.system,
                    target_component: from.component,
                    mission_type: r.mission_type,
                    opaque_id: self.id,
                }));
            }
            Msg::MISSION_REQUEST_INT(r) => self.send_item(from, r.seq, r.mission_type, out),
            Msg::MISSION_REQUEST(r) => self.send_item(from, r.seq, r.mission_type, out),
            Msg::MISSION_CLEAR_ALL(c) => {
                if c.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION
                    || c.mission_type == MavMissionType::MAV_MISSION_TYPE_ALL
                {
                    self.items.clear();
                    self.current = 0;
                    self.upload = None;
                    self.id = self.id.wrapping_add(1);
                }
                out.push(ack(
                    from,
                    MavMissionResult::MAV_MISSION_ACCEPTED,
                    c.mission_type,
                    self.id,
                ));
            }
            Msg::MISSION_SET_CURRENT(s) => {
                // Spec: an invalid sequence is answered with STATUSTEXT only;
                // the MISSION_CURRENT that follows shows the unchanged item.
                self.set_current(s.seq);
                out.push(self.current_msg());
            }
            _ => {}
        }
    }

    /// MAV_CMD_DO_SET_MISSION_CURRENT / MISSION_SET_CURRENT: whether `seq` exists.
    pub fn set_current(&mut self, seq: u16) -> bool {
        let ok = usize::from(seq) < self.items.len();
        if ok {
            self.current = seq;
        }
        ok
    }

    /// Per tick: re-requests a lost item, MISSION_CURRENT once per second.
    pub fn tick(&mut self, now: f64, out: &mut Vec<Msg>) {
        if let Some(u) = &mut self.upload {
            if now - u.asked_at > RETRY_S {
                if u.tries >= MAX_TRIES {
                    let from = u.from;
                    self.upload = None;
                    out.push(ack(
                        from,
                        MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
                        MavMissionType::MAV_MISSION_TYPE_MISSION,
                        self.id,
                    ));
                } else {
                    u.tries += 1;
                    u.asked_at = now;
                    out.push(request(u.from, u.items.len() as u16));
                }
            }
        }
        if now - self.last_current_s >= 1.0 {
            self.last_current_s = now;
            out.push(self.current_msg());
        }
    }

    fn current_msg(&self) -> Msg {
        Msg::MISSION_CURRENT(dialect::MISSION_CURRENT_DATA {
            seq: self.current,
            total: self.items.len() as u16,
            mission_state: if self.items.is_empty() {
                MissionState::MISSION_STATE_NO_MISSION
            } else {
                MissionState::MISSION_STATE_NOT_STARTED
            },
            mission_mode: 0,
            mission_id: self.id,
            fence_id: 0,
            rally_points_id: 0,
        })
    }

    fn on_count(
        &mut self,
        from: SysComp,
        c: &dialect::MISSION_COUNT_DATA,
        now: f64,
        out: &mut Vec<Msg>,
    ) {
        if c.mission_type != MavMissionType::MAV_MISSION_TYPE_MISSION {
            // No fences or rally points: an empty one is fine, others are not.
            let r = if c.count == 0 {
                MavMissionResult::MAV_MISSION_ACCEPTED
            } else {
                MavMissionResult::MAV_MISSION_UNSUPPORTED
            };
            out.push(ack(from, r, c.mission_type, self.id));
            return;
        }
        if c.count == 0 {
            self.items.clear();
            self.current = 0;
            self.id = self.id.wrapping_add(1);
            out.push(ack(
                from,
                MavMissionResult::MAV_MISSION_ACCEPTED,
                c.mission_type,
                self.id,
            ));
            return;
        }
        self.upload = Some(Upload {
            from,
            count: c.count,
            items: Vec::with_capacity(usize::from(c.count)),
            asked_at: now,
            tries: 1,
        });
        out.push(request(from, 0));
    }

    fn on_item(
        &mut self,
        from: SysComp,
        i: &dialect::MISSION_ITEM_INT_DATA,
        now: f64,
        out: &mut Vec<Msg>,
    ) {
        let Some(u) = &mut self.upload else { return };
        if u.from != from || i.mission_type != MavMissionType::MAV_MISSION_TYPE_MISSION {
            return;
        }
        let expected = u.items.len() as u16;
        if i.seq != expected {
            // A duplicate or one out of order: ask again for the one we need.
            out.push(request(from, expected));
            return;
        }
        u.items.push(i.clone());
        u.asked_at = now;
        u.tries = 1;
        if u.items.len() < usize::from(u.count) {
            out.push(request(from, expected + 1));
            return;
        }
        let done = self.upload.take().expect("upload in progress");
        self.items = done.items;
        self.current = 0;
        self.id = self.id.wrapping_add(1);
        out.push(ack(
            from,
            MavMissionResult::MAV_MISSION_ACCEPTED,
            MavMissionType::MAV_MISSION_TYPE_MISSION,
            self.id,
        ));
    }

    fn send_item(&self, to: SysComp, seq: u16, kind: MavMissionType, out: &mut Vec<Msg>) {
        match self.items.get(usize::from(seq)) {
            Some(item) if kind == MavMissionType::MAV_MISSION_TYPE_MISSION => {
                let mut item = item.clone();
                item.target_system = to.system;
                item.target_component = to.component;
                item.current = u8::from(seq == self.current);
                out.push(Msg::MISSION_ITEM_INT(item));
            }
            _ => out.push(ack(
                to,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
                kind,
                self.id,
            )),
        }
    }
}

fn request(to: SysComp, seq: u16) -> Msg {
    Msg::MISSION_REQUEST_INT(dialect::MISSION_REQUEST_INT_DATA {
        seq,
        target_system: to.system,
        target_component: to.component,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    })
}

fn ack(to: SysComp, result: MavMissionResult, kind: MavMissionType, id: u32) -> Msg {
    Msg::MISSION_ACK(dialect::MISSION_ACK_DATA {
        target_system: to.system,
        target_component: to.component,
        mavtype: result,
        mission_type: kind,
        opaque_id: id,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::dialect::{MavCmd, MavFrame};

    const GCS: SysComp = SysComp::new(255, 190);

    fn item(seq: u16) -> dialect::MISSION_ITEM_INT_DATA {
        dialect::MISSION_ITEM_INT_DATA {
            param1: 0.0,
            param2: 0.0,
            param3: 0.0,
            param4: f32::NAN,
            x: 473_977_420 + i32::from(seq),
            y: 85_455_940,
            z: 10.0,
            seq,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            current: 0,
            autocontinue: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }
    }

    fn count(n: u16) -> Msg {
        Msg::MISSION_COUNT(dialect::MISSION_COUNT_DATA {
            count: n,
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        })
    }

    #[test]
    fn upload_with_a_lost_item_then_download_and_clear() {
        let mut s = MissionStore::default();
        let mut out = Vec::new();
        s.handle(GCS, &count(3), 0.0, &mut out);
        assert!(
            matches!(out.pop(), Some(Msg::MISSION_REQUEST_INT(r)) if r.seq == 0 && r.target_system == 255)
        );
        s.handle(GCS, &Msg::MISSION_ITEM_INT(item(0)), 0.1, &mut out);
        assert!(matches!(out.pop(), Some(Msg::MISSION_REQUEST_INT(r)) if r.seq == 1));
        // Item 1 is lost: the request is repeated after RETRY_S.
        s.tick(0.3, &mut out);
        assert!(!out.iter().any(|m| matches!(m, Msg::MISSION_REQUEST_INT(_))));
        out.clear();
        s.tick(0.7, &mut out);
        assert!(out
            .iter()
            .any(|m| matches!(m, Msg::MISSION_REQUEST_INT(r) if r.seq == 1)));
        out.clear();
        // Out of order: asked again for 1.
        s.handle(GCS, &Msg::MISSION_ITEM_INT(item(2)), 0.8, &mut out);
        assert!(matches!(out.pop(), Some(Msg::MISSION_REQUEST_INT(r)) if r.seq == 1));
        s.handle(GCS, &Msg::MISSION_ITEM_INT(item(1)), 0.9, &mut out);
        s.handle(GCS, &Msg::MISSION_ITEM_INT(item(2)), 1.0, &mut out);
        assert!(
            matches!(out.pop(), Some(Msg::MISSION_ACK(a)) if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED)
        );
        assert_eq!(s.items().len(), 3);
        let list = Msg::MISSION_REQUEST_LIST(dialect::MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        });
        s.handle(GCS, &list, 2.0, &mut out);
        assert!(matches!(out.pop(), Some(Msg::MISSION_COUNT(c)) if c.count == 3));
        let req = |seq| {
            Msg::MISSION_REQUEST_INT(dialect::MISSION_REQUEST_INT_DATA {
                seq,
                target_system: 1,
                target_component: 1,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            })
        };
        s.handle(GCS, &req(2), 2.1, &mut out);
        assert!(
            matches!(out.pop(), Some(Msg::MISSION_ITEM_INT(i)) if i.seq == 2 && i.x == 473_977_422 && i.target_system == 255)
        );
        s.handle(GCS, &req(7), 2.1, &mut out);
        assert!(
            matches!(out.pop(), Some(Msg::MISSION_ACK(a)) if a.mavtype == MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)
        );
        assert!(s.set_current(2) && !s.set_current(3));
        assert_eq!(s.current(), 2);
        let clear = Msg::MISSION_CLEAR_ALL(dialect::MISSION_CLEAR_ALL_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        });
        s.handle(GCS, &clear, 3.0, &mut out);
        assert!(s.items().is_empty() && s.current() == 0);
    }
}
