//! The SITL's parameter protocol over a real UDP socket on loopback, spoken
//! by hand-built MAVLink frames as a ground station would: the list with
//! indices, count and types, reads by name and index, sets (echoed,
//! refused with a STATUSTEXT, persisted to `--params` and read back by the
//! next run), PX4's MIS_TAKEOFF_ALT lifting a takeoff below home, and a bad
//! parameter file refused with exit code 2. Deadlines only guard hangs;
//! waits for the vehicle are in its simulated time.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

use navbridge::link::dialect::{self, MavCmd, MavParamType, MavResult};
use navbridge::link::{decode_all, encode_v2, statustext_str, Flavour, Msg};
use navbridge::sitl::params::{self, ParamDef};
use navbridge::sitl::{Sitl, SitlConfig, SitlState};
use navbridge::world::Scenario;
use tokio::net::UdpSocket;
use tokio::sync::watch;

const HANG_GUARD: Duration = Duration::from_secs(120);

fn scenario() -> Scenario {
    Scenario::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/short.toml"
    )))
    .unwrap()
}

/// A ground station (system 255) on its own socket.
struct Gcs {
    sock: UdpSocket,
    sitl: SocketAddr,
    seq: u8,
}

impl Gcs {
    async fn new(sitl: SocketAddr) -> Gcs {
        let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        Gcs { sock, sitl, seq: 0 }
    }

    async fn send(&mut self, msg: &Msg) {
        self.seq = self.seq.wrapping_add(1);
        let frame = encode_v2(255, 190, self.seq, msg);
        self.sock.send_to(&frame, self.sitl).await.unwrap();
    }

    /// Every message until `done` says stop (guarded against hangs).
    async fn until(&mut self, mut done: impl FnMut(&Msg) -> bool) {
        let mut buf = vec![0u8; 4096];
        tokio::time::timeout(HANG_GUARD, async {
            loop {
                let n = self.sock.recv(&mut buf).await.unwrap();
                for (_, m) in decode_all(&buf[..n]) {
                    if done(&m) {
                        return;
                    }
                }
            }
        })
        .await
        .expect("the SITL answers");
    }

    /// The next PARAM_VALUE.
    async fn param_value(&mut self) -> dialect::PARAM_VALUE_DATA {
        let mut out = None;
        self.until(|m| match m {
            Msg::PARAM_VALUE(v) => {
                out = Some(v.clone());
                true
            }
            _ => false,
        })
        .await;
        out.unwrap()
    }

    async fn read(&mut self, name: &str, index: i16) -> dialect::PARAM_VALUE_DATA {
        self.send(&Msg::PARAM_REQUEST_READ(dialect::PARAM_REQUEST_READ_DATA {
            param_index: index,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
        }))
        .await;
        self.param_value().await
    }

    async fn set(&mut self, name: &str, wire: f32, kind: MavParamType) {
        self.send(&Msg::PARAM_SET(dialect::PARAM_SET_DATA {
            param_value: wire,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: kind,
        }))
        .await;
    }

    /// Sends COMMAND_LONG and returns its ack's result.
    async fn command(&mut self, command: MavCmd, p: [f32; 7]) -> MavResult {
        self.send(&Msg::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        }))
        .await;
        let mut result = None;
        self.until(|m| match m {
            Msg::COMMAND_ACK(a) if a.command == command => {
                result = Some(a.result);
                true
            }
            _ => false,
        })
        .await;
        result.unwrap()
    }

    /// The whole list, by index.
    async fn list(&mut self) -> BTreeMap<u16, dialect::PARAM_VALUE_DATA> {
        self.send(&Msg::PARAM_REQUEST_LIST(dialect::PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        }))
        .await;
        let mut got = BTreeMap::new();
        self.until(|m| {
            if let Msg::PARAM_VALUE(v) = m {
                got.insert(v.param_index, v.clone());
                return got.len() == v.param_count as usize;
            }
            false
        })
        .await;
        got
    }
}

