//! One mission of the bridge against the SITL over loopback UDP, for
//! tests/signing.rs and tests/spoof.rs: the SITL and the bridge are set up
//! by closures, and [`Hub`] can stand between them as a shared radio link
//! (every datagram to every other member) that a spoofer can join.
//! Deadlines only guard against hangs; waits for the vehicle are in its
//! simulated time; watchdogs get the wide margins of tests/bridge_sitl.rs.

#![allow(dead_code)]

use std::collections::BTreeSet;
use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use navbridge::bridge::{self, BridgeConfig, BridgeError, FlightReport, Goal};
use navbridge::reactive::Reactive;
use navbridge::sitl::{Sitl, SitlConfig, SitlReport, SitlState};
use navbridge::world::Scenario;
use tokio::sync::watch;

/// Wall-clock guard against a hung test: never reached by a passing one.
pub const HANG_GUARD: Duration = Duration::from_secs(300);

/// The short mission of tests/data/short.toml.
pub fn scenario() -> Scenario {
    Scenario::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/short.toml"
    )))
    .unwrap()
}

/// How a run went on both sides.
pub struct Run {
    /// The bridge's report, or why it stopped.
    pub flight: Result<FlightReport, BridgeError>,
    /// The simulator's.
    pub sitl: SitlReport,
}

/// A UDP "radio": every datagram goes to every other member. Members join
/// by sending.
pub struct Hub {
    /// Where members send.
    pub addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Hub {
    /// Starts the hub on a loopback port.
    pub fn start() -> Hub {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let addr = sock.local_addr().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let s = Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            let mut members = BTreeSet::new();
            let mut buf = [0u8; 65536];
            while !s.load(Ordering::Relaxed) {
                let Ok((n, from)) = sock.recv_from(&mut buf) else {
                    continue;
                };
                members.insert(from);
                for m in members.iter().filter(|m| **m != from) {
                    let _ = sock.send_to(&buf[..n], m);
                }
            }
        });
        Hub {
            addr,
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Hub {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Watchdogs wide enough for a loaded 2-core machine (as in
/// tests/bridge_sitl.rs).
pub fn loaded_machine_margins(b: &mut BridgeConfig) {
    b.safety.stale_ranges = Duration::from_secs(2);
    b.safety.heartbeat_timeout = Duration::from_secs(8);
    b.safety.stale_state = Duration::from_secs(3);
    b.safety.trapped_after = Duration::from_secs(180);
}

async fn until(state: &mut watch::Receiver<SitlState>, ready: impl FnMut(&SitlState) -> bool) {
    tokio::time::timeout(HANG_GUARD, state.wait_for(ready))
        .await
        .expect("the vehicle gets there")
        .expect("the SITL runs");
}

/// Waits `secs` of simulated time.
pub async fn sim_sleep(state: &mut watch::Receiver<SitlState>, secs: f64) {
    let until_s = state.borrow().sim_time_s + secs;
    until(state, |s| s.sim_time_s >= until_s).await;
}

/// Flies the mission of seed 1 at speed 4: the SITL on `udpin` (or
/// `udpout` to `hub`), the bridge on `udpout` to it (or to `hub`).
/// `after` runs once the flight ended, while the SITL still runs, with the
/// SITL's address.
pub async fn mission(
    hub: Option<SocketAddr>,
    sitl_tweak: impl FnOnce(&mut SitlConfig),
    tweak: impl FnOnce(&mut BridgeConfig),
    after: impl FnOnce(SocketAddr),
) -> Run {
    let speed = 4.0;
    let mut cfg = SitlConfig::new(scenario(), 1);
    cfg.endpoints = vec![match hub {
        Some(h) => format!("udpout:{h}").parse().unwrap(),
        None => "udpin:127.0.0.1:0".parse().unwrap(),
    }];
    cfg.speed = speed;
    sitl_tweak(&mut cfg);
    let sitl = Sitl::bind(cfg.validated().unwrap()).await.unwrap();
    let mut state = sitl.watch();
    let sitl_addr = sitl.local_addrs()[0];
    let m = sitl.mission().clone();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(sitl.run(async move {
        let _ = stopped.await;
    }));
    let to = hub.unwrap_or(sitl_addr);
    let mut b = BridgeConfig::new(
        format!("udpout:{to}").parse().unwrap(),
        Goal::Local(m.goal_local),
    );
    b.takeoff_alt_m = Some(m.takeoff_alt_m);
    b.time_scale = speed;
    b.connect_timeout = Duration::from_secs(20);
    loaded_machine_margins(&mut b);
    tweak(&mut b);
    let env = b.env.clone();
    let flight = bridge::fly(
        b,
        Box::new(Reactive::for_env(&env)),
        tokio::time::sleep(HANG_GUARD),
    )
    .await;
    after(sitl_addr);
    sim_sleep(&mut state, 0.4).await;
    stop.send(()).unwrap();
    let sitl = task.await.unwrap();
    Run { flight, sitl }
}

/// The flight succeeded and the simulator agrees.
pub fn assert_success(r: &Run) -> &FlightReport {
    let f = r.flight.as_ref().expect("the flight ran");
    assert_eq!(f.outcome, bridge::FlightEnd::SUCCESS, "{f:#?}");
    assert!(r.sitl.reached_goal, "{:?}", r.sitl.collision);
    assert!(r.sitl.collision.is_none());
    assert!(f.path_length_m > 20.0, "{}", f.path_length_m);
    f
}
