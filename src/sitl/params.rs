//! The SITL's parameters and the MAVLink parameter protocol
//! (PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET, each answered with
//! PARAM_VALUE carrying the index, the count and the MAV_PARAM_TYPE), for
//! the parameters that the bridge, MAVSDK and QGroundControl touch and
//! docs/deploy.md tells an integrator to set. Each entry names the
//! autopilot source file that defines it; type and default are the
//! autopilot's. Values are kept per run in a TOML file (`sitl --params`):
//! read at start (unknown names and bad values refused with the file
//! named), rewritten atomically after each accepted PARAM_SET.
//!
//! On the wire a value is a float: PX4 copies an integer's bytes into it
//! (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), ArduPilot converts it
//! (PARAM_ENCODE_C_CAST); the SITL does what its flavour does.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::autopilot::PX4_OFFBOARD_LOSS_S;
use crate::error::InputError;
use crate::link::dialect::{self, MavParamType};
use crate::link::{Flavour, Msg, SysComp};

use MavParamType::{
    MAV_PARAM_TYPE_INT16 as INT16, MAV_PARAM_TYPE_INT32 as INT32, MAV_PARAM_TYPE_INT8 as INT8,
    MAV_PARAM_TYPE_REAL32 as REAL32,
};

/// One parameter as the autopilot defines it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamDef {
    /// Its name (at most 16 characters).
    pub name: &'static str,
    /// Its type on the wire.
    pub kind: MavParamType,
    /// The autopilot's default.
    pub default: f64,
    /// Where the autopilot defines it (repository path).
    pub source: &'static str,
}

const fn def(
    name: &'static str,
    kind: MavParamType,
    default: f64,
    source: &'static str,
) -> ParamDef {
    ParamDef {
        name,
        kind,
        default,
        source,
    }
}

const PX4_COMMANDER: &str = "PX4-Autopilot src/modules/commander/commander_params.c";
const PX4_MPC: &str =
    "PX4-Autopilot src/modules/mc_pos_control/multicopter_position_control_limits_params.c";
const AP_COPTER: &str = "ardupilot ArduCopter/Parameters.cpp";
const AP_WPNAV: &str = "ardupilot libraries/AC_WPNav/AC_WPNav.cpp";

/// PX4's parameters (v1.15), in index order.
pub const PX4: &[ParamDef] = &[
    def(
        "MIS_TAKEOFF_ALT",
        REAL32,
        2.5,
        "PX4-Autopilot src/modules/navigator/mission_params.c",
    ),
    def("COM_OF_LOSS_T", REAL32, PX4_OFFBOARD_LOSS_S, PX4_COMMANDER),
    def("COM_OBL_RC_ACT", INT32, 0.0, PX4_COMMANDER),
    def("COM_FAIL_ACT_T", REAL32, 5.0, PX4_COMMANDER),
    def("COM_RC_OVERRIDE", INT32, 1.0, PX4_COMMANDER),
    def("NAV_DLL_ACT", INT32, 0.0, PX4_COMMANDER),
    def("COM_DLL_EXCEPT", INT32, 0.0, PX4_COMMANDER),
    def("NAV_RCL_ACT", INT32, 2.0, PX4_COMMANDER),
    def("MPC_XY_VEL_MAX", REAL32, 12.0, PX4_MPC),
    def("MPC_Z_VEL_MAX_UP", REAL32, 3.0, PX4_MPC),
    def("MPC_Z_VEL_MAX_DN", REAL32, 1.5, PX4_MPC),
    def(
        "CP_DIST",
        REAL32,
        -1.0,
        "PX4-Autopilot src/lib/collision_prevention/collisionprevention_params.c",
    ),
    def(
        "MAV_SYS_ID",
        INT32,
        1.0,
        "PX4-Autopilot src/modules/mavlink/mavlink_params.c",
    ),
    def(
        "SYS_HITL",
        INT32,
        0.0,
        "PX4-Autopilot src/lib/systemlib/system_params.c",
    ),
];

/// ArduPilot copter's parameters (4.6), in index order.
pub const ARDUPILOT: &[ParamDef] = &[
    def("GUID_TIMEOUT", REAL32, 3.0, AP_COPTER),
    def("GUID_OPTIONS", INT32, 0.0, AP_COPTER),
    def("SYSID_MYGCS", INT16, 255.0, AP_COPTER),
    def("SYSID_THISMAV", INT16, 1.0, AP_COPTER),
    def("FS_GCS_ENABLE", INT8, 0.0, AP_COPTER),
    def("FS_GCS_TIMEOUT", REAL32, 5.0, AP_COPTER),
    def("WPNAV_SPEED", REAL32, 1000.0, AP_WPNAV),
    def("WPNAV_SPEED_UP", REAL32, 250.0, AP_WPNAV),
    def("WPNAV_SPEED_DN", REAL32, 150.0, AP_WPNAV),
    def(
        "PRX1_TYPE",
        INT8,
        0.0,
        "ardupilot libraries/AP_Proximity/AP_Proximity_Params.cpp",
    ),
];

