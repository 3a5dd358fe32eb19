//! Mission items on the wire: a downloaded MISSION_ITEM_INT as a
//! [`RawItem`] (the SITL stores uploaded items as they came; the bridge
//! reads them with this). Latitude and longitude travel as degrees
//! × 1e7 in a global frame, as MAVLink defines.

use super::{is_global_frame, Locator, Mission, RawItem};
use crate::error::InputError;
use crate::link::dialect;

/// The [`RawItem`] a MISSION_ITEM_INT carries.
pub fn raw_item(m: &dialect::MISSION_ITEM_INT_DATA) -> RawItem {
    let frame = m.frame as u8;
    let (lat, lon) = if is_global_frame(frame) {
        (f64::from(m.x) * 1e-7, f64::from(m.y) * 1e-7)
    } else {
        (f64::from(m.x), f64::from(m.y))
    };
    RawItem {
        seq: m.seq,
        frame,
        command: m.command as u16,
        params: [
            f64::from(m.param1),
            f64::from(m.param2),
            f64::from(m.param3),
            f64::from(m.param4),
            lat,
            lon,
            f64::from(m.z),
        ],
    }
}

/// The mission downloaded as `items` over `link` (for errors).
pub fn mission_from_items(
    items: &[dialect::MISSION_ITEM_INT_DATA],
    link: &str,
) -> Result<Mission, InputError> {
    let raw: Vec<(RawItem, Locator)> = items
        .iter()
        .map(|m| {
            (
                raw_item(m),
                Locator {
                    source: format!("mission downloaded from {link}"),
                    line: None,
                },
            )
        })
        .collect();
    Mission::from_raw(&raw, &format!("mission downloaded from {link}"))
}
