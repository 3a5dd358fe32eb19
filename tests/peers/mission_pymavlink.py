"""pymavlink as an unmodified ground station against `navbridge sitl`'s
mission protocol: upload (one item request lost and repeated), download,
MISSION_SET_CURRENT and MAV_CMD_DO_SET_MISSION_CURRENT, then `navbridge fly
--mission-from-autopilot` flies the uploaded mission while the ground station
hears the bridge's MISSION_CURRENT / MISSION_ITEM_REACHED through the SITL's
routing; last, MISSION_CLEAR_ALL empties it."""
import argparse
import json
import math
import os
import re
import subprocess
import tempfile

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from common import check, fail, free_udp_port, px4_to_global, start, stop, wait_msg

ap = argparse.ArgumentParser()
ap.add_argument("--bin", required=True)
args = ap.parse_args()
m = mavutil.mavlink
SPEED = 4.0
HOME = (47.397742, 8.545594)


def to_global(n, e):
    return px4_to_global(HOME, n, e)


gcs_port, sitl_port = free_udp_port(), free_udp_port()
gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
sitl = start(args.bin, "sitl", "--scenario", "../data/short.toml", "--seed", "1", "--autopilot", "px4",
             "--mavlink", f"udpout:127.0.0.1:{gcs_port}", "--mavlink", f"udpin:127.0.0.1:{sitl_port}",
             "--speed", SPEED, "--duration", 200)