/// The table of `flavour`.
pub fn table(flavour: Flavour) -> &'static [ParamDef] {
    match flavour {
        Flavour::Px4 => PX4,
        Flavour::ArduPilot => ARDUPILOT,
    }
}

/// The range an integer type holds.
fn int_range(kind: MavParamType) -> Option<(f64, f64)> {
    match kind {
        MavParamType::MAV_PARAM_TYPE_INT8 => Some((-128.0, 127.0)),
        MavParamType::MAV_PARAM_TYPE_UINT8 => Some((0.0, 255.0)),
        MavParamType::MAV_PARAM_TYPE_INT16 => Some((-32768.0, 32767.0)),
        MavParamType::MAV_PARAM_TYPE_UINT16 => Some((0.0, 65535.0)),
        MavParamType::MAV_PARAM_TYPE_INT32 => Some((-2_147_483_648.0, 2_147_483_647.0)),
        _ => None,
    }
}

/// Why a value does not fit a parameter.
fn misfit(d: &ParamDef, v: f64) -> Option<String> {
    if !v.is_finite() {
        return Some(format!("{v} is not a finite number"));
    }
    match int_range(d.kind) {
        Some((lo, hi)) if v.fract() != 0.0 || v < lo || v > hi => Some(format!(
            "{v} is not an integer in [{lo}, {hi}] ({:?})",
            d.kind
        )),
        None if v.abs() > f64::from(f32::MAX) => Some(format!("{v} does not fit a float")),
        _ => None,
    }
}

/// The parameters of one SITL run.
#[derive(Debug, Clone)]
pub struct Params {
    flavour: Flavour,
    values: Vec<f64>,
    file: Option<PathBuf>,
}

impl Params {
    /// The defaults of `flavour`, with `overrides` (checked names and values,
    /// see [`read_file`]) on top; accepted changes are written to `file`.
    pub fn new(
        flavour: Flavour,
        overrides: &BTreeMap<String, f64>,
        file: Option<PathBuf>,
    ) -> Params {
        let values = table(flavour)
            .iter()
            .map(|d| overrides.get(d.name).copied().unwrap_or(d.default))
            .collect();
        Params {
            flavour,
            values,
            file,
        }
    }

    /// The value of `name`, if it is one of ours.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.index(name).map(|i| self.values[i])
    }

    fn index(&self, name: &str) -> Option<usize> {
        table(self.flavour).iter().position(|d| d.name == name)
    }

    /// How many there are.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// PARAM_VALUE for parameter `i`.
    pub fn value_message(&self, i: usize) -> Option<Msg> {
        let d = table(self.flavour).get(i)?;
        Some(Msg::PARAM_VALUE(dialect::PARAM_VALUE_DATA {
            param_value: self.encode(d, self.values[i]),
            param_count: self.len() as u16,
            param_index: i as u16,
            param_id: d.name.into(),
            param_type: d.kind,
        }))
    }

    /// The wire float of `v` for `d`, as this flavour encodes it.
    fn encode(&self, d: &ParamDef, v: f64) -> f32 {
        match (self.flavour, int_range(d.kind)) {
            (Flavour::Px4, Some(_)) => f32::from_bits(v as i32 as u32),
            _ => v as f32,
        }
    }

    /// The value a wire float stands for.
    fn decode(&self, d: &ParamDef, wire: f32) -> f64 {
        match (self.flavour, int_range(d.kind)) {
            (Flavour::Px4, Some(_)) => f64::from(wire.to_bits() as i32),
            _ => f64::from(wire),
        }
    }

    /// The index PARAM_REQUEST_READ asks for (by index, or by name when the
    /// index is -1).
    pub fn requested(&self, r: &dialect::PARAM_REQUEST_READ_DATA) -> Option<usize> {
        if r.param_index >= 0 {
            let i = r.param_index as usize;
            (i < self.len()).then_some(i)
        } else {
            self.index(r.param_id.to_str().unwrap_or(""))
        }
    }

    /// Applies a PARAM_SET: `Ok(index)` when set (and written to the file;
    /// a failed write is logged, the value stays set for this run),
    /// `Err((index, why))` when refused (the index of a known parameter, so
    /// that its unchanged value can be sent back).
    pub fn set(&mut self, s: &dialect::PARAM_SET_DATA) -> Result<usize, (Option<usize>, String)> {
        let name = s.param_id.to_str().unwrap_or("").to_string();
        let i = self
            .index(&name)
            .ok_or_else(|| (None, format!("unknown parameter {name:?}")))?;
        let d = table(self.flavour)[i];
        let v = self.decode(&d, s.param_value);
        if let Some(why) = misfit(&d, v) {
            return Err((Some(i), format!("{name}: {why}")));
        }
        self.values[i] = v;
        if let Some(path) = &self.file {
            if let Err(e) = crate::fsutil::write_atomic(path, self.to_toml().as_bytes()) {
                tracing::warn!("{name} set for this run, but not saved: {e}");
            }
        }
        Ok(i)
    }

    /// The whole set as the TOML that [`read_file`] reads.
    pub fn to_toml(&self) -> String {
        let mut s = format!(
            "# navbridge sitl parameters ({:?}); written after each PARAM_SET\n",
            self.flavour
        );
        for (d, v) in table(self.flavour).iter().zip(&self.values) {
            if int_range(d.kind).is_some() {
                s.push_str(&format!("{} = {}\n", d.name, *v as i64));
            } else {
                s.push_str(&format!("{} = {:?}\n", d.name, *v as f32 as f64));
            }
        }
        s
    }
}

