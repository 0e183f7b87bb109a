"""The ROS 2 driver's cost per control tick, and the latency it adds on a running system.

Run: `python benchmarks/ros2.py [--bins 360 720 1081] [--system 40]`.

Part 1 (in process, no bus): per tick, in µs (p50 / p99 over --n repetitions): a LaserScan's
decode + resample into the env's rays, an Odometry's decode + frame transform, the observation
(`ChargingBayEnv.measure` + the Observation's msgpack), the velocity command's CDR + rmw_zenoh's
attachment. Goal: the driver adds < 1 ms p99 to a tick.

Part 2 (`--system S`): the fake rmw_zenoh robot (tests/fake_ros2.py) and `srrl up --robot-driver
ros2` in realtime for S seconds; the driver's own figures at exit (run/sim-r0.json), in ms: its
work per tick, per scan sample, the observation out → the next step command in (supervisor +
actor), and the robot's scan → the cmd_vel that answers it (p50 / p99). The tick's wall time
includes the other processes' turns on the cores; its CPU time is what the driver adds.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from services.ros2.link import RosLink  # noqa: E402
from services.ros2.robot import Sensors  # noqa: E402
from shared.config.site import Site  # noqa: E402
from shared.env.charging_bay import ChargingBayEnv  # noqa: E402
from shared.transport import ros2  # noqa: E402
from shared.transport.messages import Observation, encode, wire_info  # noqa: E402
from shared.transport.ros2_types import LASER_SCAN, ODOMETRY, TWIST, Ros2Types  # noqa: E402
from tests.fake_ros2 import Base, messages  # noqa: E402


def timed(fn, n: int) -> tuple[float, float]:
    out = np.empty(n)
    for i in range(n):
        t = time.perf_counter_ns()
        fn()
        out[i] = (time.perf_counter_ns() - t) / 1e3
    return float(np.percentile(out, 50)), float(np.percentile(out, 99))


def scan_of(types: Ros2Types, raw_scan: bytes, bins: int) -> bytes:
    """The fake's scan re-sampled to `bins` bins over 360° (a real lidar's count)."""
    m = types.decode(raw_scan, LASER_SCAN)
    src = np.asarray(m.ranges)
    idx = np.linspace(0, src.size - 1, bins).round().astype(int)
    inc = 2 * np.pi / bins
    t = types.store.types[LASER_SCAN]
    msg = t(header=m.header, angle_min=-np.pi, angle_max=-np.pi + inc * (bins - 1),
            angle_increment=inc, time_increment=0.0, scan_time=0.05, range_min=m.range_min,
            range_max=m.range_max, ranges=src[idx].astype(np.float32),
            intensities=np.zeros(0, np.float32))  # fmt: skip
    return types.encode(msg, LASER_SCAN)


def per_tick(bins_list: list[int], n: int) -> None:
    site, types = Site(), Ros2Types("jazzy")
    env = ChargingBayEnv()
    env.reset(options={"bay_x": site.bay.bay_x})
    base = Base(env, (-2.0, 0.5, 0.1))
    raw_scan, raw_odom = messages(types, env, site, base, time.time_ns())
    link = RosLink(site, types, None, env.lidar)
    link.pose_type, link.cmd_type = ODOMETRY, TWIST
    sensors = Sensors()
    link.take("pose", raw_odom, sensors, 0.0)
    gid = os.urandom(16)

    def observation() -> None:
        obs, reward, term, info = env.measure(sensors.pose, sensors.speed, 0.0, sensors.distances)
        encode(Observation(robot="r0", seq=1, kind="step", obs=obs, reward=float(reward),
                           terminated=bool(term), info=wire_info(info)))  # fmt: skip

    def command() -> None:
        types.command(TWIST, 0.3, 0.1, 0.05, time.time_ns())
        ros2.attachment(1, time.time_ns(), gid)

    print(f"per tick, µs (p50 / p99 of {n}); env: {env.lidar.n_rays} rays")
    print(f"{'part':<44} {'p50':>8} {'p99':>8}")
    rows = []
    for bins in bins_list:
        raw = scan_of(types, raw_scan, bins)
        rows.append((f"scan: decode + resample ({bins} bins)",
                     *timed(lambda r=raw: link.take("scan", r, sensors, 0.0), n)))  # fmt: skip
    rows.append(("pose: Odometry decode + frame", *timed(
        lambda: link.take("pose", raw_odom, sensors, 0.0), n)))  # fmt: skip
    rows.append(("observation: measure + msgpack", *timed(observation, n)))
    rows.append(("command: Twist CDR + attachment", *timed(command, n)))
    for name, p50, p99 in rows:
        print(f"{name:<44} {p50:>8.1f} {p99:>8.1f}")
    worst = max(r[2] for r in rows[: len(bins_list)])
    total = worst + sum(r[2] for r in rows[len(bins_list) :])
    print(f"{'sum of p99s (largest scan)':<44} {'':>8} {total:>8.1f}  (goal < 1000)")


def system(seconds: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        port = 17000 + os.getpid() % 1000
        site = tmp / "site.yaml"
        site.write_text(f"ros2:\n  connect: tcp/127.0.0.1:{port}\nplatform:\n  max_speed: 2.0\n")
        py = sys.executable
        fake = subprocess.Popen([py, "-m", "tests.fake_ros2", "--listen", f"tcp/127.0.0.1:{port}",
                                 "--site", str(site)], cwd=ROOT)  # fmt: skip
        time.sleep(2)
        srrl = str(Path(py).parent / "srrl")
        up = [srrl, "up", "--robot-driver", "ros2", "--site", str(site), "--pacing", "realtime",
              "--profile", "small", "--auto-ack", "--max-steps", str(20 * seconds),
              "--out", str(tmp / "run"), "--http-port", "0"]  # fmt: skip
        try:
            subprocess.run(up, cwd=ROOT, check=True, capture_output=True, timeout=seconds + 120)
        finally:
            fake.terminate()
            fake.wait(10)
        s = json.loads((tmp / "run" / "sim-r0.json").read_text())
    print(f"\nsystem: {s['steps']} steps at 20 Hz; ms (p50 / p99 / max)")
    for name, key in (("driver work per tick (wall)", "tick_ms"),
                      ("driver work per tick (its CPU time)", "tick_cpu_ms"),
                      ("driver work per scan", "scan_ms"),
                      ("observation out → step command in", "commands_latency_ms"),
                      ("robot's scan → its cmd_vel", "scan_to_cmd_ms")):  # fmt: skip
        st = s[key]
        print(f"{name:<44} {st['latency_ms_p50']:>8.2f} {st['latency_ms_p99']:>8.2f} "
              f"{st['latency_ms_max']:>8.2f}")  # fmt: skip


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--bins", type=int, nargs="+", default=[360, 720, 1081])
    p.add_argument("--n", type=int, default=2000)
    p.add_argument("--system", type=int, default=0, metavar="S", help="seconds of a live run")
    args = p.parse_args()
    per_tick(args.bins, args.n)
    if args.system:
        system(args.system)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
