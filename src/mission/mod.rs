//! Missions: the plan a ground station makes (QGroundControl `.plan` JSON,
//! the `QGC WPL 110` text format, or the items downloaded over the MAVLink
//! mission protocol) turned into the few steps the bridge flies: take off,
//! fly to waypoints (holding at each for its loiter time), and land or
//! return home at the end. Each parser reads its format into [`RawItem`]s
//! (the fields of MISSION_ITEM_INT) and one rule, [`Step::from_raw`], says
//! what an item means, so the three sources agree. Errors name the file,
//! line, item and field (exit code 2). docs/missions.md has the frame
//! mapping and the choices made where the formats are silent.

pub mod plan;
pub mod wire;
pub mod wpl;

use std::path::Path;

use nalgebra::Point3;

use crate::error::InputError;
use crate::link::Flavour;

/// MAV_CMD_NAV_WAYPOINT.
pub const CMD_WAYPOINT: u16 = 16;
/// MAV_CMD_NAV_LOITER_TIME.
pub const CMD_LOITER_TIME: u16 = 19;
/// MAV_CMD_NAV_RETURN_TO_LAUNCH.
pub const CMD_RTL: u16 = 20;
/// MAV_CMD_NAV_LAND.
pub const CMD_LAND: u16 = 21;
/// MAV_CMD_NAV_TAKEOFF.
pub const CMD_TAKEOFF: u16 = 22;
/// MAV_CMD_DO_CHANGE_SPEED: accepted and ignored (the policy flies at its own speed).
pub const CMD_CHANGE_SPEED: u16 = 178;

/// MAV_FRAME_GLOBAL: altitude above mean sea level.
pub const FRAME_GLOBAL: u8 = 0;
/// MAV_FRAME_MISSION: no position (commands such as RTL).
pub const FRAME_MISSION: u8 = 2;
/// MAV_FRAME_GLOBAL_RELATIVE_ALT: altitude above home.
pub const FRAME_GLOBAL_RELATIVE_ALT: u8 = 3;
/// MAV_FRAME_GLOBAL_INT.
pub const FRAME_GLOBAL_INT: u8 = 5;
/// MAV_FRAME_GLOBAL_RELATIVE_ALT_INT.
pub const FRAME_GLOBAL_RELATIVE_ALT_INT: u8 = 6;

/// Whether MAV_FRAME `frame` carries latitude and longitude.
pub fn is_global_frame(frame: u8) -> bool {
    matches!(
        frame,
        FRAME_GLOBAL | FRAME_GLOBAL_RELATIVE_ALT | FRAME_GLOBAL_INT | FRAME_GLOBAL_RELATIVE_ALT_INT
    )
}

/// One mission item as every source carries it (MISSION_ITEM_INT's fields,
/// with latitude and longitude in degrees).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawItem {
    /// Sequence number in its source.
    pub seq: u16,
    /// MAV_FRAME.
    pub frame: u8,
    /// MAV_CMD.
    pub command: u16,
    /// param1..4, latitude (deg), longitude (deg), altitude (m); NaN: unset.
    pub params: [f64; 7],
}

/// Where an item came from, for error messages.
#[derive(Debug, Clone)]
pub struct Locator {
    /// The file, or the link it was downloaded over.
    pub source: String,
    /// Line in the file (1-based), if it came from one.
    pub line: Option<usize>,
}

impl Locator {
    /// The error for `field` of item `seq` here.
    pub fn error(&self, seq: u16, field: &str, why: impl std::fmt::Display) -> InputError {
        let line = self.line.map_or(String::new(), |l| format!("line {l}: "));
        InputError::Parse {
            path: self.source.clone().into(),
            message: format!("{line}item {seq}, field {field}: {why}"),
        }
    }
}

/// Altitude of a waypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Altitude {
    /// Metres above home.
    AboveHome(f32),
    /// Metres above mean sea level.
    Amsl(f32),
}

/// A global position of an item.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Position {
    /// Latitude, deg.
    pub lat: f64,
    /// Longitude, deg.
    pub lon: f64,
    /// Altitude.
    pub alt: Altitude,
}

impl Position {
    /// In the vehicle's local frame (north, east from home; altitude above
    /// home) given home (lat, lon deg, altitude AMSL m), as `flavour`
    /// projects.
    pub fn local(&self, flavour: Flavour, home: [f64; 3]) -> Point3<f32> {
        let (n, e) = flavour.global_to_local(home, self.lat, self.lon);
        let alt = match self.alt {
            Altitude::AboveHome(a) => a,
            Altitude::Amsl(a) => a - home[2] as f32,
        };
        Point3::new(n as f32, e as f32, alt)
    }
}

