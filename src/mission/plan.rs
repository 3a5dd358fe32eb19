//! QGroundControl `.plan` files (JSON, `fileType: "Plan"`): the mission's
//! `SimpleItem`s become [`RawItem`]s; `plannedHomePosition` is ignored (the
//! bridge flies from the vehicle's own home), and so are the geofence and
//! rally points. `ComplexItem`s (surveys, corridor scans) are refused with
//! their line: the bridge flies waypoints, not patterns.
//!
//! serde_json says where a syntax error is, but a parsed `Value` forgets
//! positions; [`item_lines`] finds each item's line by re-reading the
//! `items` array with serde_json's stream deserializer (hand-written
//! because serde_json's `RawValue` would need a feature that rebuilds
//! half of the dependency tree, see docs/missions.md).

use serde_json::Value;

use super::{Locator, Mission, RawItem};
use crate::error::InputError;

/// Parses `text` (named `source` in errors).
pub fn parse(text: &str, source: &str) -> Result<Mission, InputError> {
    let err = |line: Option<usize>, why: String| InputError::Parse {
        path: source.into(),
        message: match line {
            Some(l) => format!("line {l}: {why}"),
            None => why,
        },
    };
    let doc: Value = serde_json::from_str(text).map_err(|e| {
        err(
            Some(e.line()),
            format!("column {}: not a QGroundControl plan: {e}", e.column()),
        )
    })?;
    if doc.get("fileType").and_then(Value::as_str) != Some("Plan") {
        return Err(err(
            Some(1),
            "field fileType: expected \"Plan\" (a QGroundControl .plan file)".into(),
        ));
    }
    let items = doc
        .get("mission")
        .and_then(|m| m.get("items"))
        .and_then(Value::as_array)
        .ok_or_else(|| err(None, "field mission.items: missing or not an array".into()))?;
    let lines = item_lines(text, items.len());
    let mut raw = Vec::with_capacity(items.len());
    for (i, item) in items.iter().enumerate() {
        let line = lines.get(i).copied().flatten();
        let seq = u16::try_from(i).map_err(|_| err(line, "more than 65535 items".into()))?;
        let at = Locator {
            source: source.into(),
            line,
        };
        raw.push((simple_item(item, seq, &at)?, at));
    }
    Mission::from_raw(&raw, source)
}

/// One `SimpleItem` as a [`RawItem`].
fn simple_item(item: &Value, seq: u16, at: &Locator) -> Result<RawItem, InputError> {
    let kind = item.get("type").and_then(Value::as_str).unwrap_or("");
    if kind != "SimpleItem" {
        return Err(at.error(
            seq,
            "type",
            format!("{kind:?}: only SimpleItem is supported (no surveys or complex items)"),
        ));
    }
    let int = |field: &str, max: u64| -> Result<u64, InputError> {
        item.get(field)
            .and_then(Value::as_u64)
            .filter(|v| *v <= max)
            .ok_or_else(|| {
                at.error(
                    seq,
                    field,
                    format!("missing or not an integer in [0, {max}]"),
                )
            })
    };
    let command = int("command", 65535)? as u16;
    let frame = int("frame", 255)? as u8;
    let params = item
        .get("params")
        .and_then(Value::as_array)
        .filter(|p| p.len() == 7)
        .ok_or_else(|| at.error(seq, "params", "missing or not an array of 7"))?;
    let mut p = [f64::NAN; 7];
    for (k, v) in params.iter().enumerate() {
        p[k] = match v {
            Value::Null => f64::NAN,
            v => v.as_f64().ok_or_else(|| {
                at.error(
                    seq,
                    &format!("params[{k}]"),
                    format!("{v} is not a number or null"),
                )
            })?,
        };
    }
    Ok(RawItem {
        seq,
        frame,
        command,
        params: p,
    })
}

