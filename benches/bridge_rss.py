"""Resident memory of `navbridge fly` during a whole SITL mission: starts
`navbridge sitl` and `navbridge fly` as separate processes over loopback
UDP and samples /proc/PID/status of the bridge (VmRSS, VmHWM).

    python3 benches/bridge_rss.py [target/release/navbridge] [speed]
"""
import re
import subprocess
import sys
import time

binary = sys.argv[1] if len(sys.argv) > 1 else "target/release/navbridge"
speed = sys.argv[2] if len(sys.argv) > 2 else "4"
sitl = subprocess.Popen([binary, "sitl", "--env", "I", "--seed", "0", "--speed", speed,
                         "--mavlink", "udpin:127.0.0.1:0", "--duration", "300"],
                        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
fly_args, addr = None, None
for line in sitl.stdout:
    if "fly with:" in line:
        fly_args = line.split("fly with:")[1].split()
    if "component 1) on" in line:
        addr = line.strip().rsplit(" ", 1)[1]
        break
fly = subprocess.Popen([binary, "fly", "--connect", f"udpout:{addr}", "--time-scale", speed,
                        "--controller", "reactive", *fly_args],
                       stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
peak_rss, samples = 0, []
while fly.poll() is None:
    try:
        status = open(f"/proc/{fly.pid}/status").read()
    except FileNotFoundError:
        break
    rss = int(re.search(r"VmRSS:\s+(\d+)", status).group(1))
    hwm = int(re.search(r"VmHWM:\s+(\d+)", status).group(1))
    samples.append(rss)
    peak_rss = max(peak_rss, hwm)
    time.sleep(0.1)
out = fly.stdout.read()
sitl.terminate()
sitl.wait()
samples.sort()
print(out.strip())
if samples:
    print(f"bridge resident memory over {len(samples)} samples: median {samples[len(samples) // 2] / 1024:.1f} MiB, "
          f"peak (VmHWM) {peak_rss / 1024:.1f} MiB")
