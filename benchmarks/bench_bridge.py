"""Bridged chairs over chair-sim on loopback (issue 12): round trip, tick cost, link loss to wheels stopped,
and care-home trips driven over the bridge against the simulated chair's.

    .venv/bin/python benchmarks/bench_bridge.py            # 20 trips, 50 link losses
    .venv/bin/python benchmarks/bench_bridge.py --quick    # 6 trips, 10 link losses

- Round trip: `BridgedChair` against `wheelchair-nav chair-sim`, alternating commands at 20 Hz; from each new
  command's publication to the first odometry showing its twist (the driver's own measure).
- Tick cost: what a control tick spends in the driver (`pose()` and `command_wheel_speeds()`), bridged vs
  simulated, per chair.
- Link loss: half the losses cut the link (chair-sim closes it; nothing more can be sent, so the chair's own
  0.5 s velocity timeout stops it), half freeze the pose (the link stays up; the watchdog must send zero
  velocity within LINK_TIMEOUT_S). Measured in chair-sim's log: from the loss to the wheels standing still.
- Trips: the real service (time scale 1, 20 Hz) drives care-home trips over chair-sim, each chair on a copy of
  the plan of its own, four at a time; the simulated chair's figures are the trip's pre-flight (the same
  controller and period on the simulated chair).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import random
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine_markdown, table, write_section

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402

from floorplans import load_plan  # noqa: E402
from floorplans.planning import plan_chair, plan_gains, plan_scene  # noqa: E402
from service.control.drivers.base import LinkLost  # noqa: E402
from service.control.drivers.rosbridge import BridgeConfig, BridgedChair  # noqa: E402
from service.control.drivers.sim import SimulatedChair  # noqa: E402

PLAN = load_plan("care_home")
CHAIR = plan_chair(PLAN)
assert CHAIR is not None
SCENE = plan_scene(PLAN, plan_gains(PLAN))
LINK_TIMEOUT_S = 0.5
KEY = "bench-bridge-caregiver-key-0"


class Sim:
    def __init__(self, log: Path, pose: tuple[float, float, float], *flags: str) -> None:
        x, y, theta = pose
        eta = CHAIR.eta
        self.log = log
        self.process = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "chair-sim", "--port", "0", "--x", repr(x - eta * math.cos(theta)),
             "--y", repr(y - eta * math.sin(theta)), "--theta", repr(theta), "--log", str(log), *flags],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        assert self.process.stdout is not None
        line = self.process.stdout.readline()
        self.url = "ws://127.0.0.1:" + line.strip().rsplit(":", 1)[1]

    def events(self) -> list[dict[str, Any]]:
        return [json.loads(line) for line in self.log.read_text().splitlines() if line.strip()]

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait()


def driver_for(sim: Sim) -> BridgedChair:
    return BridgedChair(1, BridgeConfig(url=sim.url), CHAIR.wheelbase, CHAIR.wheel_radius, CHAIR.eta, LINK_TIMEOUT_S,
                        (0.0, 0.0, 0.0))


async def round_trips_and_tick_cost(work: Path, commands: int) -> dict[str, Any]:
    sim = Sim(work / "latency.jsonl", (10.0, 10.0, 0.0))
    try:
        driver = driver_for(sim)
        await driver.wait_ready()
        bridged: list[float] = []
        for k in range(commands):
            speed = 1.0 if k % 10 < 5 else 2.0  # a new command every 5 ticks: its round trip is measured
            began = time.perf_counter()
            await driver.pose()
            await driver.command_wheel_speeds(speed, speed * 0.8, 0.05)
            bridged.append(time.perf_counter() - began)
            await asyncio.sleep(0.05)
        await driver.stop()
        state = driver.link_state()
        trips = sorted(driver._round_trips)  # the driver's own measurements
        driver.close()
    finally:
        sim.kill()
    simulated = SimulatedChair(CHAIR, (10.0, 10.0, 0.0))
    sim_cost: list[float] = []
    for k in range(commands):
        began = time.perf_counter()
        await simulated.pose()
        await simulated.command_wheel_speeds(1.0 + k % 2, 1.0, 0.05)
        sim_cost.append(time.perf_counter() - began)
    return {"round_trips": trips, "state": state, "bridged_tick": statistics.median(bridged),
            "sim_tick": statistics.median(sim_cost)}


async def one_loss(work: Path, k: int, kind: str) -> float | None:
    """Drive a chair at 20 Hz as the floor loop does (watchdog included) until the link is lost; seconds
    from the loss to the wheels standing still, in chair-sim's log."""
    loss_after = 1.5 + random.Random(k).uniform(0.0, 0.05)
    flag = "--disconnect-after" if kind == "cut" else "--freeze-after"
    sim = Sim(work / f"loss-{k}.jsonl", (10.0, 10.0, 0.0), flag, f"{loss_after:.3f}")
    try:
        driver = driver_for(sim)
        await driver.wait_ready()
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            try:
                await driver.pose()
            except LinkLost:
                await driver.stop()  # zero velocity while the link is up
                break
            await driver.command_wheel_speeds(2.0, 2.0, 0.05)
            await asyncio.sleep(0.05)
        await asyncio.sleep(CHAIR_TIMEOUT_S + 0.3)
        driver.close()
    finally:
        sim.kill()
    events = sim.events()
    start = next(e["t"] for e in events if e["event"] == "listening")
    lost = next((e["t"] for e in events if e["event"] == "disconnect"), start + loss_after)
    for e in events:
        if e["t"] < lost:
            continue
        if e["event"] == "timeout_stop":
            return e["at"] - lost
        if e["event"] == "command" and e["v"] == 0 and e["omega"] == 0:
            return e["t"] - lost
    return None


