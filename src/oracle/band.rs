//! The flight band: the altitudes an oracle path may use.

use crate::world::Scenario;

/// Lowest and highest altitude of the path's centre line, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    /// Lowest altitude, m.
    pub lo: f32,
    /// Highest altitude, m.
    pub hi: f32,
}

impl Band {
    /// The band missions of `scenario` are flown in: its mission altitude
    /// range (the range starts and goals are drawn from). A scenario
    /// ceiling or operating band, where one exists, belongs here.
    pub fn of(scenario: &Scenario) -> Band {
        let a = &scenario.mission.altitude_m;
        Band {
            lo: a.lo(),
            hi: a.hi(),
        }
    }
}
