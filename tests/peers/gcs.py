"""pymavlink as an unmodified ground station against `navbridge sitl`, in
one autopilot flavour (--autopilot px4|ardupilot): telemetry, the 35 beams,
commands and acks, message intervals, arming, takeoff, velocity setpoints
in OFFBOARD/GUIDED, the setpoint-loss rule of each flavour, landing."""
import argparse
import os
import math
import time

os.environ["MAVLINK20"] = "1"  # MAVLink 2 with extension fields, as the bridge speaks
from pymavlink import mavutil  # noqa: E402

from common import check, fail, free_udp_port, start, stop, wait_msg

ap = argparse.ArgumentParser()
ap.add_argument("--bin", required=True)
ap.add_argument("--autopilot", choices=["px4", "ardupilot"], required=True)
args = ap.parse_args()

SPEED = 4.0
port = free_udp_port()
gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
sitl = start(args.bin, "sitl", "--env", "I", "--seed", "3", "--autopilot", args.autopilot,
             "--mavlink", f"udpout:127.0.0.1:{port}", "--speed", SPEED, "--duration", 150)
m = mavutil.mavlink
try:
    hb = wait_msg(gcs, "HEARTBEAT", 20, lambda h: h.get_srcSystem() == 1 and h.get_srcComponent() == 1)
    want = m.MAV_AUTOPILOT_PX4 if args.autopilot == "px4" else m.MAV_AUTOPILOT_ARDUPILOTMEGA
    check(hb.autopilot == want, f"heartbeat autopilot id {hb.autopilot}")
    check(hb.type == m.MAV_TYPE_QUADROTOR, "quadrotor")
    check(not (hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED), "starts disarmed")
    gcs.target_system, gcs.target_component = 1, 1

    seen = set()
    beams = {}
    deadline = time.time() + 20
    names = ["SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
             "HOME_POSITION", "BATTERY_STATUS", "DISTANCE_SENSOR", "OBSTACLE_DISTANCE"]
    # Each flavour's own estimator report (docs/deploy.md, "The estimator's word").
    estimator = "ESTIMATOR_STATUS" if args.autopilot == "px4" else "EKF_STATUS_REPORT"
    names.append(estimator)
    reports = []
    while time.time() < deadline and (len(seen) < len(names) or len(beams) < 35):
        msg = gcs.recv_match(type=names, blocking=True, timeout=0.5)
        if msg is None:
            continue
        seen.add(msg.get_type())
        if msg.get_type() == "DISTANCE_SENSOR":
            beams[msg.id] = msg
        if msg.get_type() == estimator:
            reports.append(msg)
    check(seen == set(names), f"all telemetry streams: {sorted(seen)}")
    horiz = m.ESTIMATOR_POS_HORIZ_REL | m.ESTIMATOR_POS_HORIZ_ABS
    check(all(r.flags & horiz == horiz for r in reports), f"{estimator} owns the horizontal position")
    if args.autopilot == "px4":
        check(all(r.pos_horiz_accuracy == 0.0 for r in reports), "the ideal estimate claims 0 m")
    check(sorted(beams) == list(range(35)), "35 DISTANCE_SENSOR ids 0..34")
    b17 = beams[17]
    check(b17.orientation == m.MAV_SENSOR_ROTATION_CUSTOM and abs(b17.quaternion[0] - 1.0) < 1e-6,
          "beam 17 is CUSTOM with the identity quaternion (straight ahead)")
    check(all(abs(sum(q * q for q in b.quaternion) - 1.0) < 1e-4 for b in beams.values()), "unit quaternions")

    def command(cmd, *params, expect=m.MAV_RESULT_ACCEPTED):
        p = list(params) + [0.0] * (7 - len(params))
        gcs.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = wait_msg(gcs, "COMMAND_ACK", 10, lambda a: a.command == cmd)
        check(ack.result == expect, f"command {cmd} -> result {ack.result} (want {expect})")
        return ack

    command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    av = wait_msg(gcs, "AUTOPILOT_VERSION", 10)
    check(av.capabilities & m.MAV_PROTOCOL_CAPABILITY_MAVLINK2, "AUTOPILOT_VERSION says MAVLink 2")
    command(m.MAV_CMD_DO_SET_ROI_LOCATION, expect=m.MAV_RESULT_UNSUPPORTED)

    # Message interval: ATTITUDE at 2 Hz of vehicle time (time_boot_ms).
    command(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ATTITUDE, 500000)
    wait_msg(gcs, "ATTITUDE", 5)
    stamps = [wait_msg(gcs, "ATTITUDE", 10).time_boot_ms for _ in range(4)]
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    check(all(400 <= g <= 600 for g in gaps), f"ATTITUDE every ~500 ms of vehicle time: {gaps}")
    command(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ATTITUDE, 50000)

    def mode_of(h):
        return h.custom_mode

    if args.autopilot == "ardupilot":
        command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)  # GUIDED
        wait_msg(gcs, "HEARTBEAT", 10, lambda h: h.get_srcComponent() == 1 and h.custom_mode == 4)
    command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    wait_msg(gcs, "HEARTBEAT", 10, lambda h: h.get_srcComponent() == 1 and h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
    print("ok: armed", flush=True)
    if args.autopilot == "px4":
        command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)  # NaN: default altitude
        target = None
    else:
        command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 6.0)
        target = 6.0
    pos = wait_msg(gcs, "LOCAL_POSITION_NED", 60,
                   lambda p: -p.z > (target - 0.3 if target else 2.0) and abs(p.vz) < 0.05)
    check(-pos.z > 2.0, f"took off to {-pos.z:.1f} m")
    if args.autopilot == "px4":
        hold = (4 << 16) | (3 << 24)
        wait_msg(gcs, "HEARTBEAT", 10, lambda h: h.get_srcComponent() == 1 and h.custom_mode == hold)
        print("ok: PX4 holds after takeoff (AUTO.LOITER)", flush=True)

    mask = 0b1001_1100_0111  # velocity + yaw

    def setpoint(vn, ve):
        gcs.mav.set_position_target_local_ned_send(0, 1, 1, m.MAV_FRAME_LOCAL_NED, mask,
                                                   0, 0, 0, vn, ve, 0, 0, 0, 0, 0.0, 0)

    def streaming(vn, types, timeout, cond):
        """Streams a setpoint at 20 Hz until a message of `types` meets `cond`."""
        deadline = time.time() + timeout
        while time.time() < deadline:
            setpoint(vn, 0.0)
            end = time.time() + 0.05
            while time.time() < end:
                msg = gcs.recv_match(type=types, blocking=True, timeout=0.01)
                if msg is not None and cond(msg):
                    return msg
        fail(f"no {types} while streaming within {timeout} s")

    if args.autopilot == "px4":
        # OFFBOARD is refused without a stream, granted with one.
        command(m.MAV_CMD_DO_SET_MODE, 1, 6, 0, expect=m.MAV_RESULT_TEMPORARILY_REJECTED)
        streaming(0.0, "LOCAL_POSITION_NED", 2, lambda p: True)
        gcs.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        ack = streaming(0.0, "COMMAND_ACK", 10, lambda a: a.command == m.MAV_CMD_DO_SET_MODE)
        check(ack.result == m.MAV_RESULT_ACCEPTED, "OFFBOARD granted while setpoints stream")
        streaming(0.0, "HEARTBEAT", 10, lambda h: h.get_srcComponent() == 1 and h.custom_mode == 6 << 16)
    start_pos = streaming(0.0, "LOCAL_POSITION_NED", 5, lambda p: True)
    moved = streaming(1.0, "LOCAL_POSITION_NED", 30, lambda p: p.x - start_pos.x > 2.0)
    check(moved.x - start_pos.x > 2.0, f"velocity setpoints move the vehicle north ({moved.x - start_pos.x:.1f} m)")
    # Setpoints stop: PX4 leaves OFFBOARD for hold; ArduPilot stops in GUIDED.
    if args.autopilot == "px4":
        wait_msg(gcs, "HEARTBEAT", 15, lambda h: h.get_srcComponent() == 1 and h.custom_mode == hold)
        print("ok: PX4 left OFFBOARD for hold when setpoints stopped", flush=True)
    else:
        wait_msg(gcs, "LOCAL_POSITION_NED", 15, lambda p: abs(p.vx) < 1e-3 and abs(p.vy) < 1e-3)
        hb = wait_msg(gcs, "HEARTBEAT", 5, lambda h: h.get_srcComponent() == 1)
        check(hb.custom_mode == 4, "ArduPilot stopped but stays GUIDED after the timeout")
    command(m.MAV_CMD_NAV_LAND)
    wait_msg(gcs, "EXTENDED_SYS_STATE", 90, lambda e: e.landed_state == m.MAV_LANDED_STATE_ON_GROUND)
    wait_msg(gcs, "HEARTBEAT", 20, lambda h: h.get_srcComponent() == 1 and not (h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED))
    print("ok: landed and disarmed", flush=True)
    print(f"PASS gcs {args.autopilot}", flush=True)
finally:
    stop(sitl)
