"""A scripted PX4-like autopilot in pymavlink that `navbridge fly` must
handle: arm it, take it off, stream setpoints before asking for OFFBOARD
(by timestamp), keep streaming, brake (zero velocity) while the range
messages stop, and let go when the mode changes under it. The checks are
about order and behaviour; their time windows are wide enough for a loaded
machine (the bridge streams at 20 Hz; >= 5 Hz on average is asked)."""
import argparse
import os
import math
import tempfile
import time

os.environ["MAVLINK20"] = "1"  # MAVLink 2 with extension fields, as the bridge speaks
from pymavlink import mavutil  # noqa: E402

from common import check, fail, free_udp_port, px4_to_global, start, stop

ap = argparse.ArgumentParser()
ap.add_argument("--bin", required=True)
args = ap.parse_args()
m = mavutil.mavlink

PX4_OFFBOARD = 6 << 16
PX4_HOLD = (4 << 16) | (3 << 24)
PX4_TAKEOFF = (4 << 16) | (2 << 24)
PX4_POSCTL = 3 << 16

port = free_udp_port()
tlog = os.path.join(tempfile.mkdtemp(), "flight.tlog")
link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
bridge = start(args.bin, "fly", "--connect", f"udpout:127.0.0.1:{port}", "--goal", "200,0,5",
               "--takeoff-alt", "5", "--controller", "reactive", "--trapped-after", "600", "--record", tlog,
               log=os.environ.get("PEER_LOG"))


class Vehicle:
    def __init__(self):
        self.armed = False
        self.mode = PX4_HOLD
        self.pos = [0.0, 0.0, 0.0]  # north, east, up
        self.vel = [0.0, 0.0, 0.0]
        self.yaw = 0.0
        self.climb_to = None
        self.setpoints = []  # (time, vx, vy, vz)
        self.ranges = True
        self.offboard_requests = 0
        self.offboard_asked_at = None  # when OFFBOARD was first requested
        self.boot = time.time()
        self.reposition_ack = None

    def ms(self):
        return int((time.time() - self.boot) * 1000)


v = Vehicle()


