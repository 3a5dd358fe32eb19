//! MAVLink 2 message signing on our end of a link (both `fly` and the
//! SITL): the secret key and how it is read from a file, signing every
//! frame we send, and the check of every frame we receive, with a counter
//! per reason a frame was refused.
//!
//! The cryptography and the spec's rules are the `mavlink` crate's
//! (`SigningData::sign_message` / `verify_signature`: SHA-256/48 over key,
//! frame and 48-bit timestamp; per (link id, system, component) stream the
//! timestamp must grow, a new stream may be at most a minute older than the
//! newest timestamp seen). What the crate cannot do, and this module adds:
//! an allow list of message ids accepted unsigned (the crate has one
//! all-or-nothing switch), and counting why frames are refused (the crate
//! drops them silently). Frames are therefore read raw, checked here, then
//! parsed. See docs/security.md.

use std::collections::BTreeSet;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, RwLock};

use mavlink::consts::v2::{IFLAG_SIGNED, SIGNATURE_VALUE_SIZE};
use mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavHeader, Message, SigningConfig};
use sha2::{Digest, Sha256};

use super::Msg;
use crate::error::InputError;

/// RADIO_STATUS: what radios inject without a key (the spec's example of
/// a message a system may accept unsigned).
pub const RADIO_STATUS_ID: u32 = 109;

/// SETUP_SIGNING's message id: frames that carry a key in the clear, never
/// recorded to a .tlog.
pub const SETUP_SIGNING_ID: u32 = 256;

/// A 32-byte MAVLink 2 signing key. Its `Debug` never shows the bytes.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey([u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(<secret>)")
    }
}

impl SigningKey {
    /// A key of these raw bytes.
    pub fn from_bytes(bytes: [u8; 32]) -> Self {
        SigningKey(bytes)
    }

    /// The key MAVProxy (`signing setup PASSPHRASE`) and QGroundControl
    /// derive from a passphrase: SHA-256 of its bytes.
    pub fn from_passphrase(passphrase: &str) -> Self {
        SigningKey(Sha256::digest(passphrase.as_bytes()).into())
    }

    /// The raw bytes (for SETUP_SIGNING only).
    pub fn bytes(&self) -> &[u8; 32] {
        &self.0
    }

    /// Whether this is the all-zero key (which SETUP_SIGNING uses to turn
    /// signing off, as ArduPilot does).
    pub fn is_zero(&self) -> bool {
        self.0.iter().all(|&b| b == 0)
    }

    /// Reads `--signing-key FILE` (`flag` names the flag in errors). The
    /// file must not be readable, writable or executable by group or others
    /// (mode 0600 or 0400, as ssh asks of private keys). Exactly 32 bytes:
    /// the raw key. Anything else: a passphrase, UTF-8 text whose one
    /// trailing newline (`\n` or `\r\n`) is dropped, hashed as
    /// [`from_passphrase`](Self::from_passphrase) does.
    pub fn load(flag: &str, path: &Path) -> Result<Self, InputError> {
        check_private(flag, path)?;
        let bytes = std::fs::read(path).map_err(|source| InputError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        if let Ok(raw) = <[u8; 32]>::try_from(bytes.as_slice()) {
            return Ok(SigningKey(raw));
        }
        let bad = |why: &str| InputError::invalid(flag, format!("{}: {why}", path.display()));
        let text = std::str::from_utf8(&bytes)
            .map_err(|_| bad("not 32 raw bytes and not a UTF-8 passphrase"))?;
        let text = text
            .strip_suffix("\r\n")
            .or_else(|| text.strip_suffix('\n'))
            .unwrap_or(text);
        if text.is_empty() {
            return Err(bad("empty passphrase"));
        }
        Ok(SigningKey::from_passphrase(text))
    }
}

/// Refuses a key file that group or others may access.
#[cfg(unix)]
fn check_private(flag: &str, path: &Path) -> Result<(), InputError> {
    use std::os::unix::fs::PermissionsExt;
    let meta = std::fs::metadata(path).map_err(|source| InputError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mode = meta.permissions().mode() & 0o777;
    if !meta.is_file() {
        return Err(InputError::invalid(
            flag,
            format!("{} is not a regular file", path.display()),
        ));
    }
    if mode & 0o077 != 0 {
        return Err(InputError::invalid(
            flag,
            format!(
                "{} has mode {mode:04o}: group or others may read it; chmod 600 it",
                path.display()
            ),
        ));
    }
    Ok(())
}

#[cfg(not(unix))]
fn check_private(_flag: &str, _path: &Path) -> Result<(), InputError> {
    Ok(())
}

/// Parses `--allow-unsigned ID,...` (message ids; empty: none).
pub fn parse_allow_unsigned(flag: &str, s: &str) -> Result<BTreeSet<u32>, InputError> {
    s.split(',')
        .map(str::trim)
        .filter(|p| !p.is_empty())
        .map(|p| {
            let id = p.parse::<u32>().map_err(|_| {
                InputError::invalid(flag, format!("{p:?} is not a message id (a number)"))
            })?;
            if Msg::default_message_from_id(id).is_none() {
                return Err(InputError::invalid(
                    flag,
                    format!("{id} is not a message of the ardupilotmega dialect"),
                ));
            }
            Ok(id)
        })
        .collect()
}

/// How our end of a link signs and what it accepts.
#[derive(Debug, Clone)]
pub struct SigningSetup {
    /// The shared secret.
    pub key: SigningKey,
    /// Message ids accepted unsigned (RADIO_STATUS by default).
    pub allow_unsigned: BTreeSet<u32>,
    /// Our link id in the signature (0: the one link of `fly` or the SITL).
    pub link_id: u8,
}

impl SigningSetup {
    /// `key` with the default allow list and link id 0.
    pub fn new(key: SigningKey) -> Self {
        SigningSetup {
            key,
            allow_unsigned: BTreeSet::from([RADIO_STATUS_ID]),
            link_id: 0,
        }
    }
}

/// Why a received frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Unsigned (or MAVLink 1) and not on the allow list.
    Unsigned,
    /// Signed, but not with our key (or altered on the way).
    BadSignature,
    /// Correctly signed, but its timestamp is not newer than the last one
    /// of its stream (a replay), or a new stream more than a minute old.
    Replayed,
}

impl Refusal {
    /// The counter's name.
    pub fn name(self) -> &'static str {
        match self {
            Refusal::Unsigned => "signing: unsigned",
            Refusal::BadSignature => "signing: bad signature",
            Refusal::Replayed => "signing: replayed or stale timestamp",
        }
    }
}