/// What one item asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    /// Arm and climb to this many metres above home.
    Takeoff {
        /// Altitude above home, m (an AMSL item is converted when flown).
        alt: Altitude,
    },
    /// Fly there, then hold for `hold_s` seconds.
    Waypoint {
        /// Where.
        at: Position,
        /// Seconds to hold on arrival (loiter time; 0 for none).
        hold_s: f32,
    },
    /// Land: where the vehicle is (`None`) or after flying to `at`.
    Land {
        /// Where, if the item gives a position.
        at: Option<Position>,
    },
    /// Fly home at the current altitude with the controller, then land.
    ReturnHome,
}

/// One step and the item it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Item {
    /// The source item's sequence number (what MISSION_CURRENT and
    /// MISSION_ITEM_REACHED report).
    pub seq: u16,
    /// What it asks for.
    pub step: Step,
}

/// A checked mission.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mission {
    /// The steps in order (ignored items are not here).
    pub items: Vec<Item>,
    /// How many items the source had (MISSION_CURRENT's total).
    pub total: u16,
}

impl Step {
    /// What `raw` means, or `Ok(None)` for an item that is accepted and
    /// ignored (DO_CHANGE_SPEED). Errors name the item and field.
    pub fn from_raw(raw: &RawItem, at: &Locator) -> Result<Option<Step>, InputError> {
        let p = raw.params;
        let position = |required: bool| -> Result<Option<Position>, InputError> {
            let (lat, lon, alt) = (p[4], p[5], p[6]);
            if !required && (lat.is_nan() || lon.is_nan() || (lat == 0.0 && lon == 0.0)) {
                return Ok(None);
            }
            if !(lat.is_finite() && lat.abs() <= 90.0) {
                return Err(at.error(raw.seq, "latitude", format!("{lat} is not within ±90°")));
            }
            if !(lon.is_finite() && lon.abs() <= 180.0) {
                return Err(at.error(raw.seq, "longitude", format!("{lon} is not within ±180°")));
            }
            let alt = altitude(raw, at, alt)?;
            Ok(Some(Position { lat, lon, alt }))
        };
        let step = match raw.command {
            CMD_TAKEOFF => Step::Takeoff {
                alt: altitude(raw, at, p[6])?,
            },
            CMD_WAYPOINT | CMD_LOITER_TIME => {
                let hold_s = if p[0].is_nan() { 0.0 } else { p[0] };
                if !(hold_s.is_finite() && (0.0..=3600.0).contains(&hold_s)) {
                    return Err(at.error(
                        raw.seq,
                        "param1 (hold time)",
                        format!("{hold_s} s is not within [0, 3600]"),
                    ));
                }
                let at_pos = position(true)?.expect("required");
                Step::Waypoint {
                    at: at_pos,
                    hold_s: hold_s as f32,
                }
            }
            CMD_LAND => Step::Land {
                at: position(false)?,
            },
            CMD_RTL => Step::ReturnHome,
            CMD_CHANGE_SPEED => return Ok(None),
            other => {
                return Err(at.error(
                    raw.seq,
                    "command",
                    format!(
                        "MAV_CMD {other} is not supported (takeoff 22, waypoint 16, loiter time 19, land 21, return to launch 20, change speed 178)"
                    ),
                ))
            }
        };
        Ok(Some(step))
    }
}

/// The altitude `alt` of `raw` in its frame.
fn altitude(raw: &RawItem, at: &Locator, alt: f64) -> Result<Altitude, InputError> {
    if !(alt.is_finite() && (-500.0..=10_000.0).contains(&alt)) {
        return Err(at.error(
            raw.seq,
            "altitude",
            format!("{alt} m is not a finite altitude"),
        ));
    }
    match raw.frame {
        FRAME_GLOBAL_RELATIVE_ALT | FRAME_GLOBAL_RELATIVE_ALT_INT => {
            Ok(Altitude::AboveHome(alt as f32))
        }
        FRAME_GLOBAL | FRAME_GLOBAL_INT => Ok(Altitude::Amsl(alt as f32)),
        FRAME_MISSION if raw.command == CMD_RTL => Ok(Altitude::AboveHome(0.0)),
        other => Err(at.error(
            raw.seq,
            "frame",
            format!("MAV_FRAME {other} is not supported (0, 3, 5 or 6: global, altitude AMSL or above home)"),
        )),
    }
}

impl Mission {
    /// The mission of `raw` items, each located by `locate` for errors.
    /// A mission needs at least one waypoint or land step; a takeoff may
    /// only come first.
    pub fn from_raw(raw: &[(RawItem, Locator)], source: &str) -> Result<Mission, InputError> {
        let mut items = Vec::new();
        for (r, at) in raw {
            if r.command == CMD_RTL {
                // RTL carries no position: its frame does not matter.
                items.push(Item {
                    seq: r.seq,
                    step: Step::ReturnHome,
                });
                continue;
            }
            if let Some(step) = Step::from_raw(r, at)? {
                if matches!(step, Step::Takeoff { .. }) && !items.is_empty() {
                    return Err(at.error(
                        r.seq,
                        "command",
                        "a takeoff must be the first step of the mission",
                    ));
                }
                items.push(Item { seq: r.seq, step });
            }
        }
        let flies = items.iter().any(|i| {
            matches!(
                i.step,
                Step::Waypoint { .. } | Step::Land { .. } | Step::ReturnHome
            )
        });
        if !flies {
            return Err(InputError::Parse {
                path: source.into(),
                message: "the mission has no waypoint, land or return-to-launch item".into(),
            });
        }
        let total = u16::try_from(raw.len()).map_err(|_| InputError::Parse {
            path: source.into(),
            message: format!("{} items: at most 65535", raw.len()),
        })?;
        Ok(Mission { items, total })
    }