/// The line (1-based) where each of the first `n` elements of the mission's
/// `items` array starts, or `None` where it cannot be found.
fn item_lines(text: &str, n: usize) -> Vec<Option<usize>> {
    let line_of = |offset: usize| text[..offset].matches('\n').count() + 1;
    let Some(start) = items_array_start(text) else {
        return vec![None; n];
    };
    let mut out = Vec::with_capacity(n);
    let mut pos = start;
    for _ in 0..n {
        pos += text[pos..].len()
            - text[pos..]
                .trim_start_matches([' ', '\t', '\r', '\n', ','])
                .len();
        let mut values = serde_json::Deserializer::from_str(&text[pos..]).into_iter::<Value>();
        if values.next().and_then(Result::ok).is_none() {
            out.resize(n, None);
            break;
        }
        out.push(Some(line_of(pos)));
        pos += values.byte_offset();
    }
    out
}

/// Just after the `[` of `"items": [` that follows `"mission"`.
fn items_array_start(text: &str) -> Option<usize> {
    let mission = text.find("\"mission\"")?;
    let mut from = mission;
    while let Some(k) = text[from..].find("\"items\"") {
        let after = from + k + "\"items\"".len();
        let rest = text[after..].trim_start();
        if let Some(r) = rest.strip_prefix(':') {
            let r = r.trim_start();
            if r.starts_with('[') {
                return Some(text.len() - r.len() + 1);
            }
        }
        from = after;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::Step;

    const GOOD: &str = r#"{
    "fileType": "Plan",
    "groundStation": "QGroundControl",
    "version": 1,
    "geoFence": { "circles": [], "polygons": [], "version": 2 },
    "rallyPoints": { "points": [], "version": 2 },
    "mission": {
        "cruiseSpeed": 15,
        "firmwareType": 12,
        "hoverSpeed": 5,
        "plannedHomePosition": [47.397742, 8.545594, 488],
        "vehicleType": 2,
        "version": 2,
        "items": [
            {
                "autoContinue": true, "command": 22, "doJumpId": 1, "frame": 3,
                "params": [0, 0, 0, null, 0, 0, 8],
                "type": "SimpleItem"
            },
            {
                "autoContinue": true, "command": 16, "doJumpId": 2, "frame": 3,
                "params": [2, 0, 0, null, 47.3979, 8.5457, 8],
                "type": "SimpleItem"
            },
            {
                "autoContinue": true, "command": 20, "doJumpId": 3, "frame": 2,
                "params": [0, 0, 0, 0, 0, 0, 0],
                "type": "SimpleItem"
            }
        ]
    }
}"#;

    #[test]
    fn reads_a_qgc_plan() {
        let m = parse(GOOD, "m.plan").unwrap();
        assert_eq!(m.total, 3);
        assert_eq!(m.takeoff_alt(488.0), Some(8.0));
        assert!(matches!(m.items[1].step, Step::Waypoint { hold_s, .. } if hold_s == 2.0));
        assert_eq!(m.items[2].step, Step::ReturnHome);
        assert_eq!(item_lines(GOOD, 3), vec![Some(15), Some(20), Some(25)]);
    }

    #[test]
    fn bad_plans_name_line_item_and_field() {
        let cases = [
            (
                GOOD.replace("\"command\": 16", "\"command\": 84"),
                "line 20: item 1, field command",
            ),
            (
                GOOD.replace("47.3979", "\"north\""),
                "line 20: item 1, field params[4]",
            ),
            (
                GOOD.replace("\"frame\": 2,", "\"frame\": 2"),
                "line 27: column",
            ),
            (GOOD.replace("\"Plan\"", "\"Fence\""), "field fileType"),
            (
                GOOD.replacen("\"SimpleItem\"", "\"ComplexItem\"", 1),
                "line 15: item 0, field type",
            ),
            (
                GOOD.replace("[2, 0, 0, null,", "[2, 0, 0,"),
                "line 20: item 1, field params",
            ),
        ];
        for (text, want) in cases {
            let e = parse(&text, "m.plan").unwrap_err().to_string();
            assert!(e.contains(want), "{e} should contain {want}");
        }
    }
}