/// Refused frames so far, per reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RefusedCounts {
    /// Unsigned and not allowed.
    pub unsigned: u64,
    /// Wrong key or altered.
    pub bad_signature: u64,
    /// Replayed or stale.
    pub replayed: u64,
}

/// One end's signing state: the crate's `SigningData` (outgoing timestamp,
/// per-stream incoming timestamps) plus the allow list and the counters.
pub struct LinkSigning {
    data: mavlink::SigningData,
    key: SigningKey,
    allow_unsigned: BTreeSet<u32>,
    unsigned: AtomicU64,
    bad_signature: AtomicU64,
    replayed: AtomicU64,
}

impl std::fmt::Debug for LinkSigning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LinkSigning")
            .field("allow_unsigned", &self.allow_unsigned)
            .field("refused", &self.refused())
            .finish_non_exhaustive()
    }
}

impl LinkSigning {
    /// Signing state for `setup`, starting at the current time.
    pub fn new(setup: &SigningSetup) -> Self {
        // allow_unsigned = false: the crate answers "no" to every unsigned
        // frame; the allow list is applied here, before it is asked.
        let cfg = SigningConfig::new(*setup.key.bytes(), setup.link_id, true, false);
        LinkSigning {
            data: mavlink::SigningData::from_config(cfg),
            key: setup.key.clone(),
            allow_unsigned: setup.allow_unsigned.clone(),
            unsigned: AtomicU64::new(0),
            bad_signature: AtomicU64::new(0),
            replayed: AtomicU64::new(0),
        }
    }

    /// `msg` as one signed MAVLink 2 frame from `header`.
    pub fn encode(&self, header: MavHeader, msg: &Msg) -> MAVLinkV2MessageRaw {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message_for_signing(header, msg);
        self.data.sign_message(&mut raw);
        raw
    }

    /// Accepts `raw` or says why not (and counts it).
    pub fn check(&self, raw: &MAVLinkMessageRaw) -> Result<(), Refusal> {
        let r = self.judge(raw);
        if let Err(why) = r {
            let counter = match why {
                Refusal::Unsigned => &self.unsigned,
                Refusal::BadSignature => &self.bad_signature,
                Refusal::Replayed => &self.replayed,
            };
            counter.fetch_add(1, Ordering::Relaxed);
        }
        r
    }