    /// Reads a mission file: `QGC WPL 110` text if it starts so, else a
    /// QGroundControl `.plan` JSON document.
    pub fn load(path: &Path) -> Result<Mission, InputError> {
        let text = std::fs::read_to_string(path).map_err(|source| InputError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let name = path.display().to_string();
        if text.trim_start().starts_with("QGC WPL") {
            wpl::parse(&text, &name)
        } else {
            plan::parse(&text, &name)
        }
    }

    /// The take-off altitude above home, if the mission starts with a takeoff.
    pub fn takeoff_alt(&self, home_amsl: f64) -> Option<f32> {
        match self.items.first()?.step {
            Step::Takeoff {
                alt: Altitude::AboveHome(a),
            } => Some(a),
            Step::Takeoff {
                alt: Altitude::Amsl(a),
            } => Some(a - home_amsl as f32),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn raw(seq: u16, frame: u8, command: u16, params: [f64; 7]) -> (RawItem, Locator) {
        (
            RawItem {
                seq,
                frame,
                command,
                params,
            },
            Locator {
                source: "t".into(),
                line: Some(seq as usize + 2),
            },
        )
    }

    const NAN: f64 = f64::NAN;

    #[test]
    fn steps_from_items() {
        let m = Mission::from_raw(
            &[
                raw(0, 3, CMD_TAKEOFF, [0.0, 0.0, 0.0, NAN, 0.0, 0.0, 10.0]),
                raw(1, 3, CMD_WAYPOINT, [4.0, 0.0, 0.0, NAN, 47.4, 8.5, 12.0]),
                raw(2, 2, CMD_CHANGE_SPEED, [1.0, 5.0, -1.0, 0.0, 0.0, 0.0, 0.0]),
                raw(3, 0, CMD_WAYPOINT, [0.0, 0.0, 0.0, NAN, 47.4, 8.5, 500.0]),
                raw(4, 2, CMD_RTL, [0.0; 7]),
            ],
            "t",
        )
        .unwrap();
        assert_eq!(m.total, 5);
        assert_eq!(m.items.len(), 4);
        assert_eq!(m.takeoff_alt(488.0), Some(10.0));
        assert!(matches!(m.items[1].step, Step::Waypoint { hold_s, .. } if hold_s == 4.0));
        let Step::Waypoint { at, .. } = m.items[2].step else {
            panic!()
        };
        assert_eq!(at.local(Flavour::Px4, [47.4, 8.5, 488.0]).z, 12.0);
        assert_eq!(
            m.items[3],
            Item {
                seq: 4,
                step: Step::ReturnHome
            }
        );
    }

    #[test]
    fn bad_items_name_line_item_and_field() {
        let cases = [
            (raw(1, 3, 84, [0.0; 7]), "line 3: item 1, field command"),
            (
                raw(1, 3, CMD_WAYPOINT, [0.0, 0.0, 0.0, 0.0, 91.0, 8.0, 5.0]),
                "field latitude",
            ),
            (
                raw(1, 3, CMD_WAYPOINT, [0.0, 0.0, 0.0, 0.0, 47.0, 8.0, NAN]),
                "field altitude",
            ),
            (
                raw(1, 1, CMD_WAYPOINT, [0.0, 0.0, 0.0, 0.0, 47.0, 8.0, 5.0]),
                "field frame",
            ),
            (
                raw(1, 3, CMD_WAYPOINT, [-1.0, 0.0, 0.0, 0.0, 47.0, 8.0, 5.0]),
                "field param1 (hold time)",
            ),
        ];
        for (item, want) in cases {
            let e = Mission::from_raw(&[item], "t").unwrap_err().to_string();
            assert!(e.contains(want), "{e} should contain {want}");
        }
        let late_takeoff = Mission::from_raw(
            &[
                raw(0, 3, CMD_WAYPOINT, [0.0, 0.0, 0.0, 0.0, 47.0, 8.0, 5.0]),
                raw(1, 3, CMD_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0]),
            ],
            "t",
        );
        assert!(late_takeoff.unwrap_err().to_string().contains("first step"));
        let only_takeoff = Mission::from_raw(
            &[raw(0, 3, CMD_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0])],
            "t",
        );
        assert!(only_takeoff
            .unwrap_err()
            .to_string()
            .contains("no waypoint"));
    }
}
