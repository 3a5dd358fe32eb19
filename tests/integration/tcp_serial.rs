//! Whole missions over the byte-stream transports: the SITL on `tcpin:` with
//! the bridge on `tcpout:` over loopback TCP and the other way round, and
//! both on `serial:` over a
//! pair of pseudo-terminals joined back to back (what `socat pty pty`
//! does, in a few lines here so that the test needs nothing installed).
//! Each flight arms, takes off, engages OFFBOARD / GUIDED and flies to the
//! goal: every command round trip of the bridge over that transport.
//! Deadlines only guard against hangs.

use crate::support;

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::OwnedFd;
use std::time::Duration;

use navbridge::bridge::{self, FlightEnd};
use navbridge::link::{Address, Flavour};
use navbridge::sitl::{Sitl, SitlConfig, SitlReport};

/// The SITL on `sitl_at`, then the bridge on what `bridge_at` makes of the
/// SITL's bound address; the mission of seed 1 at speed 4.
async fn fly_over(
    flavour: Flavour,
    sitl_at: &str,
    bridge_at: impl FnOnce(std::net::SocketAddr) -> Address,
) -> (bridge::FlightReport, SitlReport) {
    let link = support::Link::new(support::scenario(), sitl_at, bridge_at);
    let run = support::fly(link, |c| c.flavour = flavour, |_| {}, |_| {}).await;
    (run.flight.expect("flight"), run.sitl)
}

fn assert_flown(flight: &bridge::FlightReport, sitl: &SitlReport) {
    assert_eq!(flight.outcome, FlightEnd::SUCCESS, "{flight:#?}");
    assert!(sitl.reached_goal, "the simulator agrees");
    assert!(sitl.collision.is_none());
    assert!(sitl.setpoints > 50, "{} setpoints arrived", sitl.setpoints);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_mission_over_tcp() {
    let (flight, sitl) = fly_over(Flavour::Px4, "tcpin:127.0.0.1:0", |a| {
        format!("tcpout:{a}").parse().unwrap()
    })
    .await;
    assert_flown(&flight, &sitl);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_mission_over_tcp_with_the_bridge_listening() {
    // The bridge's `tcpin` waits for its client; the SITL's `tcpout`
    // connects (and retries until the bridge listens).
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let (flight, sitl) = fly_over(Flavour::Px4, &format!("tcpout:127.0.0.1:{port}"), |_| {
        format!("tcpin:127.0.0.1:{port}").parse().unwrap()
    })
    .await;
    assert_flown(&flight, &sitl);
}

/// A pseudo-terminal's master side and its slave's path.
fn pty() -> (File, String) {
    use nix::fcntl::OFlag;
    use nix::pty::{grantpt, posix_openpt, ptsname_r, unlockpt};
    let master = posix_openpt(OFlag::O_RDWR | OFlag::O_NOCTTY).unwrap();
    grantpt(&master).unwrap();
    unlockpt(&master).unwrap();
    let path = ptsname_r(&master).unwrap();
    (File::from(OwnedFd::from(master)), path)
}

/// Opens the slave at `path` raw (no echo, no line editing) and keeps it
/// open, so that the master never reads a hang-up between the users'
/// opens and closes.
fn hold_raw(path: &str) -> File {
    use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
    let f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)
        .unwrap();
    let mut t = tcgetattr(&f).unwrap();
    cfmakeraw(&mut t);
    tcsetattr(&f, SetArg::TCSANOW, &t).unwrap();
    f
}

/// Copies `from` to `to` forever (a thread; the process's end stops it).
fn relay(mut from: File, mut to: File) {
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        loop {
            match from.read(&mut buf) {
                Ok(n) if n > 0 => {
                    if to.write_all(&buf[..n]).is_err() {
                        return;
                    }
                }
                // No one on the slave side yet (EIO) or nothing read.
                _ => std::thread::sleep(Duration::from_millis(5)),
            }
        }
    });
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ardupilot_mission_over_a_serial_pseudo_terminal_pair() {
    let (a, a_path) = pty();
    let (b, b_path) = pty();
    let _held = (hold_raw(&a_path), hold_raw(&b_path));
    relay(a.try_clone().unwrap(), b.try_clone().unwrap());
    relay(b, a);
    let (flight, sitl) = fly_over(
        Flavour::ArduPilot,
        &format!("serial:{a_path}:921600"),
        |_| format!("serial:{b_path}:921600").parse().unwrap(),
    )
    .await;
    assert_flown(&flight, &sitl);
    assert_eq!(flight.autopilot, "ardupilot");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missing_serial_device_fails_the_bind_with_its_name() {
    let mut cfg = SitlConfig::new(support::scenario(), 1);
    cfg.endpoints = vec!["serial:/dev/navbridge-no-such-tty:57600".parse().unwrap()];
    let e = Sitl::bind(cfg.validated().unwrap())
        .await
        .err()
        .expect("refused");
    assert!(e.to_string().contains("navbridge-no-such-tty"), "{e}");
}