    fn judge(&self, raw: &MAVLinkMessageRaw) -> Result<(), Refusal> {
        let v2 = match raw {
            MAVLinkMessageRaw::V2(v2) if v2.incompatibility_flags() & IFLAG_SIGNED != 0 => v2,
            _ if self.allow_unsigned.contains(&raw.message_id()) => return Ok(()),
            _ => return Err(Refusal::Unsigned),
        };
        // Tell a wrong key from a replay: the signature first (no state
        // changes), then the crate's timestamp rules (which record it).
        let mut sig = [0u8; SIGNATURE_VALUE_SIZE];
        v2.calculate_signature(self.key.bytes(), &mut sig);
        if sig != v2.signature_value() {
            return Err(Refusal::BadSignature);
        }
        if self.data.verify_signature(v2) {
            Ok(())
        } else {
            Err(Refusal::Replayed)
        }
    }

    /// The counters so far.
    pub fn refused(&self) -> RefusedCounts {
        RefusedCounts {
            unsigned: self.unsigned.load(Ordering::Relaxed),
            bad_signature: self.bad_signature.load(Ordering::Relaxed),
            replayed: self.replayed.load(Ordering::Relaxed),
        }
    }

    /// The key's bytes (for SETUP_SIGNING only).
    pub fn key_bytes(&self) -> &[u8; 32] {
        self.key.bytes()
    }
}

/// The signing timestamp of now: units of 10 µs since 2015-01-01 00:00 UTC
/// (the spec's, and the crate's clock), for SETUP_SIGNING.
pub fn timestamp_now() -> u64 {
    const EPOCH_2015_S: u64 = 1_420_070_400;
    let us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64);
    us.saturating_sub(EPOCH_2015_S * 1_000_000) / 10
}

/// Signing that can be switched on while running (the SITL, when a
/// SETUP_SIGNING arrives): `None` means unsigned frames in and out.
#[derive(Debug, Clone, Default)]
pub struct SigningSlot(Arc<RwLock<Option<Arc<LinkSigning>>>>);

impl SigningSlot {
    /// A slot holding `setup` (or nothing).
    pub fn new(setup: Option<&SigningSetup>) -> Self {
        SigningSlot(Arc::new(RwLock::new(
            setup.map(|s| Arc::new(LinkSigning::new(s))),
        )))
    }

    /// The signing in force now.
    pub fn current(&self) -> Option<Arc<LinkSigning>> {
        self.0.read().map_or(None, |g| g.clone())
    }

    /// Replaces the signing in force (`None`: off).
    pub fn set(&self, signing: Option<LinkSigning>) {
        if let Ok(mut g) = self.0.write() {
            *g = signing.map(Arc::new);
        }
    }
}

/// Whether `raw` carries a signature.
pub fn is_signed(raw: &MAVLinkMessageRaw) -> bool {
    matches!(raw, MAVLinkMessageRaw::V2(v2) if v2.incompatibility_flags() & IFLAG_SIGNED != 0)
}

/// The header of a raw frame.
pub fn raw_header(raw: &MAVLinkMessageRaw) -> MavHeader {
    MavHeader {
        system_id: raw.system_id(),
        component_id: raw.component_id(),
        sequence: raw.sequence(),
    }
}

/// Parses a raw frame into a message of the dialect (`None`: an id or a
/// field value the dialect does not know).
pub fn parse_raw(raw: &MAVLinkMessageRaw) -> Option<Msg> {
    Msg::parse(raw.version(), raw.message_id(), raw.payload()).ok()
}

/// `msg` as one MAVLink 2 frame, signed when `signing` is given.
pub fn encode(signing: Option<&LinkSigning>, header: MavHeader, msg: &Msg) -> Vec<u8> {
    match signing {
        Some(s) => s.encode(header, msg).raw_bytes().to_vec(),
        None => {
            let mut raw = MAVLinkV2MessageRaw::new();
            raw.serialize_message(header, msg);
            raw.raw_bytes().to_vec()
        }
    }
}

