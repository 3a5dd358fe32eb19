//! Which messages the bridge asks the autopilot for, and how often (vehicle
//! time). Ids are the dialect's `MessageData::ID`, the same the SITL serves
//! (sitl/telemetry.rs).

use std::time::Duration;

use mavlink::MessageData;

use super::connection::Connection;
use crate::link::dialect::{
    MavCmd, MavResult, ATTITUDE_DATA, DISTANCE_SENSOR_DATA, EKF_STATUS_REPORT_DATA,
    ESTIMATOR_STATUS_DATA, EXTENDED_SYS_STATE_DATA, GLOBAL_POSITION_INT_DATA, HOME_POSITION_DATA,
    LOCAL_POSITION_NED_DATA, OBSTACLE_DISTANCE_DATA,
};

/// Message id and rate, Hz: state at the control rate, beams at the
/// sensor's, the rest slowly. Both estimator reports are asked for: PX4
/// sends ESTIMATOR_STATUS, ArduPilot EKF_STATUS_REPORT, each refuses the
/// other's.
pub const RATES: [(u32, f32); 9] = [
    (LOCAL_POSITION_NED_DATA::ID, 20.0),
    (ATTITUDE_DATA::ID, 20.0),
    (DISTANCE_SENSOR_DATA::ID, 10.0),
    (OBSTACLE_DISTANCE_DATA::ID, 10.0),
    (GLOBAL_POSITION_INT_DATA::ID, 5.0),
    (HOME_POSITION_DATA::ID, 1.0),
    (EXTENDED_SYS_STATE_DATA::ID, 2.0),
    (ESTIMATOR_STATUS_DATA::ID, 2.0),
    (EKF_STATUS_REPORT_DATA::ID, 2.0),
];

/// Asks for every stream in [`RATES`], then for HOME_POSITION at once.
/// Best effort: an autopilot may refuse a rate, which is logged. Waits for
/// acks are divided by `time_scale`; rates are in vehicle time already.
pub async fn request(conn: &Connection, time_scale: f32) {
    let wait = Duration::from_millis(500).div_f32(time_scale);
    for (id, hz) in RATES {
        let interval_us = 1e6 / hz;
        let r = conn
            .command(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
                wait,
                2,
            )
            .await;
        if r != Some(MavResult::MAV_RESULT_ACCEPTED) {
            tracing::debug!("message {id} at {hz} Hz: {r:?}");
        }
    }
    let home = [HOME_POSITION_DATA::ID as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let _ = conn
        .command(MavCmd::MAV_CMD_REQUEST_MESSAGE, home, wait, 1)
        .await;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sitl::telemetry::ids;

    #[test]
    fn the_sitl_serves_every_stream_asked_for() {
        use crate::link::Flavour;
        for (id, _) in RATES {
            let served = [Flavour::Px4, Flavour::ArduPilot].map(|f| ids::serves(id, f));
            let estimator = [ids::ESTIMATOR_STATUS, ids::EKF_STATUS_REPORT].contains(&id);
            let expected = if estimator { 1 } else { 2 };
            assert_eq!(served.iter().filter(|s| **s).count(), expected, "{id}");
        }
        // The wire ids of the protocol, as the old literals had them.
        let ids: Vec<u32> = RATES.iter().map(|r| r.0).collect();
        assert_eq!(ids, [32, 30, 132, 330, 33, 242, 245, 230, 193]);
    }
}