try:
    line = ""
    while "fly with:" not in line:
        line = sitl.stdout.readline()
        if not line:
            fail("the SITL printed no mission")
    goal = re.search(r"--goal ([-\d.]+),([-\d.]+),([-\d.]+) --takeoff-alt ([-\d.]+)", line)
    n, e, alt, takeoff = map(float, goal.groups())
    wait_msg(gcs, "HEARTBEAT", 20, lambda h: h.get_srcSystem() == 1 and h.get_srcComponent() == 1)
    lat, lon = to_global(n, e)
    frame = m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [
        m.MAVLink_mission_item_int_message(1, 1, 0, frame, m.MAV_CMD_NAV_TAKEOFF, 0, 1, 0, 0, 0, math.nan,
                                           0, 0, takeoff, m.MAV_MISSION_TYPE_MISSION),
        m.MAVLink_mission_item_int_message(1, 1, 1, frame, m.MAV_CMD_NAV_WAYPOINT, 0, 1, 1.0, 0, 0, math.nan,
                                           int(lat * 1e7), int(lon * 1e7), alt, m.MAV_MISSION_TYPE_MISSION),
        m.MAVLink_mission_item_int_message(1, 1, 2, m.MAV_FRAME_MISSION, m.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 1,
                                           0, 0, 0, 0, 0, 0, 0, m.MAV_MISSION_TYPE_MISSION),
    ]

    # Upload; the first request for item 1 is "lost" (not answered).
    gcs.mav.mission_count_send(1, 1, len(items), m.MAV_MISSION_TYPE_MISSION)
    ignored = False
    requests = []
    while True:
        msg = wait_msg(gcs, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 10,
                       lambda x: x.get_srcComponent() == 1)
        if msg.get_type() == "MISSION_ACK":
            check(msg.type == m.MAV_MISSION_ACCEPTED, f"upload acked ACCEPTED ({msg.type})")
            break
        if msg.get_type() != "MISSION_REQUEST_INT":
            fail("items must be requested with MISSION_REQUEST_INT")
        requests.append(msg.seq)
        if msg.seq == 1 and not ignored:
            ignored = True
            continue
        gcs.mav.send(items[msg.seq])
    check(requests.count(1) >= 2, f"a lost item is asked for again: requests {requests}")

    # Download.
    gcs.mav.mission_request_list_send(1, 1, m.MAV_MISSION_TYPE_MISSION)
    count = wait_msg(gcs, "MISSION_COUNT", 10, lambda x: x.get_srcComponent() == 1)
    check(count.count == 3, f"MISSION_COUNT {count.count}")
    got = []
    for seq in range(count.count):
        gcs.mav.mission_request_int_send(1, 1, seq, m.MAV_MISSION_TYPE_MISSION)
        got.append(wait_msg(gcs, "MISSION_ITEM_INT", 10, lambda x: x.seq == seq))
    gcs.mav.mission_ack_send(1, 1, m.MAV_MISSION_ACCEPTED, m.MAV_MISSION_TYPE_MISSION)
    check([g.command for g in got] == [i.command for i in items], "downloaded the same commands")
    check(got[1].x == items[1].x and got[1].y == items[1].y and abs(got[1].z - alt) < 1e-3,
          "downloaded the same waypoint")

    # Set current, both ways.
    gcs.mav.mission_set_current_send(1, 1, 2)
    wait_msg(gcs, "MISSION_CURRENT", 10, lambda c: c.get_srcComponent() == 1 and c.seq == 2 and c.total == 3)
    print("ok: MISSION_SET_CURRENT -> MISSION_CURRENT 2 of 3", flush=True)
    gcs.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = wait_msg(gcs, "COMMAND_ACK", 10, lambda a: a.command == m.MAV_CMD_DO_SET_MISSION_CURRENT)
    check(ack.result == m.MAV_RESULT_ACCEPTED, f"DO_SET_MISSION_CURRENT 0 accepted ({ack.result} from {ack.get_srcSystem()}/{ack.get_srcComponent()})")
    gcs.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 7, 0, 0, 0, 0, 0, 0)
    ack = wait_msg(gcs, "COMMAND_ACK", 10, lambda a: a.command == m.MAV_CMD_DO_SET_MISSION_CURRENT)
    check(ack.result == m.MAV_RESULT_DENIED, "DO_SET_MISSION_CURRENT beyond the end denied")

    # The bridge downloads and flies it.
    report = os.path.join(tempfile.mkdtemp(), "flight.json")
    fly = subprocess.Popen([args.bin, "fly", "--connect", f"udpout:127.0.0.1:{sitl_port}",
                            "--mission-from-autopilot", "--controller", "reactive", "--time-scale", str(SPEED),
                            "--heartbeat-timeout", "8", "--stale-ranges-ms", "2000", "--json", report],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    # Keep reading while it flies (an unread socket drops what the bridge sends).
    reached, current = [], set()

    def hear(timeout: float) -> None:
        msg = gcs.recv_match(type=["MISSION_ITEM_REACHED", "MISSION_CURRENT"], blocking=True, timeout=timeout)
        if msg is not None and msg.get_srcComponent() == 191:
            if msg.get_type() == "MISSION_ITEM_REACHED":
                reached.append(msg.seq)
            else:
                current.add(msg.seq)

    while fly.poll() is None:
        hear(0.2)
    # The bridge's last report leaves just before it exits and reaches us
    # through the SITL after (on a loaded machine the routing can lag the
    # exit): listen on for it, 10 s at most.
    for _ in range(50):
        if len(reached) >= 2:
            break
        hear(0.2)
    print(fly.stdout.read().strip(), flush=True)
    check(fly.returncode == 0, f"fly --mission-from-autopilot exit {fly.returncode}")
    r = json.load(open(report))
    check(r["outcome"] == "success" and r["mission"]["reached"] == [1, 2] and r["mission"]["complete"],
          f"the report: {r.get('mission')}")
    check(reached == [1, 2], f"MISSION_ITEM_REACHED from the bridge via the SITL: {reached}")
    check({1, 2} <= current, f"MISSION_CURRENT from the bridge via the SITL: {sorted(current)}")

    # Clear.
    gcs.mav.mission_clear_all_send(1, 1, m.MAV_MISSION_TYPE_MISSION)
    ack = wait_msg(gcs, "MISSION_ACK", 10, lambda a: a.get_srcComponent() == 1)
    check(ack.type == m.MAV_MISSION_ACCEPTED, "MISSION_CLEAR_ALL acked")
    gcs.mav.mission_request_list_send(1, 1, m.MAV_MISSION_TYPE_MISSION)
    count = wait_msg(gcs, "MISSION_COUNT", 10, lambda x: x.get_srcComponent() == 1)
    check(count.count == 0, "empty after clearing")
    print("PASS mission_pymavlink", flush=True)
finally:
    stop(sitl)