impl Params {
    /// Whether `msg` is a parameter request for `me`.
    pub fn is_request_for(msg: &Msg, me: SysComp) -> bool {
        let (sys, comp) = match msg {
            Msg::PARAM_REQUEST_LIST(r) => (r.target_system, r.target_component),
            Msg::PARAM_REQUEST_READ(r) => (r.target_system, r.target_component),
            Msg::PARAM_SET(r) => (r.target_system, r.target_component),
            _ => return false,
        };
        me.is_targeted_by(sys, comp)
    }

    /// The answers to a parameter request: every PARAM_VALUE for a list,
    /// one for a read or a set (the new value, or the unchanged one and a
    /// STATUSTEXT when refused). An unknown name or index gets no
    /// PARAM_VALUE, as on PX4 and ArduPilot.
    pub fn handle(&mut self, msg: &Msg) -> Vec<Msg> {
        match msg {
            Msg::PARAM_REQUEST_LIST(_) => (0..self.len())
                .filter_map(|i| self.value_message(i))
                .collect(),
            Msg::PARAM_REQUEST_READ(r) => self
                .requested(r)
                .and_then(|i| self.value_message(i))
                .into_iter()
                .collect(),
            Msg::PARAM_SET(s) => match self.set(s) {
                Ok(i) => self.value_message(i).into_iter().collect(),
                Err((i, why)) => {
                    tracing::warn!("PARAM_SET refused: {why}");
                    let text = crate::link::statustext(
                        dialect::MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("param: {why}"),
                    );
                    i.and_then(|i| self.value_message(i))
                        .into_iter()
                        .chain(std::iter::once(text))
                        .collect()
                }
            },
            _ => Vec::new(),
        }
    }
}