fn name(v: &dialect::PARAM_VALUE_DATA) -> String {
    v.param_id.to_str().unwrap().to_string()
}

struct Running {
    gcs: Gcs,
    state: watch::Receiver<SitlState>,
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<navbridge::sitl::SitlReport>,
    home_amsl: f32,
}

async fn start(cfg: SitlConfig) -> Running {
    let home_amsl = cfg.home_global[2] as f32;
    let sitl = Sitl::bind(cfg.validated().unwrap()).await.unwrap();
    let addr = sitl.local_addrs()[0];
    let state = sitl.watch();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(sitl.run(async move {
        let _ = stopped.await;
    }));
    Running {
        gcs: Gcs::new(addr).await,
        state,
        stop,
        task,
        home_amsl,
    }
}

fn config(flavour: Flavour) -> SitlConfig {
    let mut cfg = SitlConfig::new(scenario(), 2);
    cfg.flavour = flavour;
    cfg.endpoints = vec!["udpin:127.0.0.1:0".parse().unwrap()];
    cfg.speed = 4.0;
    cfg
}

fn check_list(list: &BTreeMap<u16, dialect::PARAM_VALUE_DATA>, table: &[ParamDef]) {
    assert_eq!(list.len(), table.len());
    for (i, d) in table.iter().enumerate() {
        let v = &list[&(i as u16)];
        assert_eq!(name(v), d.name);
        assert_eq!(v.param_type, d.kind, "{}", d.name);
        assert_eq!(v.param_count as usize, table.len());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_parameters_list_read_set_persist_and_lift_a_low_takeoff() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("px4-params.toml");
    let mut cfg = config(Flavour::Px4);
    cfg.params_file = Some(file.clone());
    let mut r = start(cfg.clone()).await;
    let g = &mut r.gcs;

    let list = g.list().await;
    check_list(&list, params::PX4);
    let by_name: BTreeMap<String, &dialect::PARAM_VALUE_DATA> =
        list.values().map(|v| (name(v), v)).collect();
    assert_eq!(by_name["MIS_TAKEOFF_ALT"].param_value, 2.5);
    // PX4 carries integers bytewise.
    assert_eq!(by_name["NAV_RCL_ACT"].param_value.to_bits(), 2);
    assert_eq!(by_name["COM_RC_OVERRIDE"].param_value.to_bits(), 1);

    let v = g.read("COM_OF_LOSS_T", -1).await;
    assert_eq!((name(&v), v.param_value), ("COM_OF_LOSS_T".into(), 1.0));
    let v = g.read("", 5).await;
    assert_eq!(name(&v), params::PX4[5].name);
    assert_eq!(v.param_index, 5);

    // A set is echoed with the new value and saved.
    g.set("MIS_TAKEOFF_ALT", 6.0, MavParamType::MAV_PARAM_TYPE_REAL32)
        .await;
    let v = g.param_value().await;
    assert_eq!((name(&v), v.param_value), ("MIS_TAKEOFF_ALT".into(), 6.0));
    g.set(
        "COM_OBL_RC_ACT",
        f32::from_bits(5),
        MavParamType::MAV_PARAM_TYPE_INT32,
    )
    .await;
    assert_eq!(g.param_value().await.param_value.to_bits(), 5);
    let saved = std::fs::read_to_string(&file).unwrap();
    assert!(saved.contains("MIS_TAKEOFF_ALT = 6.0"), "{saved}");
    assert!(saved.contains("COM_OBL_RC_ACT = 5"), "{saved}");
    // Refused: a STATUSTEXT says why; the value stays.
    g.set("NO_SUCH_PARAM", 1.0, MavParamType::MAV_PARAM_TYPE_REAL32)
        .await;
    let mut text = String::new();
    g.until(|m| match m {
        Msg::STATUSTEXT(t) => {
            text = statustext_str(t);
            text.contains("param")
        }
        _ => false,
    })
    .await;
    assert!(text.contains("unknown parameter"), "{text}");

    // A takeoff 20 m below home climbs to MIS_TAKEOFF_ALT, as PX4 does.
    let p = [0.0; 7];
    let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        g.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    let mut low = p;
    low[6] = r.home_amsl - 20.0;
    g.send(&Msg::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
        param1: 0.0,
        param2: 0.0,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: low[6],
        command: MavCmd::MAV_CMD_NAV_TAKEOFF,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    }))
    .await;
    let (mut notice, mut result) = (None, None);
    g.until(|m| {
        match m {
            Msg::STATUSTEXT(t) if statustext_str(t).contains("takeoff altitude") => {
                notice = Some(statustext_str(t))
            }
            Msg::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_NAV_TAKEOFF => {
                result = Some(a.result)
            }
            _ => {}
        }
        notice.is_some() && result.is_some()
    })
    .await;
    assert_eq!(result, Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(
        notice.as_deref(),
        Some("Using minimum takeoff altitude: 6.00 m")
    );
    let state = &mut r.state;
    tokio::time::timeout(HANG_GUARD, state.wait_for(|s| s.position.z >= 5.8))
        .await
        .unwrap()
        .unwrap();
    let t = state.borrow().sim_time_s + 2.0;
    tokio::time::timeout(HANG_GUARD, state.wait_for(|s| s.sim_time_s >= t))
        .await
        .unwrap()
        .unwrap();
    let z = state.borrow().position.z;
    assert!((z - 6.0).abs() < 0.3, "holds at {z} m");
    r.stop.send(()).unwrap();
    r.task.await.unwrap();

    // The next run starts from the file.
    cfg.params = params::read_file(Flavour::Px4, &file).unwrap();
    let mut r = start(cfg).await;
    let v = r.gcs.read("MIS_TAKEOFF_ALT", -1).await;
    assert_eq!(v.param_value, 6.0);
    let v = r.gcs.read("COM_OBL_RC_ACT", -1).await;
    assert_eq!(v.param_value.to_bits(), 5);
    r.stop.send(()).unwrap();
    r.task.await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ardupilot_parameters_carry_integers_as_floats() {
    let mut r = start(config(Flavour::ArduPilot)).await;
    let g = &mut r.gcs;
    let list = g.list().await;
    check_list(&list, params::ARDUPILOT);
    let v = g.read("SYSID_MYGCS", -1).await;
    assert_eq!(
        (v.param_value, v.param_type),
        (255.0, MavParamType::MAV_PARAM_TYPE_INT16)
    );
    // GUID_OPTIONS bit 2: ignore the pilot's yaw.
    g.set("GUID_OPTIONS", 4.0, MavParamType::MAV_PARAM_TYPE_INT32)
        .await;
    assert_eq!(g.param_value().await.param_value, 4.0);
    // Out of its type's range: the old value comes back.
    g.set("FS_GCS_ENABLE", 300.0, MavParamType::MAV_PARAM_TYPE_INT8)
        .await;
    let v = g.param_value().await;
    assert_eq!((name(&v), v.param_value), ("FS_GCS_ENABLE".into(), 0.0));
    r.stop.send(()).unwrap();
    r.task.await.unwrap();
}

#[test]
fn a_bad_parameter_file_is_refused_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bad-params.toml");
    std::fs::write(&file, "MIS_TAKEOFF_ALT = 4.0\nCOM_OBL_RC_ACT = 1.5\n").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_navbridge"))
        .args(["sitl", "--env", "I", "--duration", "1", "--params"])
        .arg(&file)
        .args(["--mavlink", "udpin:127.0.0.1:0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("bad-params.toml"), "{err}");
    assert!(err.contains("COM_OBL_RC_ACT"), "{err}");
    // An ArduPilot name in a PX4 file.
    std::fs::write(&file, "GUID_TIMEOUT = 3.0\n").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_navbridge"))
        .args(["sitl", "--env", "I", "--duration", "1", "--params"])
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("GUID_TIMEOUT"));
}
