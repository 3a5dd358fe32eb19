//! Commands on the wire, shared by the bridge and the SITL: who is who
//! ([`SysComp`]), what a COMMAND_LONG or COMMAND_INT asks for, unpacked by
//! one rule ([`CommandArgs`]), and the one COMMAND_ACK builder ([`ack`]).

use super::dialect::{self, MavCmd, MavFrame, MavResult};
use super::Msg;

/// A MAVLink endpoint: system and component id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SysComp {
    /// System id.
    pub system: u8,
    /// Component id.
    pub component: u8,
}

impl SysComp {
    /// `system`, `component`.
    pub const fn new(system: u8, component: u8) -> Self {
        SysComp { system, component }
    }

    /// The sender of a frame. The wire carries one byte per id, so the
    /// header's wider `system_id` always fits.
    pub fn sender(header: &mavlink::MavHeader) -> Self {
        SysComp {
            system: header.system_id.min(255) as u8,
            component: header.component_id,
        }
    }

    /// Whether a message with these target ids is for us (0 is a broadcast).
    pub fn is_targeted_by(self, system: u8, component: u8) -> bool {
        (system == 0 || system == self.system) && (component == 0 || component == self.component)
    }
}

/// A command as the receiver sees it, whichever message carried it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandArgs {
    /// What is asked for.
    pub command: MavCmd,
    /// Params 1..7. For COMMAND_INT, x and y (params 5 and 6) are decoded
    /// as MAVLink defines them: degrees × 1e7 in a global frame, metres ×
    /// 1e4 in a local one, the bare integer in MAV_FRAME_MISSION.
    pub params: [f64; 7],
    /// COMMAND_INT's frame; `None` for COMMAND_LONG.
    pub frame: Option<MavFrame>,
}

impl CommandArgs {
    /// Unpacks a COMMAND_LONG.
    pub fn from_long(c: &dialect::COMMAND_LONG_DATA) -> Self {
        let p = [
            c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
        ];
        CommandArgs {
            command: c.command,
            params: p.map(f64::from),
            frame: None,
        }
    }

    /// Unpacks a COMMAND_INT (see [`CommandArgs::params`] for x and y).
    pub fn from_int(c: &dialect::COMMAND_INT_DATA) -> Self {
        let scale = xy_scale(c.frame);
        CommandArgs {
            command: c.command,
            params: [
                f64::from(c.param1),
                f64::from(c.param2),
                f64::from(c.param3),
                f64::from(c.param4),
                f64::from(c.x) * scale,
                f64::from(c.y) * scale,
                f64::from(c.z),
            ],
            frame: Some(c.frame),
        }
    }

    /// Params 1..7 in single precision (what COMMAND_LONG carries).
    pub fn params_f32(&self) -> [f32; 7] {
        self.params.map(|p| p as f32)
    }

    /// Whether the position params are in a global frame with altitude
    /// above mean sea level (COMMAND_INT in MAV_FRAME_GLOBAL(_INT)).
    #[allow(deprecated)]
    pub fn is_amsl(&self) -> bool {
        matches!(
            self.frame,
            Some(MavFrame::MAV_FRAME_GLOBAL) | Some(MavFrame::MAV_FRAME_GLOBAL_INT)
        )
    }
}

/// Whether `frame` gives latitude, longitude and altitude.
#[allow(deprecated)]
pub fn is_global(frame: MavFrame) -> bool {
    matches!(
        frame,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
    )
}

/// What COMMAND_INT's integer x and y are multiplied by in `frame`.
fn xy_scale(frame: MavFrame) -> f64 {
    if is_global(frame) {
        1e-7
    } else if frame == MavFrame::MAV_FRAME_MISSION {
        1.0
    } else {
        1e-4
    }
}

/// The COMMAND_ACK that answers `command` from `to` with `result`.
pub fn ack(to: SysComp, command: MavCmd, result: MavResult) -> Msg {
    Msg::COMMAND_ACK(dialect::COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: to.system,
        target_component: to.component,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reposition_long(lat: f32, lon: f32, alt: f32) -> dialect::COMMAND_LONG_DATA {
        dialect::COMMAND_LONG_DATA {
            param1: -1.0,
            param2: 1.0,
            param3: 0.0,
            param4: 0.5,
            param5: lat,
            param6: lon,
            param7: alt,
            command: MavCmd::MAV_CMD_DO_REPOSITION,
            target_system: 1,
            target_component: 191,
            confirmation: 0,
        }
    }

    #[test]
    fn long_and_int_give_the_same_args_in_a_global_frame() {
        let long = CommandArgs::from_long(&reposition_long(47.5, 8.25, 12.0));
        let int = CommandArgs::from_int(&dialect::COMMAND_INT_DATA {
            param1: -1.0,
            param2: 1.0,
            param3: 0.0,
            param4: 0.5,
            x: 475_000_000,
            y: 82_500_000,
            z: 12.0,
            command: MavCmd::MAV_CMD_DO_REPOSITION,
            target_system: 1,
            target_component: 191,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            current: 0,
            autocontinue: 0,
        });
        assert_eq!(long.command, int.command);
        assert_eq!(long.frame, None);
        assert!(!int.is_amsl());
        for (a, b) in long.params.iter().zip(int.params) {
            assert!(
                (a - b).abs() < 1e-9,
                "{:?} vs {:?}",
                long.params,
                int.params
            );
        }
    }

    #[test]
    fn int_xy_follow_the_frame() {
        let mut c = dialect::COMMAND_INT_DATA {
            x: 10_000,
            y: -20_000,
            frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        };
        let p = CommandArgs::from_int(&c).params;
        assert!((p[4] - 1.0).abs() < 1e-12 && (p[5] + 2.0).abs() < 1e-12);
        c.frame = MavFrame::MAV_FRAME_MISSION;
        assert_eq!(CommandArgs::from_int(&c).params[4], 10_000.0);
        #[allow(deprecated)]
        {
            c.frame = MavFrame::MAV_FRAME_GLOBAL_INT;
        }
        assert!(CommandArgs::from_int(&c).is_amsl());
    }

    #[test]
    fn ack_answers_the_sender() {
        let Msg::COMMAND_ACK(a) = ack(
            SysComp::new(255, 190),
            MavCmd::MAV_CMD_NAV_LAND,
            MavResult::MAV_RESULT_DENIED,
        ) else {
            unreachable!()
        };
        assert_eq!((a.target_system, a.target_component), (255, 190));
        assert_eq!(a.result, MavResult::MAV_RESULT_DENIED);
        assert!(SysComp::new(1, 1).is_targeted_by(0, 1));
        assert!(!SysComp::new(1, 1).is_targeted_by(2, 0));
    }
}
