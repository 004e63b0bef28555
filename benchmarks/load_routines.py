"""Every-minute routines on SQLite: does routine load cost a running trip its floor? A benchmark, not a test.

    .venv/bin/python benchmarks/load_routines.py                  # 20 chairs, 3 minutes, arrive_by
    .venv/bin/python benchmarks/load_routines.py --chairs 40 --minutes 5 --mode depart_at

The real server (``wheelchair-nav serve``, TIME_SCALE 1, SQLite, the control plane in its own process) with
N chairs on one floor of 6 m lanes. Each chair has two routines (arrive_by by default, whose ETAs are
estimated again whenever a chair moved): to the far end of its lane on even minutes and back on odd ones, so
every minute N trips are made, pre-flown, driven and written at once. Reported: the trips by status, how
many ended ``interrupted`` (the floor's lease lost: must be 0) or ``failed`` as stranded, the times the
server logged giving a floor up, and the ticks' lateness.
"""

from __future__ import annotations

import argparse
import collections
import secrets
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import _report
import httpx
from load_realtime import ROUTINE_LANE_M, setup_floor
from load_service import Server, parse_metrics


def run(chairs: int, minutes: float, mode: str = "arrive_by") -> dict[str, Any]:
    key = secrets.token_urlsafe(16)
    headers = {"Authorization": f"Bearer {key}"}
    with tempfile.TemporaryDirectory(prefix="wcn-every-minute-") as tmp:
        server = Server(Path(tmp), f"caregiver:{key}", "warning")
        try:
            with httpx.Client(base_url=server.url, headers=headers, timeout=60.0) as http:
                _, ids, _ = setup_floor(http, chairs, "every-minute", length=ROUTINE_LANE_M)
                for lane, chair in enumerate(ids):
                    for cron, destination in (("*/2 * * * *", f"end-{lane}"), ("1-59/2 * * * *", f"start-{lane}")):
                        created = http.post("/routines", json={"chair_id": chair, "destination": destination,
                                                               "mode": mode, "schedule": {"cron": cron}})
                        created.raise_for_status()
                before = parse_metrics(http.get("/metrics").text)
                started = time.monotonic()
                while time.monotonic() - started < minutes * 60:
                    time.sleep(2.0)
                after = parse_metrics(http.get("/metrics").text)
                trips: list[dict[str, Any]] = []
                offset = 0
                while True:
                    page = http.get("/trips", params={"limit": 500, "offset": offset}).json()["items"]
                    trips += page
                    if len(page) < 500:
                        break
                    offset += 500
        finally:
            server.stop()
        log = (Path(tmp) / "server.log").read_text(errors="replace")
    statuses = collections.Counter(trip["status"] for trip in trips)
    reasons = collections.Counter((trip["reason"] or "")[:90] for trip in trips
                                  if trip["status"] in ("interrupted", "failed"))
    ticks = after["wheelchair_nav_ticks_total"] - before["wheelchair_nav_ticks_total"]
    late = after["wheelchair_nav_ticks_late_total"] - before["wheelchair_nav_ticks_late_total"]
    return {"chairs": chairs, "minutes": minutes, "mode": mode, "trips": len(trips), "statuses": dict(statuses),
            "interrupted": statuses.get("interrupted", 0),
            "stranded": sum(n for reason, n in reasons.items() if reason.startswith("stranded")),
            "floors_given_up": log.count("could not renew"), "reasons": dict(reasons.most_common(5)),
            "late_share": late / max(1.0, ticks)}


def summarise(result: dict[str, Any]) -> str:
    lines = [f"{result['chairs']} chairs × 2 every-other-minute {result['mode']} routines, {result['minutes']:g} min, "
             f"SQLite: "
             f"{result['trips']} trips {result['statuses']}; interrupted {result['interrupted']}, stranded "
             f"{result['stranded']}, floor given up {result['floors_given_up']} times; late ticks "
             f"{result['late_share'] * 100:.2f} %"]
    lines += [f"  {n} × {reason}" for reason, n in result["reasons"].items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--chairs", type=int, default=20)
    parser.add_argument("--minutes", type=float, default=3.0)
    parser.add_argument("--mode", choices=["arrive_by", "depart_at"], default="arrive_by")
    parser.add_argument("--quick", action="store_true", help="10 chairs, 2 minutes")
    parser.add_argument("--no-write", action="store_true")
    arguments = parser.parse_args(argv)
    if arguments.quick:
        arguments.chairs, arguments.minutes = 10, 2.0
    result = run(arguments.chairs, arguments.minutes, arguments.mode)
    text = summarise(result)
    print(text)
    if not arguments.no_write:
        _report.write_section("routines-sqlite", "\n".join([
            "## Every-minute routines on SQLite (`benchmarks/load_routines.py`)", "",
            _report.machine_markdown(), "", "```", text, "```"]))
    return 0 if result["interrupted"] == 0 and result["stranded"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
