"""pymavlink's decode throughput on the stream `cargo bench --bench bridge`
writes (target/bridge-bench-stream.bin): the other half of the ratio in
docs/benchmarks.md. Prints the median of 25 whole-stream passes, the
statistic `benches/bridge.rs` prints for navbridge's decoder."""
import statistics
import sys
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

path = sys.argv[1] if len(sys.argv) > 1 else "target/bridge-bench-stream.bin"
data = open(path, "rb").read()
passes = []
for _ in range(25):
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    t = time.perf_counter()
    n = 0
    for i in range(0, len(data), 4096):
        msgs = mav.parse_buffer(data[i:i + 4096])
        n += len(msgs) if msgs else 0
    dt = time.perf_counter() - t
    passes.append(dt)
median = statistics.median(passes)
print(f"pymavlink: {len(data)} bytes, {n} frames, median of 25: {median * 1e3:.1f} ms = {len(data) / median / 1e6:.2f} MB/s")
