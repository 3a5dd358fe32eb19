"""Helpers shared by the peer tests: start navbridge processes, free ports,
wait for messages with a deadline (deadlines guard against hangs; they are
never the thing under test)."""
import math
import os
import socket
import subprocess
import sys
import time


def free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def free_tcp_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def start(binary, *args, log=None):
    cmd = [binary, *map(str, args)]
    print("$", " ".join(cmd), flush=True)
    env = dict(os.environ)
    env.setdefault("RUST_LOG", "info")
    out = open(log, "w") if log else subprocess.DEVNULL
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=out, text=True, env=env)


def wait_msg(conn, types, timeout, cond=None):
    """The next message of `types` (satisfying `cond`) or fail after `timeout` s."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        m = conn.recv_match(type=types, blocking=True, timeout=0.5)
        if m is None:
            continue
        if cond is None or cond(m):
            return m
    fail(f"no {types} within {timeout} s")


def fail(why):
    print("FAIL:", why, flush=True)
    sys.exit(1)


def check(ok, what):
    if not ok:
        fail(what)
    print("ok:", what, flush=True)


def stop(proc):
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def px4_to_global(home, north, east):
    """Latitude and longitude of a point `north`, `east` metres from `home`
    (lat, lon deg), as PX4 reprojects its local frame (azimuthal
    equidistant on a sphere of 6371 km; src/link/projection.rs)."""
    r = 6371000.0
    x, y = north / r, east / r
    c = math.hypot(x, y)
    if c == 0.0:
        return home[0], home[1]
    ref_sin, ref_cos = math.sin(math.radians(home[0])), math.cos(math.radians(home[0]))
    lat = math.asin(math.cos(c) * ref_sin + x * math.sin(c) * ref_cos / c)
    lon = math.radians(home[1]) + math.atan2(y * math.sin(c), c * ref_cos * math.cos(c) - x * ref_sin * math.sin(c))
    return math.degrees(lat), math.degrees(lon)
