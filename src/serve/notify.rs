//! systemd's readiness and watchdog protocol (sd_notify(3)): datagrams such
//! as `READY=1`, `WATCHDOG=1`, `STATUS=...` to the socket named in
//! `$NOTIFY_SOCKET` (a path, or an abstract name starting with `@`).
//! Hand-written: it is a few lines over std's `UnixDatagram`, and the
//! crates for it either pull in libsystemd or add nothing over this. The
//! socket is non-blocking: a full receive buffer drops a notification
//! rather than stalling the daemon.

use std::time::Duration;

/// Where notifications go; silent when not started by systemd.
#[derive(Debug)]
pub struct Notifier {
    #[cfg(unix)]
    socket: Option<(
        std::os::unix::net::UnixDatagram,
        std::os::unix::net::SocketAddr,
    )>,
}

impl Notifier {
    /// From `$NOTIFY_SOCKET`; a bad value is logged and ignored (the
    /// service still runs; systemd will report the missing readiness).
    pub fn from_env() -> Notifier {
        Notifier::new(std::env::var_os("NOTIFY_SOCKET").map(|s| s.to_string_lossy().into_owned()))
    }

    /// To the socket named `name` (`None`: nowhere).
    #[cfg(unix)]
    pub fn new(name: Option<String>) -> Notifier {
        let socket = name.and_then(|n| match open(&n) {
            Ok(s) => Some(s),
            Err(e) => {
                tracing::warn!("NOTIFY_SOCKET={n}: {e}: no systemd notifications");
                None
            }
        });
        Notifier { socket }
    }

    /// Nowhere, off unix.
    #[cfg(not(unix))]
    pub fn new(_name: Option<String>) -> Notifier {
        Notifier {}
    }

    /// Sends `state` (`KEY=VALUE` lines); errors are logged.
    pub fn notify(&self, state: &str) {
        #[cfg(unix)]
        if let Some((sock, addr)) = &self.socket {
            if let Err(e) = sock.send_to_addr(state.as_bytes(), addr) {
                tracing::debug!("sd_notify {state:?}: {e}");
            }
        }
        #[cfg(not(unix))]
        let _ = state;
    }
}

#[cfg(unix)]
fn open(
    name: &str,
) -> std::io::Result<(
    std::os::unix::net::UnixDatagram,
    std::os::unix::net::SocketAddr,
)> {
    use std::os::unix::net::{SocketAddr, UnixDatagram};
    let addr = match name.strip_prefix('@') {
        #[cfg(target_os = "linux")]
        Some(abstract_name) => {
            use std::os::linux::net::SocketAddrExt;
            SocketAddr::from_abstract_name(abstract_name.as_bytes())?
        }
        _ => SocketAddr::from_pathname(name)?,
    };
    let sock = UnixDatagram::unbound()?;
    // A supervisor that stops reading must never wedge the flight loop:
    // a notification that does not fit is dropped (and logged).
    sock.set_nonblocking(true)?;
    Ok((sock, addr))
}

/// Half the watchdog period systemd asks for in `$WATCHDOG_USEC` (when
/// `$WATCHDOG_PID` is unset or ours), as sd_watchdog_enabled(3) advises.
pub fn watchdog_interval() -> Option<Duration> {
    let usec: u64 = std::env::var("WATCHDOG_USEC").ok()?.parse().ok()?;
    if let Ok(pid) = std::env::var("WATCHDOG_PID") {
        if pid.parse::<u32>().ok()? != std::process::id() {
            return None;
        }
    }
    (usec > 0).then(|| Duration::from_micros(usec / 2))
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;

    #[test]
    fn datagrams_reach_a_real_socket() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let server = std::os::unix::net::UnixDatagram::bind(&path).unwrap();
        server
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let n = Notifier::new(Some(path.display().to_string()));
        n.notify("READY=1\nSTATUS=idle");
        let mut buf = [0u8; 64];
        let len = server.recv(&mut buf).unwrap();
        assert_eq!(&buf[..len], b"READY=1\nSTATUS=idle");
        // A socket that is not there is logged, never fatal.
        Notifier::new(Some("/nonexistent/notify".into())).notify("READY=1");
        Notifier::new(None).notify("READY=1");
    }
}
