"""MAVLink 2 signing interop: pymavlink's signing against `navbridge sitl
--signing-key` (the same link/signing module `fly` uses), both directions.
The key file holds a passphrase, so pymavlink's key is MAVProxy's rule,
SHA-256 of the passphrase. Checks: every frame navbridge sends verifies in
pymavlink (navbridge signs -> pymavlink verifies, no bad signature);
commands pymavlink signs are executed and acked (pymavlink signs ->
navbridge accepts); a wrongly keyed, an unsigned and a replayed frame are
refused, counted in the SITL's summary, and never acked."""
import argparse
import hashlib
import os
import re
import tempfile
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from common import check, free_udp_port, start, stop, wait_msg

ap = argparse.ArgumentParser()
ap.add_argument("--bin", required=True)
args = ap.parse_args()

PASSPHRASE = "navbridge peer test"
key = hashlib.sha256(PASSPHRASE.encode("utf-8")).digest()
tmp = tempfile.mkdtemp()
keyfile = os.path.join(tmp, "signing.key")
with open(keyfile, "w") as f:
    f.write(PASSPHRASE + "\n")
os.chmod(keyfile, 0o600)

port = free_udp_port()
gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
gcs.setup_signing(key, sign_outgoing=True)
sitl = start(args.bin, "sitl", "--env", "I", "--seed", "3", "--mavlink", f"udpout:127.0.0.1:{port}",
             "--speed", 4, "--duration", 40, "--signing-key", keyfile)
m = mavutil.mavlink
try:
    hb = wait_msg(gcs, "HEARTBEAT", 20, lambda h: h.get_srcSystem() == 1)
    check(hb.get_signed(), "the SITL's heartbeat is signed")
    for _ in range(200):
        gcs.recv_match(blocking=True, timeout=0.5)
    s = gcs.mav.signing
    check(s.goodsig_count > 100 and s.badsig_count == 0,
          f"navbridge signs, pymavlink verifies: {s.goodsig_count} good, {s.badsig_count} bad")

    def request(conn, msg_id):
        conn.mav.command_long_send(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0)

    # pymavlink signs -> navbridge accepts.
    request(gcs, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    ack = wait_msg(gcs, "COMMAND_ACK", 10, lambda a: a.command == m.MAV_CMD_REQUEST_MESSAGE)
    check(ack.result == m.MAV_RESULT_ACCEPTED and ack.get_signed(), "a signed command is accepted, the ack signed")
    wait_msg(gcs, "AUTOPILOT_VERSION", 10)

    # A wrong key, no signature, and a replay: sent on the same socket.
    wrong = mavutil.mavlink.MAVLink(gcs, srcSystem=255, srcComponent=191)
    wrong.signing.secret_key = hashlib.sha256(b"not the key").digest()
    wrong.signing.sign_outgoing = True
    wrong.signing.link_id = 3
    wrong.signing.timestamp = int((time.time() - 1420070400) * 100000)
    unsigned = mavutil.mavlink.MAVLink(gcs, srcSystem=255, srcComponent=192)
    for i in range(3):
        wrong.command_long_send(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, m.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
        unsigned.command_long_send(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, m.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
    # A correctly signed frame, captured and sent twice more.
    captured = []
    orig_write = gcs.write
    gcs.write = lambda b: (captured.append(bytes(b)), orig_write(b))[1]
    gcs.mav.command_long_send(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, m.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
    gcs.write = orig_write
    ack = wait_msg(gcs, "COMMAND_ACK", 10, lambda a: a.command == m.MAV_CMD_REQUEST_MESSAGE)
    check(ack.result == m.MAV_RESULT_ACCEPTED, "the original is accepted")
    for _ in range(2):
        gcs.write(captured[0])
    # Nothing more may be acked: collect acks for 3 s.
    extra = 0
    deadline = time.time() + 3
    while time.time() < deadline:
        a = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if a is not None and a.command == m.MAV_CMD_REQUEST_MESSAGE:
            extra += 1
    check(extra == 0, f"no refused frame was acked ({extra} acks)")
    stop(sitl)
    out = sitl.stdout.read()
    print(out)
    mm = re.search(r"signing: refused (\d+) unsigned, (\d+) bad signature, (\d+) replayed", out)
    check(mm is not None, "the SITL reports its refused frames")
    uns, bad, rep = map(int, mm.groups())
    check(uns >= 3, f"unsigned refused: {uns}")
    check(bad >= 3, f"wrong key refused: {bad}")
    check(rep >= 2, f"replays refused: {rep}")
    print("signing peer test passed")
finally:
    stop(sitl)
