//! What the SITL tests share: the short scenario, one mission of the bridge
//! against the SITL ([`flight`]), a SITL with a ground-station endpoint, a
//! ground station on a real UDP socket (it hears what the SITL sends and
//! what it forwards from the bridge), and mission files built from the
//! SITL's drawn mission. Deadlines only guard against hangs; waits for the
//! vehicle are in its simulated time.
#![allow(dead_code)]

pub mod flight;
#[allow(unused_imports)] // not every test binary flies a whole mission
pub use flight::*;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use navbridge::link::dialect::{self, MavCmd, MavFrame, MavMissionResult, MavMissionType};
use navbridge::link::{decode_all, encode_v2, Flavour, Msg, SysComp};
use navbridge::sitl::{Mission, Sitl, SitlConfig, SitlReport, SitlState};
use navbridge::world::Scenario;
use tokio::net::UdpSocket;
use tokio::sync::{oneshot, watch};

/// Wall-clock guard against a hung test: never reached by a passing one.
pub const HANG_GUARD: Duration = Duration::from_secs(300);

/// The SITL's default home.
pub const HOME: [f64; 3] = [47.397_742, 8.545_594, 488.0];

/// The small sparse forest of tests/data/short.toml.
pub fn scenario() -> Scenario {
    Scenario::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/short.toml"
    )))
    .unwrap()
}

/// A running in-process SITL.
pub struct RunningSitl {
    pub mission: Mission,
    pub state: watch::Receiver<SitlState>,
    pub local: Vec<SocketAddr>,
    stop: oneshot::Sender<()>,
    task: tokio::task::JoinHandle<SitlReport>,
}

impl RunningSitl {
    /// Binds a SITL of `flavour` at `speed` on `endpoints` and runs it.
    pub async fn start(flavour: Flavour, speed: f32, endpoints: &[String]) -> RunningSitl {
        let mut cfg = SitlConfig::new(scenario(), 1);
        cfg.flavour = flavour;
        cfg.speed = speed;
        cfg.endpoints = endpoints.iter().map(|e| e.parse().unwrap()).collect();
        let sitl = Sitl::bind(cfg.validated().unwrap()).await.unwrap();
        let (stop, stopped) = oneshot::channel::<()>();
        RunningSitl {
            mission: sitl.mission().clone(),
            state: sitl.watch(),
            local: sitl.local_addrs(),
            task: tokio::spawn(sitl.run(async move {
                let _ = stopped.await;
            })),
            stop,
        }
    }

    /// Waits (guarded) until the vehicle's state meets `ready`.
    pub async fn until(&mut self, ready: impl FnMut(&SitlState) -> bool) {
        tokio::time::timeout(HANG_GUARD, self.state.wait_for(ready))
            .await
            .expect("the vehicle gets there")
            .expect("the SITL runs");
    }

    /// Stops it (its sockets close: a link drop for its peers).
    pub async fn stop(self) -> SitlReport {
        let _ = self.stop.send(());
        self.task.await.unwrap()
    }
}

/// A ground station (system `sysid`, component 190) on a UDP socket the
/// SITL sends to (`udpout:` endpoint); it records what it hears.
pub struct Gcs {
    pub sock: Arc<UdpSocket>,
    pub heard: Arc<Mutex<Vec<(SysComp, Msg)>>>,
    peer: Arc<Mutex<Option<SocketAddr>>>,
    seq: Mutex<u8>,
    task: tokio::task::JoinHandle<()>,
}

impl Drop for Gcs {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl Gcs {
    /// Binds on loopback, port 0.
    pub async fn bind() -> Gcs {
        let sock = Arc::new(UdpSocket::bind("127.0.0.1:0").await.unwrap());
        let heard = Arc::new(Mutex::new(Vec::new()));
        let peer = Arc::new(Mutex::new(None));
        let task = tokio::spawn({
            let (sock, heard, peer) = (Arc::clone(&sock), Arc::clone(&heard), Arc::clone(&peer));
            async move {
                let mut buf = vec![0u8; 65536];
                while let Ok((n, from)) = sock.recv_from(&mut buf).await {
                    *peer.lock().unwrap() = Some(from);
                    let mut h = heard.lock().unwrap();
                    for (hd, m) in decode_all(&buf[..n]) {
                        if !matches!(m, Msg::DISTANCE_SENSOR(_) | Msg::OBSTACLE_DISTANCE(_)) {
                            h.push((SysComp::sender(&hd), m));
                        }
                    }
                }
            }
        });
        Gcs {
            sock,
            heard,
            peer,
            seq: Mutex::new(0),
            task,
        }
    }

    /// The SITL endpoint that sends here.
    pub fn endpoint(&self) -> String {
        format!("udpout:{}", self.sock.local_addr().unwrap())
    }