def send_telemetry(now, last):
    if now - last["hb"] >= 1.0:
        base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (m.MAV_MODE_FLAG_SAFETY_ARMED if v.armed else 0)
        link.mav.heartbeat_send(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, base, v.mode, m.MAV_STATE_ACTIVE)
        link.mav.home_position_send(473977420, 85455940, 488000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
        last["hb"] = now
    if now - last["pos"] >= 0.05:
        link.mav.local_position_ned_send(v.ms(), v.pos[0], v.pos[1], -v.pos[2], v.vel[0], v.vel[1], -v.vel[2])
        link.mav.attitude_send(v.ms(), 0, 0, v.yaw, 0, 0, 0)
        last["pos"] = now
    if v.ranges and now - last["rng"] >= 0.1:
        for i in range(35):
            az = math.radians([-90, -60, -30, 0, 30, 60, 90][i // 5])
            el = math.radians([-60, -30, 0, 30, 60][i % 5])
            cy, sy, cp, sp = math.cos(az / 2), math.sin(az / 2), math.cos(el / 2), math.sin(el / 2)
            q = [cy * cp, -sy * sp, cy * sp, sy * cp]
            dist = 1000 if i % 5 != 0 else min(1000, int(100 * v.pos[2] / 0.866) if v.pos[2] > 0.1 else 10)
            link.mav.distance_sensor_send(v.ms(), 10, 1000, dist, m.MAV_DISTANCE_SENSOR_LASER, i,
                                          m.MAV_SENSOR_ROTATION_CUSTOM, 0, 0.0, 0.0, q)
        last["rng"] = now


def handle(msg, now):
    t = msg.get_type()
    if t == "COMMAND_ACK" and msg.get_srcComponent() == 191 and msg.command == m.MAV_CMD_DO_REPOSITION:
        v.reposition_ack = msg.result
    if t == "COMMAND_LONG":
        result = m.MAV_RESULT_ACCEPTED
        if msg.command == m.MAV_CMD_COMPONENT_ARM_DISARM:
            v.armed = msg.param1 > 0.5
        elif msg.command == m.MAV_CMD_NAV_TAKEOFF:
            if not v.armed:
                result = m.MAV_RESULT_DENIED
            else:
                v.climb_to = (msg.param7 - 488.0) if not math.isnan(msg.param7) else 2.5
                v.mode = PX4_TAKEOFF
        elif msg.command == m.MAV_CMD_DO_SET_MODE:
            want = (int(msg.param2) << 16) | (int(msg.param3) << 24)
            if want == PX4_OFFBOARD:
                v.offboard_requests += 1
                if v.offboard_asked_at is None:
                    v.offboard_asked_at = now
                recent = [s for s in v.setpoints if now - s[0] < 0.5]
                if not recent:
                    result = m.MAV_RESULT_TEMPORARILY_REJECTED
                else:
                    v.mode = want
            else:
                v.mode = want
        elif msg.command in (m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAV_CMD_REQUEST_MESSAGE):
            pass
        else:
            result = m.MAV_RESULT_UNSUPPORTED
        link.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
    elif t == "SET_POSITION_TARGET_LOCAL_NED":
        v.setpoints.append((now, msg.vx, msg.vy, msg.vz))
        if v.mode == PX4_OFFBOARD:
            v.vel = [msg.vx, msg.vy, -msg.vz]
            v.yaw = msg.yaw


def run(seconds):
    """Runs the vehicle for `seconds` of wall time."""
    last = run.last
    end = time.time() + seconds
    while time.time() < end:
        now = time.time()
        send_telemetry(now, last)
        while True:
            msg = link.recv_match(blocking=False)
            if msg is None:
                break
            handle(msg, now)
        dt = now - last["step"]
        last["step"] = now
        if v.mode == PX4_TAKEOFF and v.climb_to is not None:
            v.vel = [0, 0, 1.5]
            if v.pos[2] >= v.climb_to:
                v.vel = [0, 0, 0]
                v.mode = PX4_HOLD
        elif v.mode != PX4_OFFBOARD:
            v.vel = [0, 0, 0]
        v.pos = [p + d * dt for p, d in zip(v.pos, v.vel)]
        time.sleep(0.005)


run.last = {"hb": 0.0, "pos": 0.0, "rng": 0.0, "step": time.time()}

try:
    # The bridge connects (udpout) and speaks first; wait for it to take us up.
    deadline = time.time() + 60
    while time.time() < deadline and v.mode != PX4_OFFBOARD:
        run(0.2)
    check(v.armed, "the bridge armed the vehicle")
    check(v.pos[2] > 4.5, f"the bridge took it off ({v.pos[2]:.1f} m)")
    check(v.mode == PX4_OFFBOARD, "the bridge took it into OFFBOARD")
    first_setpoint = min(t for t, *_ in v.setpoints) if v.setpoints else None
    check(first_setpoint is not None and v.offboard_asked_at is not None
          and first_setpoint < v.offboard_asked_at,
          "setpoints streamed before OFFBOARD was asked for")

    t_fly = time.time()
    run(4.0)
    window = [s for s in v.setpoints if s[0] > t_fly]
    rate = len(window) / (time.time() - t_fly)
    check(rate >= 5.0, f"setpoint stream at {rate:.1f} Hz on average (>= 5)")
    moving = [s for s in window if math.hypot(s[1], s[2]) > 0.1]
    check(len(moving) > 0, "the bridge flies forward with clear ranges")

    # Ranges stop: the bridge must brake (zero velocity) while they are stale
    # (after 0.5 s; 3 s are allowed).
    v.ranges = False
    t0 = time.time()
    run(5.0)
    late = [s for s in v.setpoints if s[0] > t0 + 3.0]
    check(len(late) >= 5, "still streaming while ranges are stale")
    check(all(abs(s[1]) < 1e-6 and abs(s[2]) < 1e-6 and abs(s[3]) < 1e-6 for s in late),
          "zero velocity while ranges are stale")
    v.ranges = True
    t1 = time.time()
    run(6.0)
    again = [s for s in v.setpoints if s[0] > t1 + 1.0 and math.hypot(s[1], s[2]) > 0.1]
    if not again:
        print([(round(s[0] - t1, 2), round(s[1], 2), round(s[2], 2)) for s in v.setpoints if s[0] > t1][::5])
    check(len(again) > 0, "moves again when ranges return")

    # A ground station moves the goal 150 m east (DO_REPOSITION to the bridge).
    gcs = mavutil.mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    lat0, lon0 = 47.397742, 8.545594
    goal_lat, goal_lon = px4_to_global((lat0, lon0), v.pos[0], 150.0)
    cmd = gcs.command_long_encode(1, 191, m.MAV_CMD_DO_REPOSITION, 0, -1, 0, 0, math.nan,
                                  goal_lat, goal_lon,
                                  488.0 + 5.0)  # param7 AMSL, as PX4 reads it (home 488 m)
    link.write(cmd.pack(gcs))
    t3 = time.time()
    acked = False
    end = time.time() + 15
    while time.time() < end and not acked:
        run(0.05)
        acked = v.reposition_ack == m.MAV_RESULT_ACCEPTED
    check(acked, "the bridge accepted DO_REPOSITION")
    run(10.0)
    east = [s for s in v.setpoints if s[0] > t3 + 5.0 and s[2] > 0.5 and abs(s[1]) < s[2]]
    check(len(east) > 0, "the bridge turned toward the new goal in the east")

    # A pilot switches to POSCTL: the bridge must stop streaming (it reacts
    # to the heartbeat at once; 1.5 s are allowed).
    v.mode = PX4_POSCTL
    run.last["hb"] = 0.0  # announce the new mode now
    t2 = time.time()
    run(3.0)
    after = [s for s in v.setpoints if s[0] > t2 + 1.5]
    check(len(after) == 0, f"setpoints stopped after the mode change ({len(after)} late)")
    check(v.mode == PX4_POSCTL and v.offboard_requests <= 3, "the bridge did not take control back")
    try:
        out, _ = bridge.communicate(timeout=15)
    except Exception:
        fail("the bridge did not exit after releasing control")
    print(out.strip(), flush=True)
    check("outcome: released" in out, "the bridge reports it released control")
    check(bridge.returncode == 1, f"exit code {bridge.returncode} (1: mission not completed)")
    # The bridge's .tlog reads back in pymavlink.
    rec = mavutil.mavlink_connection(tlog)
    kinds = {}
    while True:
        msg = rec.recv_match()
        if msg is None:
            break
        key = (msg.get_type(), msg.get_srcComponent())
        kinds[key] = kinds.get(key, 0) + 1
    check(kinds.get(("SET_POSITION_TARGET_LOCAL_NED", 191), 0) > 50, "tlog holds the bridge's setpoints")
    check(kinds.get(("DISTANCE_SENSOR", 1), 0) > 100, "tlog holds the received beams")
    check(kinds.get(("HEARTBEAT", 191), 0) > 2 and kinds.get(("HEARTBEAT", 1), 0) > 2, "tlog holds both heartbeats")
    print("PASS fake_px4", flush=True)
finally:
    stop(bridge)