/// The values in the parameter file `path` for `flavour` (a missing file
/// is an empty set: the run starts from the defaults and creates it).
pub fn read_file(flavour: Flavour, path: &Path) -> Result<BTreeMap<String, f64>, InputError> {
    if !path.exists() {
        crate::fsutil::check_writable(path)?;
        return Ok(BTreeMap::new());
    }
    let raw: BTreeMap<String, toml::Value> = crate::fsutil::read_toml(path)?;
    let bad = |why: String| InputError::invalid(format!("--params {}", path.display()), why);
    let mut out = BTreeMap::new();
    for (name, value) in raw {
        let d = table(flavour)
            .iter()
            .find(|d| d.name == name)
            .ok_or_else(|| {
                let known: Vec<&str> = table(flavour).iter().map(|d| d.name).collect();
                bad(format!(
                    "unknown {flavour:?} parameter {name:?} (known: {})",
                    known.join(", ")
                ))
            })?;
        let v = match value {
            toml::Value::Integer(i) => i as f64,
            toml::Value::Float(f) => f,
            other => return Err(bad(format!("{name}: {other} is not a number"))),
        };
        if let Some(why) = misfit(d, v) {
            return Err(bad(format!("{name}: {why}")));
        }
        out.insert(name, v);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set_msg(name: &str, wire: f32, kind: MavParamType) -> dialect::PARAM_SET_DATA {
        dialect::PARAM_SET_DATA {
            param_value: wire,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: kind,
        }
    }

    #[test]
    fn names_fit_the_wire_and_defaults_fit_their_types() {
        for f in [Flavour::Px4, Flavour::ArduPilot] {
            for d in table(f) {
                assert!(d.name.len() <= 16, "{}", d.name);
                assert!(misfit(d, d.default).is_none(), "{}", d.name);
            }
        }
    }

    #[test]
    fn px4_sends_integers_bytewise_and_ardupilot_as_floats() {
        let p = Params::new(Flavour::Px4, &BTreeMap::new(), None);
        let i = p.index("NAV_RCL_ACT").unwrap();
        let Some(Msg::PARAM_VALUE(v)) = p.value_message(i) else {
            panic!()
        };
        assert_eq!(v.param_value.to_bits(), 2);
        assert_eq!(
            (v.param_index as usize, v.param_count as usize),
            (i, p.len())
        );
        assert_eq!(v.param_type, INT32);
        let a = Params::new(Flavour::ArduPilot, &BTreeMap::new(), None);
        let Some(Msg::PARAM_VALUE(v)) = a.value_message(a.index("SYSID_MYGCS").unwrap()) else {
            panic!()
        };
        assert_eq!((v.param_value, v.param_type), (255.0, INT16));
    }

    #[test]
    fn set_checks_values_and_persists_atomically() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("params.toml");
        let mut p = Params::new(Flavour::Px4, &BTreeMap::new(), Some(path.clone()));
        let i = p.set(&set_msg("MIS_TAKEOFF_ALT", 7.5, REAL32)).unwrap();
        assert_eq!(p.get("MIS_TAKEOFF_ALT"), Some(7.5));
        assert_eq!(i, 0);
        let wire = f32::from_bits(3);
        p.set(&set_msg("COM_OBL_RC_ACT", wire, INT32)).unwrap();
        assert_eq!(p.get("COM_OBL_RC_ACT"), Some(3.0));
        assert!(p.set(&set_msg("NO_SUCH", 1.0, REAL32)).is_err());
        let (idx, why) = p
            .set(&set_msg("MPC_XY_VEL_MAX", f32::NAN, REAL32))
            .unwrap_err();
        assert_eq!(idx, p.index("MPC_XY_VEL_MAX"));
        assert!(why.contains("finite"), "{why}");
        // Read back as the next run would.
        let back = read_file(Flavour::Px4, &path).unwrap();
        assert_eq!(back["MIS_TAKEOFF_ALT"], 7.5);
        assert_eq!(back["COM_OBL_RC_ACT"], 3.0);
        assert_eq!(back["MPC_XY_VEL_MAX"], 12.0);
        let again = Params::new(Flavour::Px4, &back, None);
        assert_eq!(again.get("MIS_TAKEOFF_ALT"), Some(7.5));
        let leftovers: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(leftovers.len(), 1, "{leftovers:?}");
    }

    #[test]
    fn ardupilot_integers_must_fit_their_type() {
        let mut p = Params::new(Flavour::ArduPilot, &BTreeMap::new(), None);
        assert!(p.set(&set_msg("FS_GCS_ENABLE", 300.0, INT8)).is_err());
        assert!(p.set(&set_msg("SYSID_MYGCS", 1.5, INT16)).is_err());
        p.set(&set_msg("GUID_OPTIONS", 4.0, INT32)).unwrap();
        assert_eq!(p.get("GUID_OPTIONS"), Some(4.0));
    }

    #[test]
    fn a_bad_file_names_itself_and_the_entry() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.toml");
        for (text, needle) in [
            ("NOPE = 1\n", "NOPE"),
            ("COM_OBL_RC_ACT = 1.5\n", "COM_OBL_RC_ACT"),
            ("MIS_TAKEOFF_ALT = \"high\"\n", "MIS_TAKEOFF_ALT"),
            ("MIS_TAKEOFF_ALT = = 3\n", "p.toml"),
        ] {
            std::fs::write(&path, text).unwrap();
            let e = read_file(Flavour::Px4, &path).unwrap_err();
            let msg = e.to_string();
            assert!(msg.contains(needle), "{text:?}: {msg}");
            assert!(msg.contains("p.toml"), "{text:?}: {msg}");
        }
        // ArduPilot names are not PX4's.
        std::fs::write(&path, "GUID_TIMEOUT = 3.0\n").unwrap();
        assert!(read_file(Flavour::Px4, &path).is_err());
        assert!(read_file(Flavour::ArduPilot, &path).is_ok());
    }
}