CHAIR_TIMEOUT_S = 0.5
NOTES = """What this does not show: loopback is not Wi-Fi — a real link's latency, jitter and losses come from the
chair's network, and the faults chair-sim injects (tests/service/test_bridge_live.py: 100 ms ± 30 ms, 5 % drop,
2 cm / 1° odometry noise, 10 % slip) are where those are exercised. A link cut stops the chair by the base's
own velocity timeout: the service cannot reach a chair it has lost, so that timeout (0.5 s here) is a safety
duty of the chair. The pre-flight simulates the chair at its own speed limit: a slow link's speed cap (one
command carries it at most 0.25 m) makes the live trip slower than its ETA."""


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def trip_pairs(count: int) -> list[tuple[tuple[float, float, float], str]]:
    places = [(d.name, pose) for d in PLAN.destinations for pose in d.spot_poses()[:1]]
    rng = random.Random(2026)
    pairs = []
    while len(pairs) < count:
        (start_name, start), (goal_name, _) = rng.sample(places, 2)
        if start_name != goal_name:
            pairs.append(((start[0], start[1], start[2] or 0.0), goal_name))
    return pairs


def bridged_trips(work: Path, count: int) -> list[dict[str, Any]]:
    port = free_port()
    env = {**os.environ, "WHEELCHAIR_NAV_DATABASE_URL": f"sqlite:///{work / 'bench.db'}",
           "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{KEY}", "WHEELCHAIR_NAV_ACCESS_LOG": "false",
           "WHEELCHAIR_NAV_BRIDGE_HOSTS": "127.0.0.1"}
    server = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--port", str(port)], cwd=ROOT, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    headers = {"Authorization": f"Bearer {KEY}"}
    rows: list[dict[str, Any]] = []
    try:
        http = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0, headers=headers)
        for _ in range(200):
            try:
                if http.get("/healthz").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        pairs = trip_pairs(count)
        for batch_start in range(0, count, 4):
            sims, trips = [], []
            for k, (start, goal) in enumerate(pairs[batch_start:batch_start + 4], start=batch_start):
                sim = Sim(work / f"trip-{k}.jsonl", start)
                sims.append(sim)
                plan = http.post("/floorplans", json={**PLAN.to_dict(), "name": f"care home {k}"}).json()
                chair = http.post("/chairs", json={
                    "name": f"bridged-{k}", "floorplan_id": plan["id"], "driver": "rosbridge",
                    "bridge": {"url": sim.url}, "pose": dict(zip(("x", "y", "theta"), start, strict=True))}).json()
                accepted = http.post("/navigate", json={"chair_id": chair["id"], "destination": goal}).json()
                trips.append((accepted["trip_id"], start, goal))
            deadline = time.monotonic() + 400
            while time.monotonic() < deadline:
                states = [http.get(f"/trips/{trip_id}").json() for trip_id, _, _ in trips]
                if all(s["status"] in ("succeeded", "failed", "cancelled", "interrupted") for s in states):
                    break
                time.sleep(1.0)
            for (trip_id, start, goal), trip in zip(trips, states, strict=True):
                samples = http.get(f"/trips/{trip_id}/telemetry").json()["samples"]
                clearance = min((SCENE.min_clearance(s["x"], s["y"], CHAIR.protective_radius) for s in samples),
                                default=math.nan)
                duration = samples[-1]["t"] if samples else math.nan
                rows.append({"start": start, "goal": goal, "status": trip["status"], "reason": trip["reason"],
                             "time_s": duration, "sim_time_s": (trip["preflight"] or {}).get("time_s"),
                             "clearance": clearance, "sim_clearance": (trip["preflight"] or {}).get("min_clearance"),
                             "preflight": (trip["preflight"] or {}).get("status")})
            for sim in sims:
                sim.kill()
    finally:
        server.send_signal(signal.SIGKILL)
        server.wait()
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    trips_n, losses_n, commands = (6, 10, 200) if args.quick else (20, 50, 600)
    began = time.time()
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        link = asyncio.run(round_trips_and_tick_cost(work, commands))
        losses: list[tuple[str, float | None]] = []
        for k in range(losses_n):
            kind = "cut" if k % 2 == 0 else "freeze"
            losses.append((kind, asyncio.run(one_loss(work, k, kind))))
        trips = bridged_trips(work, trips_n)

    rtt = link["round_trips"]
    lines = ["## Bridged chairs over chair-sim (`benchmarks/bench_bridge.py`)", "", machine_markdown([
             f"- {len(rtt)} round trips measured, {losses_n} link losses, {trips_n} trips; "
             f"{time.time() - began:.0f} s in all"]), "",
             "Goals (issue 12): wheels stopped ≤ 0.5 s after every link loss; bridged trips arrive on the same "
             "trips as simulated ones with clearance > 0; the bridge adds ≤ 0.2 ms to a tick.", ""]
    p = (lambda q: rtt[min(len(rtt) - 1, int(q * len(rtt)))]) if rtt else (lambda q: math.nan)
    lines += ["### Link", ""]
    lines.append(table(["command→pose round trip p50", "p99", "max", "driver time per tick, bridged",
                    "simulated", "added by the bridge"],
                   [[f"{p(0.5) * 1000:.1f} ms", f"{p(0.99) * 1000:.1f} ms",
                     f"{(rtt[-1] if rtt else math.nan) * 1000:.1f} ms",
                     f"{link['bridged_tick'] * 1e6:.0f} µs", f"{link['sim_tick'] * 1e6:.0f} µs",
                     f"{(link['bridged_tick'] - link['sim_tick']) * 1000:.3f} ms"]]))
    lines += ["", "The round trip includes chair-sim's 100 Hz physics and 50 Hz odometry (up to 30 ms).", ""]
    lines += ["### Link loss to wheels stopped", ""]
    rows = []
    for kind, what in (("cut", "link cut (the chair's own 0.5 s timeout)"),
                       ("freeze", "pose frozen, link up (the watchdog's zero velocity)")):
        times = sorted(t for k, t in losses if k == kind and t is not None)
        missing = sum(1 for k, t in losses if k == kind and t is None)
        rows.append([what, str(len(times) + missing), f"{statistics.median(times):.3f} s" if times else "–",
                     f"{max(times):.3f} s" if times else "–", str(missing)])
    lines.append(table(["loss", "cases", "p50", "max", "never stopped"], rows))
    lines += ["", "### Care-home trips over the bridge", ""]
    arrived = [t for t in trips if t["status"] == "succeeded"]
    sim_arrived = [t for t in trips if t["preflight"] == "arrived"]
    ratios = [t["time_s"] / t["sim_time_s"] for t in arrived if t["sim_time_s"]]
    lines.append(table(["trips", "arrived (bridged)", "arrived (simulated)", "least clearance bridged",
                    "least clearance simulated", "median time bridged / simulated", "max"],
                   [[str(len(trips)), str(len(arrived)), str(len(sim_arrived)),
                     f"{min((t['clearance'] for t in trips), default=math.nan):.3f} m",
                     f"{min((t['sim_clearance'] or math.inf for t in trips), default=math.nan):.3f} m",
                     f"{statistics.median(ratios):.2f}" if ratios else "–",
                     f"{max(ratios):.2f}" if ratios else "–"]]))
    failed = [t for t in trips if t["status"] != "succeeded"]
    if failed:
        lines += ["", "Trips that did not arrive:", ""]
        lines += [f"- {t['start'][:2]} → {t['goal']}: {t['status']}: {t['reason']}" for t in failed]
    lines += ["", NOTES]
    write_section("bridge", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
