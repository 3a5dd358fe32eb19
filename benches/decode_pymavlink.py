"""pymavlink's decode throughput on the stream `cargo bench --bench bridge`
writes (target/bridge-bench-stream.bin): the other half of the ratio in
docs/benchmarks.md."""
import sys
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

path = sys.argv[1] if len(sys.argv) > 1 else "target/bridge-bench-stream.bin"
data = open(path, "rb").read()
best = None
for _ in range(5):
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    t = time.perf_counter()
    n = 0
    for i in range(0, len(data), 4096):
        msgs = mav.parse_buffer(data[i:i + 4096])
        n += len(msgs) if msgs else 0
    dt = time.perf_counter() - t
    best = dt if best is None or dt < best else best
print(f"pymavlink: {len(data)} bytes, {n} frames, best of 5: {best * 1e3:.1f} ms = {len(data) / best / 1e6:.2f} MB/s")
