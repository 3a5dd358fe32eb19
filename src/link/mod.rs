//! The MAVLink edge shared by the bridge and the SITL: typed connection
//! addresses, the two autopilot flavours and their mode encodings, the beam
//! layout on the wire (DISTANCE_SENSOR / OBSTACLE_DISTANCE), commands and
//! their acks, frame encoding and .tlog recording. Generated message code
//! stays in the `mavlink` crate; everything hand-written about it lives here.

pub mod address;
pub mod command;
pub mod flavour;
mod projection;
pub mod ranges;
pub mod signing;
pub mod tlog;

pub use address::{Address, AddressKind};
pub use command::{CommandArgs, SysComp};
pub use flavour::{Flavour, Mode};

/// The dialect: ardupilotmega contains every common message, so one message
/// type serves both autopilots.
pub use mavlink::dialects::ardupilotmega as dialect;

/// One MAVLink message of the dialect.
pub type Msg = dialect::MavMessage;

/// Errors of the MAVLink edge.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// A socket, port or file could not be opened.
    #[error("cannot open {address}: {source}")]
    Open {
        /// The address as given.
        address: String,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// Encodes `msg` as one MAVLink 2 frame from `(system, component)` with
/// sequence number `seq`.
pub fn encode_v2(system: u8, component: u8, seq: u8, msg: &Msg) -> Vec<u8> {
    let mut raw = mavlink::MAVLinkV2MessageRaw::new();
    raw.serialize_message(
        mavlink::MavHeader {
            system_id: u32::from(system),
            component_id: component,
            sequence: seq,
        },
        msg,
    );
    raw.raw_bytes().to_vec()
}

/// Decodes every valid MAVLink 1 or 2 frame in `bytes` (one datagram, or any
/// buffer), skipping garbage, truncated frames and bad checksums.
pub fn decode_all(bytes: &[u8]) -> Vec<(mavlink::MavHeader, Msg)> {
    let mut out = Vec::new();
    let mut reader = mavlink::MavlinkReader::new(bytes);
    loop {
        match reader.read_any_message::<Msg>() {
            Ok((h, m)) => out.push((h, m)),
            Err(mavlink::error::MessageReadError::Io(_)) => break,
            Err(_) => continue,
        }
    }
    out
}

/// Milliseconds since `start`, wrapped into a u32 as MAVLink's `time_boot_ms`.
pub fn boot_ms(start: tokio::time::Instant) -> u32 {
    (start.elapsed().as_millis() & 0xFFFF_FFFF) as u32
}

/// A STATUSTEXT with `severity` and `text` (cut to the 50 bytes that fit).
pub fn statustext(severity: dialect::MavSeverity, text: &str) -> Msg {
    let mut buf = [0u8; 50];
    let bytes = text.as_bytes();
    let n = bytes.len().min(50);
    buf[..n].copy_from_slice(&bytes[..n]);
    Msg::STATUSTEXT(dialect::STATUSTEXT_DATA {
        severity,
        text: buf.into(),
        id: 0,
        chunk_seq: 0,
    })
}

/// The text of a STATUSTEXT, up to its first NUL.
pub fn statustext_str(d: &dialect::STATUSTEXT_DATA) -> String {
    let bytes: &[u8] = d.text.as_ref();
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decode_skips_garbage_between_frames() {
        let hb = statustext(dialect::MavSeverity::MAV_SEVERITY_INFO, "hello");
        let mut bytes = vec![0xFD, 3, 0, 0, 1, 2];
        bytes.extend(encode_v2(1, 1, 7, &hb));
        bytes.extend([0xFE, 9, 9]);
        bytes.extend(encode_v2(1, 1, 8, &hb));
        let msgs = decode_all(&bytes);
        assert_eq!(msgs.len(), 2);
        let full = encode_v2(1, 1, 9, &hb);
        assert!(decode_all(&full[..full.len() - 3]).is_empty());
    }
}
