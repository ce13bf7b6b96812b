#!/usr/bin/env python3
"""The time from `hmc estop` to the plant's trip in real time (not in CI).

    python3 scripts/estop-latency.py [TRIES]     (default 20; HMC=path, OUT=dir)

Each try launches a real-time run on loopback, waits until it ticks, sends the
e-stop, and reads the plant's log: the tick it heard the e-stop at, the tick it
tripped at, and the time from the send (read before the put) to the trip's log
line. Prints each try and the p50 / max over all.
"""
import subprocess, time, os, re, json, sys, statistics, socket
HMC = os.environ.get("HMC", "target/release/hmc")
OUT = os.environ.get("OUT", "/tmp/hmc-estop")
def free_port():
    s = socket.socket(); s.bind(("127.0.0.1", 0)); p = s.getsockname()[1]; s.close(); return p
def secs_of_day(line):
    t = line.split()[0].split("T")[1].rstrip("Z"); h, m, s = t.split(":"); return int(h)*3600+int(m)*60+float(s)
delays = []; ticks = []
for i in range(int(sys.argv[1]) if len(sys.argv) > 1 else 20):
    out = os.path.join(OUT, f"run{i}"); subprocess.run(["rm", "-rf", out])
    port = free_port(); ns = f"hmc-estop-m{i}-{os.getpid()}"
    launch = subprocess.Popen([HMC, "launch", "--clock=realtime", "--duration=30", "--learning=on", f"--namespace={ns}",
                               f"--listen=tcp/127.0.0.1:{port}", f"--out={out}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    part = f"{out}/ticks.csv.partial"
    t0 = time.time()
    while not (os.path.exists(part) and os.path.getsize(part) > 40000):
        time.sleep(0.05)
        if time.time() - t0 > 30: raise SystemExit("no ticks")
    time.sleep(0.3 + (i % 7) * 0.013)
    r = subprocess.run([HMC, "estop", "--no-multicast-scouting", f"--namespace={ns}", "-e", f"tcp/127.0.0.1:{port}"], capture_output=True, text=True)
    sent = float(re.search(r"at unix time ([0-9.]+)", r.stdout).group(1))
    launch.wait(timeout=30)
    safety = json.load(open(f"{out}/safety.json"))
    log = open(f"{out}/plant.log").read().splitlines()
    trip = next(l for l in log if f"safety stop at tick {safety['tick']} " in l)
    heard = next(l for l in log if "tripping at the next check" in l)
    heard_tick = int(re.search(r" at tick (\d+)", heard).group(1))
    d = (secs_of_day(trip) - sent % 86400) % 86400
    delays.append(d * 1e3); ticks.append(safety["tick"] - heard_tick)
    print(f"try {i}: exit {launch.returncode}, heard at tick {heard_tick}, tripped at {safety['tick']}, trip logged {d*1e3:.2f} ms after the send", flush=True)
delays.sort()
print(f"p50 {statistics.median(delays):.2f} ms, max {max(delays):.2f} ms, min {min(delays):.2f} ms over {len(delays)}; trip tick - heard tick: {sorted(set(ticks))}")
