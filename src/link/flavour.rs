//! The two autopilot flavours and their flight modes, each in the
//! autopilot's own `custom_mode` encoding.

use super::dialect::{MavAutopilot, MavModeFlag};

/// Which autopilot is on the other end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flavour {
    /// PX4: main/sub modes, OFFBOARD needs a live setpoint stream.
    Px4,
    /// ArduPilot copter: mode numbers, GUIDED takes velocity commands.
    ArduPilot,
}

/// The flight modes the bridge and the SITL care about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Pilot-flown position/altitude hold (PX4 POSCTL, ArduCopter LOITER is [`Mode::Hold`]).
    Manual,
    /// Hold position (PX4 AUTO.LOITER, ArduCopter LOITER).
    Hold,
    /// Taking off (PX4 AUTO.TAKEOFF; ArduCopter takes off in GUIDED).
    Takeoff,
    /// Landing (PX4 AUTO.LAND, ArduCopter LAND).
    Land,
    /// Return to launch.
    Rtl,
    /// The companion computer flies: PX4 OFFBOARD, ArduCopter GUIDED.
    External,
    /// Something else, with its raw custom mode.
    Other(u32),
}

// PX4 main modes and AUTO sub modes (px4_custom_mode.h).
const PX4_MAIN_MANUAL: u32 = 1;
const PX4_MAIN_POSCTL: u32 = 3;
const PX4_MAIN_AUTO: u32 = 4;
const PX4_MAIN_OFFBOARD: u32 = 6;
const PX4_AUTO_TAKEOFF: u32 = 2;
const PX4_AUTO_LOITER: u32 = 3;
const PX4_AUTO_RTL: u32 = 5;
const PX4_AUTO_LAND: u32 = 6;

// ArduCopter mode numbers.
const AC_STABILIZE: u32 = 0;
const AC_AUTO: u32 = 3;
const AC_GUIDED: u32 = 4;
const AC_LOITER: u32 = 5;
const AC_RTL: u32 = 6;
const AC_LAND: u32 = 9;

fn px4(main: u32, sub: u32) -> u32 {
    (main << 16) | (sub << 24)
}

impl Flavour {
    /// From HEARTBEAT.autopilot, if it is one we know.
    pub fn from_autopilot(a: MavAutopilot) -> Option<Flavour> {
        match a {
            MavAutopilot::MAV_AUTOPILOT_PX4 => Some(Flavour::Px4),
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Some(Flavour::ArduPilot),
            _ => None,
        }
    }

    /// The HEARTBEAT.autopilot value of this flavour.
    pub fn autopilot(self) -> MavAutopilot {
        match self {
            Flavour::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
            Flavour::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        }
    }

    /// `mode` as this autopilot's custom_mode.
    pub fn encode(self, mode: Mode) -> u32 {
        match (self, mode) {
            (_, Mode::Other(raw)) => raw,
            (Flavour::Px4, Mode::Manual) => px4(PX4_MAIN_POSCTL, 0),
            (Flavour::Px4, Mode::Hold) => px4(PX4_MAIN_AUTO, PX4_AUTO_LOITER),
            (Flavour::Px4, Mode::Takeoff) => px4(PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF),
            (Flavour::Px4, Mode::Land) => px4(PX4_MAIN_AUTO, PX4_AUTO_LAND),
            (Flavour::Px4, Mode::Rtl) => px4(PX4_MAIN_AUTO, PX4_AUTO_RTL),
            (Flavour::Px4, Mode::External) => px4(PX4_MAIN_OFFBOARD, 0),
            (Flavour::ArduPilot, Mode::Manual) => AC_STABILIZE,
            (Flavour::ArduPilot, Mode::Hold) => AC_LOITER,
            (Flavour::ArduPilot, Mode::Takeoff) => AC_GUIDED,
            (Flavour::ArduPilot, Mode::Land) => AC_LAND,
            (Flavour::ArduPilot, Mode::Rtl) => AC_RTL,
            (Flavour::ArduPilot, Mode::External) => AC_GUIDED,
        }
    }

    /// A custom_mode as a [`Mode`].
    pub fn decode(self, custom_mode: u32) -> Mode {
        match self {
            Flavour::Px4 => {
                let main = (custom_mode >> 16) & 0xFF;
                let sub = (custom_mode >> 24) & 0xFF;
                match (main, sub) {
                    (PX4_MAIN_OFFBOARD, _) => Mode::External,
                    (PX4_MAIN_AUTO, PX4_AUTO_LOITER) => Mode::Hold,
                    (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF) => Mode::Takeoff,
                    (PX4_MAIN_AUTO, PX4_AUTO_LAND) => Mode::Land,
                    (PX4_MAIN_AUTO, PX4_AUTO_RTL) => Mode::Rtl,
                    (PX4_MAIN_POSCTL, _) | (PX4_MAIN_MANUAL, _) => Mode::Manual,
                    _ => Mode::Other(custom_mode),
                }
            }
            Flavour::ArduPilot => match custom_mode {
                AC_GUIDED => Mode::External,
                AC_LOITER => Mode::Hold,
                AC_LAND => Mode::Land,
                AC_RTL => Mode::Rtl,
                AC_STABILIZE => Mode::Manual,
                AC_AUTO => Mode::Other(AC_AUTO),
                other => Mode::Other(other),
            },
        }
    }

    /// The custom mode named by MAV_CMD_DO_SET_MODE's params 2 and 3
    /// (PX4: main and sub mode; ArduPilot: the mode number).
    pub fn custom_mode_from_params(self, p2: f32, p3: f32) -> u32 {
        match self {
            Flavour::Px4 => px4(p2 as u32, p3 as u32),
            Flavour::ArduPilot => p2 as u32,
        }
    }

    /// Params 2 and 3 of MAV_CMD_DO_SET_MODE for `mode`.
    pub fn set_mode_params(self, mode: Mode) -> (f32, f32) {
        let c = self.encode(mode);
        match self {
            Flavour::Px4 => (((c >> 16) & 0xFF) as f32, ((c >> 24) & 0xFF) as f32),
            Flavour::ArduPilot => (c as f32, 0.0),
        }
    }

    /// The name the autopilot's ground stations show for `mode`.
    pub fn mode_name(self, mode: Mode) -> String {
        match (self, mode) {
            (Flavour::Px4, Mode::External) => "OFFBOARD".into(),
            (Flavour::ArduPilot, Mode::External) => "GUIDED".into(),
            (Flavour::Px4, Mode::Hold) => "HOLD".into(),
            (Flavour::ArduPilot, Mode::Hold) => "LOITER".into(),
            (_, Mode::Other(raw)) => format!("custom mode {raw:#x}"),
            (_, m) => format!("{m:?}").to_uppercase(),
        }
    }
}

/// Whether HEARTBEAT.base_mode says armed.
pub fn is_armed(base_mode: MavModeFlag) -> bool {
    base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_round_trip_in_both_encodings() {
        for f in [Flavour::Px4, Flavour::ArduPilot] {
            for m in [
                Mode::Hold,
                Mode::Land,
                Mode::Rtl,
                Mode::External,
                Mode::Manual,
            ] {
                assert_eq!(f.decode(f.encode(m)), m, "{f:?} {m:?}");
                let (p2, p3) = f.set_mode_params(m);
                assert_eq!(f.custom_mode_from_params(p2, p3), f.encode(m));
            }
        }
        // PX4 OFFBOARD is main mode 6 in bits 16..24.
        assert_eq!(Flavour::Px4.encode(Mode::External), 6 << 16);
        assert_eq!(Flavour::ArduPilot.encode(Mode::External), 4);
    }
}