/// Every CRC-valid frame in `bytes` that `signing` accepts (all of them
/// without signing), parsed. Refused frames are counted in `signing`.
pub fn decode_checked(bytes: &[u8], signing: Option<&LinkSigning>) -> Vec<(MavHeader, Msg)> {
    let mut out = Vec::new();
    let mut reader = mavlink::MavlinkReader::new(bytes);
    loop {
        match reader.read_any_raw_message::<Msg>() {
            Ok(raw) => {
                if signing.is_some_and(|s| s.check(&raw).is_err()) {
                    continue;
                }
                if let Some(msg) = parse_raw(&raw) {
                    out.push((raw_header(&raw), msg));
                }
            }
            Err(mavlink::error::MessageReadError::Io(_)) => break,
            Err(_) => continue,
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::dialect;

    fn hb() -> Msg {
        Msg::HEARTBEAT(dialect::HEARTBEAT_DATA::default())
    }

    fn header(sys: u8) -> MavHeader {
        MavHeader {
            system_id: u32::from(sys),
            component_id: 1,
            sequence: 0,
        }
    }

    fn setup(byte: u8) -> SigningSetup {
        SigningSetup::new(SigningKey::from_bytes([byte; 32]))
    }

    #[test]
    fn signed_frames_pass_wrong_keys_replays_and_unsigned_do_not() {
        let tx = LinkSigning::new(&setup(7));
        let rx = LinkSigning::new(&setup(7));
        let other = LinkSigning::new(&setup(8));
        let f1 = encode(Some(&tx), header(1), &hb());
        let f2 = encode(Some(&tx), header(1), &hb());
        assert_eq!(decode_checked(&f1, Some(&rx)).len(), 1);
        assert_eq!(decode_checked(&f2, Some(&rx)).len(), 1);
        // The same frame again: a replay.
        assert!(decode_checked(&f1, Some(&rx)).is_empty());
        let wrong = encode(Some(&other), header(1), &hb());
        assert!(decode_checked(&wrong, Some(&rx)).is_empty());
        let plain = encode(None, header(1), &hb());
        assert!(decode_checked(&plain, Some(&rx)).is_empty());
        assert_eq!(
            rx.refused(),
            RefusedCounts {
                unsigned: 1,
                bad_signature: 1,
                replayed: 1
            }
        );
        // Without signing everything CRC-valid passes, signed or not.
        assert_eq!(decode_checked(&wrong, None).len(), 1);
    }

    #[test]
    fn the_allow_list_lets_radio_status_in_unsigned() {
        let rx = LinkSigning::new(&setup(1));
        let radio = Msg::RADIO_STATUS(dialect::RADIO_STATUS_DATA::default());
        assert_eq!(
            decode_checked(&encode(None, header(51), &radio), Some(&rx)).len(),
            1
        );
        assert!(decode_checked(&encode(None, header(51), &hb()), Some(&rx)).is_empty());
    }

    #[test]
    fn passphrase_is_sha256_as_mavproxy_does() {
        // python3 -c 'import hashlib; print(hashlib.sha256(b"navbridge").hexdigest())'
        let k = SigningKey::from_passphrase("navbridge");
        let hex: String = k.bytes().iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(
            hex,
            "e7a90a6f2e5e2be9a7a73c5228c0c0dfeff0786474c700b229a37177a8f8cd62"
        );
        assert_eq!(format!("{k:?}"), "SigningKey(<secret>)");
    }

    #[cfg(unix)]
    #[test]
    fn key_files_raw_passphrase_and_bad_ones() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, bytes: &[u8], mode: u32| {
            let p = dir.path().join(name);
            std::fs::write(&p, bytes).unwrap();
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
            p
        };
        let raw = write("raw.key", &[9u8; 32], 0o600);
        assert_eq!(
            SigningKey::load("--signing-key", &raw).unwrap(),
            SigningKey::from_bytes([9; 32])
        );
        let pass = write("pass.txt", b"secret words\n", 0o400);
        assert_eq!(
            SigningKey::load("--signing-key", &pass).unwrap(),
            SigningKey::from_passphrase("secret words")
        );
        let open = write("open.key", &[9u8; 32], 0o644);
        let e = SigningKey::load("--signing-key", &open).unwrap_err();
        assert!(
            e.to_string().contains("open.key") && e.to_string().contains("0644"),
            "{e}"
        );
        let empty = write("empty.txt", b"\n", 0o600);
        assert!(SigningKey::load("--signing-key", &empty)
            .unwrap_err()
            .to_string()
            .contains("empty passphrase"));
        let binary = write("bin.key", &[0xFFu8; 31], 0o600);
        assert!(SigningKey::load("--signing-key", &binary).is_err());
        let missing = dir.path().join("missing.key");
        assert!(SigningKey::load("--signing-key", &missing)
            .unwrap_err()
            .to_string()
            .contains("missing.key"));
    }

    #[test]
    fn allow_unsigned_parses_ids_and_names_bad_ones() {
        assert_eq!(
            parse_allow_unsigned("--allow-unsigned", "109, 0").unwrap(),
            BTreeSet::from([0, 109])
        );
        assert!(parse_allow_unsigned("--allow-unsigned", "")
            .unwrap()
            .is_empty());
        let e = parse_allow_unsigned("--allow-unsigned", "109,x").unwrap_err();
        assert!(e.to_string().contains("\"x\""), "{e}");
        assert!(parse_allow_unsigned("--allow-unsigned", "99999").is_err());
    }
}
