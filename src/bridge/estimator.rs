//! What the autopilot's estimator says of its own position estimate, from
//! ESTIMATOR_STATUS (PX4) or EKF_STATUS_REPORT (ArduPilot), in one shape.
//! The controller flies on the estimate and `fly` judges arrival on it, so
//! the safety rules brake while the estimator disowns its horizontal
//! position (docs/deploy.md, "The estimator's word"), and the flight report
//! carries the accuracy PX4 claims for it.

use serde::Serialize;

use crate::link::dialect;

/// Flag bits common to ESTIMATOR_STATUS_FLAGS and EKF_STATUS_FLAGS.
mod bits {
    /// A relative horizontal position (optical flow, vision) is valid.
    pub const POS_HORIZ_REL: u16 = 8;
    /// An absolute horizontal position (GNSS) is valid.
    pub const POS_HORIZ_ABS: u16 = 16;
    /// No aiding: the estimator holds a constant position.
    pub const CONST_POS_MODE: u16 = 128;
    /// PX4: GPS_GLITCH; ArduPilot: EKF_UNINITIALIZED.
    pub const GLITCH_OR_UNINITIALISED: u16 = 1024;
    /// PX4: ACCEL_ERROR (ArduPilot leaves the bit unused).
    pub const ACCEL_ERROR: u16 = 2048;
    /// ArduPilot: EKF_GPS_GLITCHING.
    pub const GPS_GLITCHING: u16 = 32768;
}

/// One estimator report, decoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorReport {
    /// The message it came in ("ESTIMATOR_STATUS" or "EKF_STATUS_REPORT").
    pub message: &'static str,
    /// The raw flags.
    pub flags: u16,
    /// The 1-σ horizontal accuracy the estimator claims, m (PX4 only:
    /// ArduPilot reports normalised innovation ratios, not metres).
    pub horiz_accuracy_m: Option<f32>,
}

impl EstimatorReport {
    /// PX4's ESTIMATOR_STATUS.
    pub fn from_estimator_status(d: &dialect::ESTIMATOR_STATUS_DATA) -> Self {
        EstimatorReport {
            message: "ESTIMATOR_STATUS",
            flags: d.flags.bits(),
            horiz_accuracy_m: Some(d.pos_horiz_accuracy),
        }
    }

    /// ArduPilot's EKF_STATUS_REPORT.
    pub fn from_ekf_status_report(d: &dialect::EKF_STATUS_REPORT_DATA) -> Self {
        EstimatorReport {
            message: "EKF_STATUS_REPORT",
            flags: d.flags.bits(),
            horiz_accuracy_m: None,
        }
    }

    /// Why the horizontal position is not to be flown on, if it is not:
    /// neither a relative nor an absolute horizontal position, a constant
    /// position (no aiding), or a glitch, uninitialised filter or
    /// accelerometer error.
    pub fn distrust(&self) -> Option<String> {
        use bits::*;
        let f = self.flags;
        let why = if f & (POS_HORIZ_REL | POS_HORIZ_ABS) == 0 {
            "no relative or absolute horizontal position"
        } else if f & CONST_POS_MODE != 0 {
            "constant position mode"
        } else if f & (GLITCH_OR_UNINITIALISED | ACCEL_ERROR | GPS_GLITCHING) != 0 {
            "a glitch, an uninitialised filter or an accelerometer error"
        } else {
            return None;
        };
        Some(format!(
            "the estimator disowns its horizontal position: {} flags 0x{f:04x}, {why}",
            self.message
        ))
    }
}

/// What the flight report says of the estimator.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct EstimatorSummary {
    /// The message heard ("ESTIMATOR_STATUS", "EKF_STATUS_REPORT"); `None`:
    /// the autopilot sent neither.
    pub message: Option<&'static str>,
    /// The horizontal accuracy it claimed at the end of the flight, m.
    pub horiz_accuracy_m: Option<f32>,
    /// The worst horizontal accuracy it claimed while in control, m.
    pub max_horiz_accuracy_m: Option<f32>,
    /// Control steps on which it disowned the horizontal position.
    pub disowned_steps: u64,
}

impl EstimatorSummary {
    /// Folds in the report seen at one control step.
    pub fn observe(&mut self, r: &EstimatorReport) {
        self.message = Some(r.message);
        if let Some(a) = r.horiz_accuracy_m {
            self.horiz_accuracy_m = Some(a);
            self.max_horiz_accuracy_m = Some(self.max_horiz_accuracy_m.map_or(a, |m| m.max(a)));
        }
        if r.distrust().is_some() {
            self.disowned_steps += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dialect::{EkfStatusFlags as E, EstimatorStatusFlags as S};

    fn px4(flags: S, accuracy: f32) -> EstimatorReport {
        EstimatorReport::from_estimator_status(&dialect::ESTIMATOR_STATUS_DATA {
            flags,
            pos_horiz_accuracy: accuracy,
            ..Default::default()
        })
    }

    #[test]
    fn a_horizontal_position_is_trusted_only_when_the_flags_own_it() {
        let good = S::ESTIMATOR_ATTITUDE | S::ESTIMATOR_VELOCITY_HORIZ | S::ESTIMATOR_POS_HORIZ_ABS;
        assert_eq!(px4(good, 0.4).distrust(), None);
        let flow = S::ESTIMATOR_ATTITUDE | S::ESTIMATOR_POS_HORIZ_REL;
        assert_eq!(px4(flow, 0.4).distrust(), None);
        let none = px4(S::ESTIMATOR_ATTITUDE | S::ESTIMATOR_VELOCITY_HORIZ, 0.4);
        let why = none.distrust().unwrap();
        assert!(why.contains("ESTIMATOR_STATUS flags 0x0003"), "{why}");
        assert!(px4(good | S::ESTIMATOR_GPS_GLITCH, 0.4)
            .distrust()
            .is_some());
        assert!(px4(good | S::ESTIMATOR_CONST_POS_MODE, 0.4)
            .distrust()
            .is_some());
        let ap = |flags| {
            EstimatorReport::from_ekf_status_report(&dialect::EKF_STATUS_REPORT_DATA {
                flags,
                ..Default::default()
            })
        };
        let ap_good = E::EKF_ATTITUDE | E::EKF_POS_HORIZ_REL | E::EKF_POS_HORIZ_ABS;
        assert_eq!(ap(ap_good).distrust(), None);
        assert!(ap(ap_good | E::EKF_GPS_GLITCHING).distrust().is_some());
        assert!(ap(ap_good | E::EKF_UNINITIALIZED).distrust().is_some());
        assert_eq!(ap(ap_good).horiz_accuracy_m, None);
    }

    #[test]
    fn the_summary_keeps_the_last_and_the_worst_accuracy() {
        let good = S::ESTIMATOR_POS_HORIZ_ABS;
        let mut s = EstimatorSummary::default();
        for a in [0.3, 1.2, 0.5] {
            s.observe(&px4(good, a));
        }
        s.observe(&px4(S::ESTIMATOR_ATTITUDE, 0.6));
        assert_eq!(s.message, Some("ESTIMATOR_STATUS"));
        assert_eq!(s.horiz_accuracy_m, Some(0.6));
        assert_eq!(s.max_horiz_accuracy_m, Some(1.2));
        assert_eq!(s.disowned_steps, 1);
    }
}
