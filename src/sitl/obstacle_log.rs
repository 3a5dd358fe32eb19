//! What the SITL makes of the OBSTACLE_DISTANCE a companion sends it
//! (`fly --forward-obstacles`): a count, and the latest messages beside
//! the true ranges of the level beams at the moment each arrived, so that a
//! test can hold the sectors against the world.

use crate::link::dialect;
use crate::observation::NUM_BEAMS;
use crate::sensing::beam_index;

/// How many of the latest messages are kept (about 100 s at 10 Hz).
pub const KEPT: usize = 1000;

/// One OBSTACLE_DISTANCE as received, with the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleSample {
    /// Simulated time of arrival, s.
    pub sim_time_s: f64,
    /// The message.
    pub message: dialect::OBSTACLE_DISTANCE_DATA,
    /// The noise-free range of each level beam (azimuths -90..90 by 30)
    /// when it arrived, m; infinite where nothing is in range.
    pub truth_m: [f32; 7],
}

/// The OBSTACLE_DISTANCE messages received.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ObstacleLog {
    /// How many arrived.
    pub received: u64,
    /// The latest [`KEPT`] of them, oldest first.
    pub samples: Vec<ObstacleSample>,
}

impl ObstacleLog {
    /// Records `message`, which arrived at `sim_time_s` while the 35 true
    /// ranges were `ranges_m` (the sensor's `max_range_m` where nothing is
    /// in range).
    pub fn record(
        &mut self,
        sim_time_s: f64,
        message: &dialect::OBSTACLE_DISTANCE_DATA,
        ranges_m: &[f32; NUM_BEAMS],
        max_range_m: f32,
    ) {
        self.received += 1;
        let truth_m = std::array::from_fn(|az| {
            let r = ranges_m[beam_index(az, 2)];
            if r >= max_range_m {
                f32::INFINITY
            } else {
                r
            }
        });
        if self.samples.len() >= KEPT {
            self.samples.remove(0);
        }
        self.samples.push(ObstacleSample {
            sim_time_s,
            message: message.clone(),
            truth_m,
        });
        tracing::debug!(
            "OBSTACLE_DISTANCE #{} ({} known sectors)",
            self.received,
            message.distances.iter().filter(|&&d| d != u16::MAX).count()
        );
    }

    /// One line for the SITL's summary.
    pub fn summary(&self) -> String {
        let Some(last) = self.samples.last() else {
            return "no OBSTACLE_DISTANCE received".into();
        };
        let m = &last.message;
        let known = m.distances.iter().filter(|&&d| d != u16::MAX).count();
        let nearest = m
            .distances
            .iter()
            .filter(|&&d| d <= m.max_distance)
            .min()
            .map_or("none in range".to_string(), |d| {
                format!("{:.2} m", f32::from(*d) / 100.0)
            });
        format!(
            "{} OBSTACLE_DISTANCE received; the last: {known} known sectors of {} deg, nearest {nearest}",
            self.received, m.increment
        )
    }
}
