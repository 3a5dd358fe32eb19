//! MAVLink 2 signing between `fly` and the SITL over real UDP (issue 10,
//! item 1): a signed mission with nothing refused; SETUP_SIGNING handing
//! the key to a SITL that had none, which then refuses unsigned frames; a
//! wrong key refused; and the command line's bad-input cases (exit 2).
//! pymavlink interop is tests/peers/signing_peer.py.

use crate::support;

use std::net::UdpSocket;
use std::process::Command;

use navbridge::bridge::BridgeError;
use navbridge::link::signing::{SigningKey, SigningSetup};
use navbridge::link::{encode_v2, Msg};
use support::{assert_success, mission};

fn setup(passphrase: &str) -> SigningSetup {
    SigningSetup::new(SigningKey::from_passphrase(passphrase))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_signed_mission_flies_and_nothing_is_refused() {
    let r = mission(
        None,
        |s| s.signing = Some(setup("correct horse")),
        |b| b.trust.signing = Some(setup("correct horse")),
        |_| {},
    )
    .await;
    let f = assert_success(&r);
    assert_eq!(r.sitl.signing_refused, Default::default());
    assert!(
        !f.rejected.keys().any(|k| k.starts_with("signing")),
        "{:?}",
        f.rejected
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn setup_signing_hands_the_key_to_the_sitl_which_then_refuses_unsigned() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("flight.tlog");
    let t = tlog.clone();
    let r = mission(
        None,
        |_| {},
        |b| {
            b.trust.signing = Some(setup("handed over"));
            b.trust.setup_signing = true;
            b.record = Some(t);
        },
        |sitl| {
            // An unsigned ground station after the flight: refused.
            let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
            let hb = Msg::HEARTBEAT(Default::default());
            for seq in 0..5 {
                gcs.send_to(&encode_v2(255, 190, seq, &hb), sitl).unwrap();
            }
        },
    )
    .await;
    let f = assert_success(&r);
    // The .tlog holds the signed flight but never the key.
    let bytes = std::fs::read(&tlog).unwrap();
    let key = SigningKey::from_passphrase("handed over");
    assert!(bytes.len() > 10_000);
    assert!(
        !bytes.windows(32).any(|w| w == key.bytes()),
        "the key is in the .tlog"
    );
    assert!(r.sitl.signing_refused.unsigned >= 1, "{:?}", r.sitl);
    assert_eq!(r.sitl.signing_refused.bad_signature, 0);
    assert!(
        !f.rejected.keys().any(|k| k.starts_with("signing")),
        "{:?}",
        f.rejected
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_wrong_key_is_refused() {
    let r = mission(
        None,
        |s| s.signing = Some(setup("theirs")),
        |b| {
            b.trust.signing = Some(setup("ours"));
            b.connect_timeout = std::time::Duration::from_secs(8);
        },
        |_| {},
    )
    .await;
    let e = r.flight.expect_err("no heartbeat gets through");
    assert!(matches!(e, BridgeError::NoHeartbeat { .. }), "{e}");
    assert!(r.sitl.signing_refused.bad_signature >= 1, "{:?}", r.sitl);
    assert_eq!(r.sitl.setpoints, 0);
}

/// Runs the binary; returns (exit code, stderr).
fn navbridge(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_navbridge"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[cfg(unix)]
#[test]
fn bad_keys_and_flags_exit_2_naming_what() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("shared.key");
    std::fs::write(&key, [7u8; 32]).unwrap();
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
    let k = key.to_str().unwrap();
    let goal = ["--goal", "1,2,3", "--connect-timeout", "1"];
    let (code, err) = navbridge(&[&["fly", "--signing-key", k][..], &goal].concat());
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("shared.key") && err.contains("0644"), "{err}");
    assert!(!err.contains("070707"), "the key is never printed");
    let (code, err) = navbridge(&["sitl", "--signing-key", k, "--duration", "1"]);
    assert_eq!(code, 2, "{err}");
    // The daemon takes fly's trust flags, with the same checks.
    let (code, err) = navbridge(&["serve", "--signing-key", k, "--connect-timeout", "1"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("shared.key") && err.contains("0644"), "{err}");
    let (code, err) = navbridge(&["serve", "--target-system", "0"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--target-system"), "{err}");
    let missing = dir.path().join("missing.key");
    let (code, err) = navbridge(&["demo", "--signing-key", missing.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("missing.key"), "{err}");
    let (code, err) = navbridge(&[&["fly", "--setup-signing"][..], &goal].concat());
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--setup-signing"), "{err}");
    let (code, err) = navbridge(&[&["fly", "--allow-unsigned", "109,radio"][..], &goal].concat());
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--allow-unsigned"), "{err}");
}
