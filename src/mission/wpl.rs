//! The `QGC WPL 110` text format (QGroundControl's and MAVProxy's
//! waypoint files): a header line, then one item per line, twelve
//! tab-separated fields: index, current, frame, command, param1..4,
//! latitude, longitude, altitude, autocontinue. Item 0 is the home
//! position as the file was saved (ArduPilot's convention); the bridge
//! flies from the vehicle's own home, so item 0 is skipped (docs/missions.md).

use super::{Locator, Mission, RawItem};
use crate::error::InputError;

const FIELDS: [&str; 12] = [
    "index",
    "current",
    "frame",
    "command",
    "param1",
    "param2",
    "param3",
    "param4",
    "latitude",
    "longitude",
    "altitude",
    "autocontinue",
];

/// Parses `text` (named `source` in errors).
pub fn parse(text: &str, source: &str) -> Result<Mission, InputError> {
    let err = |line: usize, why: String| InputError::Parse {
        path: source.into(),
        message: format!("line {line}: {why}"),
    };
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
    let (n, header) = lines
        .by_ref()
        .find(|(_, l)| !l.trim().is_empty())
        .ok_or_else(|| err(1, "empty file: expected the header \"QGC WPL 110\"".into()))?;
    if header.trim() != "QGC WPL 110" {
        return Err(err(
            n,
            format!("header {:?}: expected \"QGC WPL 110\"", header.trim()),
        ));
    }
    let mut raw = Vec::new();
    for (n, line) in lines.filter(|(_, l)| !l.trim().is_empty()) {
        let fields: Vec<&str> = line.split('\t').map(str::trim).collect();
        if fields.len() != FIELDS.len() {
            return Err(err(
                n,
                format!(
                    "{} tab-separated fields, expected 12 ({})",
                    fields.len(),
                    FIELDS.join(", ")
                ),
            ));
        }
        let mut v = [0.0f64; 12];
        for (i, f) in fields.iter().enumerate() {
            v[i] = f
                .parse::<f64>()
                .map_err(|_| err(n, format!("field {}: {f:?} is not a number", FIELDS[i])))?;
        }
        let int = |i: usize, max: f64| -> Result<f64, InputError> {
            if v[i].fract() == 0.0 && (0.0..=max).contains(&v[i]) {
                Ok(v[i])
            } else {
                Err(err(
                    n,
                    format!(
                        "field {}: {} is not an integer in [0, {max}]",
                        FIELDS[i], v[i]
                    ),
                ))
            }
        };
        let index = int(0, 65535.0)? as u16;
        if usize::from(index) != raw.len() {
            let want = raw.len();
            return Err(err(n, format!("field index: {index}, expected {want}")));
        }
        let item = RawItem {
            seq: index,
            frame: int(2, 255.0)? as u8,
            command: int(3, 65535.0)? as u16,
            params: [v[4], v[5], v[6], v[7], v[8], v[9], v[10]],
        };
        let at = Locator {
            source: source.into(),
            line: Some(n),
        };
        if index == 0 {
            // Home as saved: a placeholder for the count; see the module doc.
            raw.push(None);
        } else {
            raw.push(Some((item, at)));
        }
    }
    let items: Vec<(RawItem, Locator)> = raw.into_iter().flatten().collect();
    Mission::from_raw(&items, source)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::Step;

    const GOOD: &str = "QGC WPL 110\n\
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.0\t1\n\
1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t8\t1\n\
2\t0\t3\t16\t3\t0\t0\t0\t47.3979\t8.5457\t8\t1\n\
3\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1\n";

    #[test]
    fn reads_a_qgc_file_and_skips_home() {
        let m = parse(GOOD, "m.waypoints").unwrap();
        assert_eq!(m.items.len(), 3);
        assert_eq!(m.items[0].seq, 1);
        assert!(matches!(m.items[1].step, Step::Waypoint { hold_s, .. } if hold_s == 3.0));
        assert_eq!(m.items[2].step, Step::Land { at: None });
    }

    #[test]
    fn bad_lines_are_named() {
        let cases = [
            ("QGC WPL 120\n", "line 1: header"),
            (
                &GOOD.replace("\t8.5457\t", "\tx\t"),
                "line 4: field longitude",
            ),
            (
                &GOOD.replace("2\t0\t3\t16", "2\t0\t3"),
                "line 4: 11 tab-separated",
            ),
            (
                &GOOD.replace("3\t0\t3\t21", "5\t0\t3\t21"),
                "line 5: field index",
            ),
            (
                &GOOD.replace("\t16\t3\t", "\t84\t3\t"),
                "line 4: item 2, field command",
            ),
        ];
        for (text, want) in cases {
            let e = parse(text, "m.waypoints").unwrap_err().to_string();
            assert!(e.contains(want), "{e} should contain {want}");
            assert!(e.starts_with("m.waypoints: "), "{e}");
        }
    }
}
