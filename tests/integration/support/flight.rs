//! One mission of the bridge against an in-process SITL over a real
//! transport (loopback UDP by default; TCP and serial in tests/integration/tcp_serial.rs):
//! the SITL and the bridge are set up by closures, and [`Hub`] can stand
//! between them as a shared radio link (every datagram to every other
//! member) that a spoofer can join. Deadlines only guard against hangs;
//! waits for the vehicle are in its simulated time; watchdogs get wide
//! margins for a loaded machine.

use std::collections::BTreeSet;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use navbridge::bridge::{self, BridgeConfig, BridgeError, FlightReport, Goal};
use navbridge::controller::Controller;
use navbridge::env::EnvConfig;
use navbridge::link::Address;
use navbridge::reactive::Reactive;
use navbridge::sitl::{Sitl, SitlConfig, SitlReport, SitlState};
use navbridge::world::Scenario;
use tokio::sync::watch;

use super::{scenario, HANG_GUARD};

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

/// Watchdog timeouts (vehicle time) wide enough that a machine loaded by
/// `stress-ng --cpu 2` does not trip them at the tests' speeds: at speed 4
/// the defaults leave 125 ms of wall time for stale ranges and 750 ms for
/// the heartbeat.
pub fn loaded_machine_margins(b: &mut BridgeConfig) {
    b.safety.stale_ranges = Duration::from_secs(2);
    b.safety.heartbeat_timeout = Duration::from_secs(8);
    b.safety.stale_state = Duration::from_secs(3);
    b.safety.no_progress_after = Duration::from_secs(180);
}

/// Waits (guarded against hangs) until the SITL's state meets `ready`.
pub async fn until(state: &mut watch::Receiver<SitlState>, ready: impl FnMut(&SitlState) -> bool) {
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

/// Flies the mission of seed 1 of tests/data/short.toml at speed 4: the
/// SITL on `udpin` (or `udpout` to `hub`), the bridge on `udpout` to it (or
/// to `hub`). `after` runs once the flight ended, while the SITL still
/// runs, with the SITL's address.
pub async fn mission(
    hub: Option<SocketAddr>,
    sitl_tweak: impl FnOnce(&mut SitlConfig),
    tweak: impl FnOnce(&mut BridgeConfig),
    after: impl FnOnce(SocketAddr),
) -> Run {
    let sitl_at = match hub {
        Some(h) => format!("udpout:{h}"),
        None => "udpin:127.0.0.1:0".into(),
    };
    let bridge_at = |sitl: SocketAddr| {
        let to = hub.unwrap_or(sitl);
        format!("udpout:{to}").parse().unwrap()
    };
    let link = Link::new(scenario(), &sitl_at, bridge_at);
    fly(link, sitl_tweak, tweak, after).await
}

/// Where the two sides of [`fly`] meet.
pub struct Link<'a, F: FnOnce(SocketAddr) -> Address> {
    /// The world (its mission of seed 1 is flown).
    pub scenario: Scenario,
    /// The SITL's endpoint.
    pub sitl_at: &'a str,
    /// The bridge's address, from the SITL's bound one.
    pub bridge_at: F,
    /// After the flight, wait until the vehicle disarmed (a landing).
    pub wait_disarmed: bool,
    /// The controller the bridge flies (the reactive baseline by default).
    pub controller: fn(&EnvConfig) -> Box<dyn Controller>,
}

/// The reactive baseline, [`Link`]'s default controller.
pub fn reactive(env: &EnvConfig) -> Box<dyn Controller> {
    Box::new(Reactive::for_env(env))
}

impl<'a, F: FnOnce(SocketAddr) -> Address> Link<'a, F> {
    /// The SITL on `sitl_at`, the bridge on what `bridge_at` makes of it.
    pub fn new(scenario: Scenario, sitl_at: &'a str, bridge_at: F) -> Self {
        Link {
            scenario,
            sitl_at,
            bridge_at,
            wait_disarmed: false,
            controller: reactive,
        }
    }
}

/// The SITL on `udpin:127.0.0.1:0`, the bridge on `udpout` to it.
pub fn udp(scenario: Scenario) -> Link<'static, impl FnOnce(SocketAddr) -> Address> {
    Link::new(scenario, "udpin:127.0.0.1:0", |a| {
        format!("udpout:{a}").parse().unwrap()
    })
}

/// Flies the mission of seed 1 of `link.scenario` (or the seed
/// `sitl_tweak` sets) with `link.controller` at speed 4 (or the speed `sitl_tweak` sets; the bridge's time
/// scale follows it): the SITL on `link.sitl_at`, the bridge on what
/// `link.bridge_at` makes of the SITL's bound address; `after` as in
/// [`mission`].
pub async fn fly<F: FnOnce(SocketAddr) -> Address>(
    link: Link<'_, F>,
    sitl_tweak: impl FnOnce(&mut SitlConfig),
    tweak: impl FnOnce(&mut BridgeConfig),
    after: impl FnOnce(SocketAddr),
) -> Run {
    let mut cfg = SitlConfig::new(link.scenario, 1);
    cfg.endpoints = vec![link.sitl_at.parse().unwrap()];
    cfg.speed = 4.0;
    sitl_tweak(&mut cfg);
    let speed = cfg.speed;
    let sitl = Sitl::bind(cfg.validated().unwrap()).await.unwrap();
    let mut state = sitl.watch();
    let sitl_addr = sitl.local_addrs()[0];
    let m = sitl.mission().clone();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(sitl.run(async move {
        let _ = stopped.await;
    }));
    let mut b = BridgeConfig::new((link.bridge_at)(sitl_addr), Goal::Local(m.goal_local));
    b.takeoff_alt_m = Some(m.takeoff_alt_m);
    b.time_scale = speed;
    b.connect_timeout = Duration::from_secs(20);
    loaded_machine_margins(&mut b);
    tweak(&mut b);
    let env = b.env.clone();
    let flight = bridge::fly(b, (link.controller)(&env), tokio::time::sleep(HANG_GUARD)).await;
    after(sitl_addr);
    if link.wait_disarmed {
        until(&mut state, |s| !s.armed).await;
    }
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