    /// Sends `msg` as system `sysid` to the SITL (once it has been heard).
    pub async fn send_as(&self, sysid: u8, msg: &Msg) {
        let peer = loop {
            if let Some(p) = *self.peer.lock().unwrap() {
                break p;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        };
        let seq = {
            let mut s = self.seq.lock().unwrap();
            *s = s.wrapping_add(1);
            *s
        };
        let frame = encode_v2(sysid, 190, seq, msg);
        self.sock.send_to(&frame, peer).await.unwrap();
    }

    /// Forgets the SITL's address (it restarts on a new port).
    pub fn forget_peer(&self) {
        *self.peer.lock().unwrap() = None;
    }

    /// Waits (guarded) until something heard satisfies `pick`.
    pub async fn wait_for<T>(&self, mut pick: impl FnMut(SysComp, &Msg) -> Option<T>) -> T {
        let deadline = tokio::time::Instant::now() + HANG_GUARD;
        loop {
            let found = {
                let h = self.heard.lock().unwrap();
                h.iter().find_map(|(f, m)| pick(*f, m))
            };
            if let Some(v) = found {
                return v;
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "hung waiting for a message"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Everything heard so far that `pick` selects.
    pub fn all<T>(&self, mut pick: impl FnMut(SysComp, &Msg) -> Option<T>) -> Vec<T> {
        let h = self.heard.lock().unwrap();
        h.iter().filter_map(|(f, m)| pick(*f, m)).collect()
    }

    /// Forgets what it heard.
    pub fn clear(&self) {
        self.heard.lock().unwrap().clear();
    }

    /// Uploads `items` to the SITL (system 1, component 1) with the mission
    /// protocol and returns the MISSION_ACK's result.
    pub async fn upload(&self, items: &[dialect::MISSION_ITEM_INT_DATA]) -> MavMissionResult {
        self.clear();
        let count = Msg::MISSION_COUNT(dialect::MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        });
        self.send_as(255, &count).await;
        let mut sent = 0usize;
        loop {
            let next = self
                .wait_for(|f, m| match m {
                    Msg::MISSION_REQUEST_INT(r)
                        if f.component == 1 && usize::from(r.seq) >= sent.min(items.len()) =>
                    {
                        Some(Ok(r.seq))
                    }
                    Msg::MISSION_ACK(a) if f.component == 1 && a.target_system == 255 => {
                        Some(Err(a.mavtype))
                    }
                    _ => None,
                })
                .await;
            match next {
                Ok(seq) => {
                    self.send_as(255, &Msg::MISSION_ITEM_INT(items[usize::from(seq)].clone()))
                        .await;
                    sent = usize::from(seq) + 1;
                }
                Err(result) => return result,
            }
        }
    }
}

/// A MISSION_ITEM_INT `seq` with `command` at local (north, east) and `alt`
/// above home (frame GLOBAL_RELATIVE_ALT_INT), param1 `p1`, in latitude and
/// longitude as a `flavour` autopilot projects.
pub fn item(
    flavour: Flavour,
    seq: u16,
    command: MavCmd,
    ne: (f32, f32),
    alt: f32,
    p1: f32,
) -> dialect::MISSION_ITEM_INT_DATA {
    let (lat, lon) = flavour.local_to_global(HOME, f64::from(ne.0), f64::from(ne.1));
    dialect::MISSION_ITEM_INT_DATA {
        param1: p1,
        param2: 0.0,
        param3: 0.0,
        param4: f32::NAN,
        x: (lat * 1e7).round() as i32,
        y: (lon * 1e7).round() as i32,
        z: alt,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        current: 0,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    }
}

/// A QGroundControl .plan in `dir`: take off to the mission's altitude,
/// fly to its goal and hold `hold_s`, then `end` (20: RTL, 21: land there);
/// in latitude and longitude as a `flavour` autopilot projects.
pub fn write_plan(dir: &Path, flavour: Flavour, m: &Mission, hold_s: f32, end: u16) -> PathBuf {
    let g = m.goal_local;
    let (lat, lon) = flavour.local_to_global(HOME, f64::from(g.x), f64::from(g.y));
    let plan = serde_json::json!({
        "fileType": "Plan",
        "groundStation": "QGroundControl",
        "version": 1,
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "cruiseSpeed": 15, "firmwareType": 12, "hoverSpeed": 5, "vehicleType": 2, "version": 2,
            "plannedHomePosition": [HOME[0], HOME[1], HOME[2]],
            "items": [
                {"type": "SimpleItem", "autoContinue": true, "command": 22, "doJumpId": 1, "frame": 3,
                 "params": [0, 0, 0, null, 0, 0, m.takeoff_alt_m]},
                {"type": "SimpleItem", "autoContinue": true, "command": 16, "doJumpId": 2, "frame": 3,
                 "params": [hold_s, 0, 0, null, lat, lon, g.z]},
                {"type": "SimpleItem", "autoContinue": true, "command": end, "doJumpId": 3, "frame": 2,
                 "params": [0, 0, 0, 0, 0, 0, 0]}
            ]
        }
    });
    let path = dir.join("mission.plan");
    std::fs::write(&path, serde_json::to_string_pretty(&plan).unwrap()).unwrap();
    path
}

/// The ack of `command` sent to the ground station by component `from`.
pub fn ack_of(
    command: MavCmd,
    from: u8,
) -> impl FnMut(SysComp, &Msg) -> Option<dialect::MavResult> {
    move |f, m| match m {
        Msg::COMMAND_ACK(a) if a.command == command && f.component == from => Some(a.result),
        _ => None,
    }
}

/// COMMAND_LONG `command` to the bridge (system 1, component 191).
pub fn to_bridge(command: MavCmd, params: [f32; 7]) -> Msg {
    Msg::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        param5: params[4],
        param6: params[5],
        param7: params[6],
        command,
        target_system: 1,
        target_component: 191,
        confirmation: 0,
    })
}
