"""Benchmark the headset link: simulator → server → feedback on loopback.

    armimic bench link [--seconds S] [--rate HZ] [--image-rate HZ] [--json]

The headset simulator runs in a child process (its own interpreter, like a real headset) playing
a scripted operator at 90 Hz with 640x480 JPEGs at 10 Hz on the image channel. This process runs
the server and a responder that answers every sample it reads with a feedback, as the session
engine does; a sample superseded before the responder read it (latest wins) is answered by the
server itself with a reply marked ``superseded`` (docs/protocol.md).

Every sample gets exactly one reply: samples_sent = feedback_received (processed by the
responder) + superseded_replies + lost_samples. lost_samples = samples that never got any reply
(processed or superseded) before the simulator stopped; superseded = the server's count of
superseded samples (equal to superseded_replies unless a reply was dropped). rtt_ms_* = round
trip sample sent → its processed feedback received, on the simulator's clock, over processed
replies only; superseded_rtt_ms_* = sample sent → its superseded reply (not a round trip through
the engine; None when there was none). console_ms = the server's share of a processed round trip
(sample received → feedback written, last 256). Server CPU is this process's CPU time (server +
responder threads) over the run; memory growth is the resident set size at the end minus after
a warm-up. Prints a table and one JSON line; exits 1 when a sample was lost or a message was
rejected. Figures on a shared, loaded machine are noisy (load_avg_1m is in the JSON).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import psutil

from hal.quest.config import QuestConfig
from hal.quest.responder import Responder
from hal.quest.server import HeadsetServer
from hal.quest.simulator import HeadsetSimulator
from hal.quest.sources import ScriptedOperator


def _child(args: argparse.Namespace) -> int:
    """The simulator side: run, then print its stats as one JSON line."""
    sim = HeadsetSimulator(args.url, args.token, ScriptedOperator(), rate_hz=args.rate,
                           image_rate_hz=args.image_rate, seconds=args.seconds)  # fmt: skip
    stats = sim.run()
    sup = stats.superseded_rtt_ms
    print(json.dumps({
        "sent": stats.sent, "feedback": stats.feedback, "superseded": stats.superseded,
        "lost": stats.lost, "images_sent": stats.images_sent, "errors": dict(stats.errors),
        "rtt_ms_p50": stats.percentile(50), "rtt_ms_p90": stats.percentile(90),
        "rtt_ms_p99": stats.percentile(99), "rtt_ms_max": max(stats.rtt_ms, default=None),
        "superseded_rtt_ms_p50": _percentile(sup, 50),
        "superseded_rtt_ms_max": max(sup, default=None),
        "connects": stats.connects, "done": stats.done,
    }))  # fmt: skip
    return 0


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def _rss_mb(proc: psutil.Process) -> float:
    return float(proc.memory_info().rss / 2**20)


def run(args: argparse.Namespace) -> dict[str, Any]:
    server = HeadsetServer(QuestConfig(port=0))
    server.start()
    responder = Responder(server)
    responder.start()
    proc = psutil.Process()
    cmd = [sys.executable, os.path.abspath(__file__), "--child", f"--url={server.url}",
           f"--token={server.token}", f"--seconds={args.seconds}", f"--rate={args.rate}",
           f"--image-rate={args.image_rate}"]  # fmt: skip
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        warmup = min(5.0, args.seconds / 4)
        time.sleep(warmup)
        rss_start, cpu_start, t_start = _rss_mb(proc), proc.cpu_times(), time.monotonic()
        out, _ = child.communicate(timeout=args.seconds + 60)
        cpu_end, t_end, rss_end = proc.cpu_times(), time.monotonic(), _rss_mb(proc)
    finally:
        if child.poll() is None:
            child.kill()
        responder.stop()
        health = server.health()
        server.stop()
    if child.returncode != 0 or not out.strip():
        raise RuntimeError(f"the headset simulator process failed (exit {child.returncode})")
    sim = json.loads(out.strip().splitlines()[-1])
    cpu_s = (cpu_end.user - cpu_start.user) + (cpu_end.system - cpu_start.system)
    return {
        "seconds": args.seconds, "rate_hz": args.rate, "image_rate_hz": args.image_rate,
        "rtt_ms_p50": sim["rtt_ms_p50"], "rtt_ms_p90": sim["rtt_ms_p90"],
        "rtt_ms_p99": sim["rtt_ms_p99"], "rtt_ms_max": sim["rtt_ms_max"],
        "console_ms_p50": health.console_ms_p50, "console_ms_p99": health.console_ms_p99,
        "superseded_rtt_ms_p50": sim["superseded_rtt_ms_p50"],
        "superseded_rtt_ms_max": sim["superseded_rtt_ms_max"],
        "samples_sent": sim["sent"], "feedback_received": sim["feedback"],
        "superseded_replies": sim["superseded"], "lost_samples": sim["lost"],
        "rejected_messages": health.rejected, "superseded": health.superseded,
        "seq_gaps": health.seq_gaps,
        "images_sent": sim["images_sent"], "images_received": health.images,
        "feedback_dropped": health.feedback_dropped, "sim_errors": sim["errors"],
        "server_cpu_percent": 100.0 * cpu_s / max(t_end - t_start, 1e-9),
        "rss_mb_start": rss_start, "rss_mb_end": rss_end, "rss_growth_mb": rss_end - rss_start,
        "load_avg_1m": os.getloadavg()[0], "cpus": os.cpu_count(),
    }  # fmt: skip


def _table(r: dict[str, Any]) -> str:
    def f(v: Any) -> str:
        return f"{v:.2f}" if isinstance(v, float) else str(v)

    width = max(map(len, r))
    return "\n".join(f"{k:<{width}} {f(v)}" for k, v in r.items())


def parse(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="armimic bench link", description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="duration [s] (default 60)")
    ap.add_argument("--rate", type=float, default=90.0, help="sample rate [Hz]")
    ap.add_argument("--image-rate", type=float, default=10.0, help="JPEG rate [Hz]")
    ap.add_argument("--json", action="store_true", help="print only the JSON line")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--url", help=argparse.SUPPRESS)
    ap.add_argument("--token", help=argparse.SUPPRESS)
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse(argv)
    if args.child:
        return _child(args)
    result = run(args)
    if not args.json:
        print(_table(result))
    print(json.dumps(result))
    ok = result["lost_samples"] == 0 and result["rejected_messages"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
