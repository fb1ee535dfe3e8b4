"""Soak the console: left untouched on the mock world under tmux, with a CPU hog beside it.

    armimic bench console-soak [--minutes M] [--hogs N] [--nice N] [--keep DIR] [--json]

What a lab sees when the console is left running for hours on a machine that trains beside it:
the console runs in a detached 80x24 tmux session with a fresh home and data folder (so no HAL
config: the mock world, its scripted operator playing into the real headset link), N busy-loop
processes compete for the cores, and the screen is captured every 2 s. Nothing is typed: the
mock operator takes its episodes by itself (Y starts, X ends).

Measured:
- takes: episodes the store holds at the end (the mock operator's own takes), per minute;
- stall: the longest time the Live screen's indicator stayed in one state other than TRACKING
  with the same words (infeasible for the same reason, awaiting realign, link stale,
  connecting; figures blanked), and the longest time between the starts of two takes;
- replay: ``armimic replay --all`` of every take on the rebuilt mock world (success rate);
- rtt: the headset round trip the Session panel shows (p50/p90/max of the captures).

Prints a table and one JSON line; exits 1 when no episode was taken, when a take does not
replay at >= 90 %, or when the state line stalled for more than 30 s.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

CAPTURE_PERIOD_S = 2.0
STALL_LIMIT_S = 30.0
REPLAY_TARGET = 0.9
SESSION = "armimic-soak"
#: The Live screen's state indicator (see console/widgets/feasibility.py).
STATE_RE = re.compile(r"(TRACKING|INFEASIBLE|AWAITING REALIGN|LINK STALE|CONNECTING)[^│┃|]*")
NUMBERS_RE = re.compile(r"\d+(\.\d+)?")
#: The Session panel's link line: "headset    47 Hz  rtt 281 ms".
RTT_RE = re.compile(r"rtt\s+(\d+)\s*ms")


def _tmux(*args: str, check: bool = True) -> str:
    out = subprocess.run(["tmux", *args], capture_output=True, text=True, check=check)
    return out.stdout


def _state_line(screen: str) -> str | None:
    """The state indicator with its figures blanked (a stall keeps the words, not the numbers)."""
    for line in screen.splitlines():
        m = STATE_RE.search(line)
        if m:
            return NUMBERS_RE.sub("#", m.group(0)).strip()
    return None


def _armimic(data_dir: Path, *args: str, timeout: float = 1800) -> dict[str, Any]:
    exe = shutil.which("armimic") or str(Path(sys.executable).with_name("armimic"))
    env = {**os.environ, "ARMIMIC_DATA_DIR": str(data_dir)}
    out = subprocess.run([exe, *args, "--json"], capture_output=True, text=True, env=env,
                         timeout=timeout, check=False)  # fmt: skip
    lines = [ln for ln in out.stdout.splitlines() if ln.strip().startswith("{")]
    if not lines:
        raise RuntimeError(f"armimic {' '.join(args)} printed no JSON (rc {out.returncode}): "
                           f"{out.stderr.strip()[-400:]}")  # fmt: skip
    result: dict[str, Any] = json.loads(lines[-1])
    return result


def _hogs(n: int, nice: int) -> list[subprocess.Popen[bytes]]:
    """n busy loops at niceness ``nice`` (10: what a training the console starts runs at)."""

    def lower() -> None:
        os.nice(nice)

    loop = [sys.executable, "-c", "while True: pass"]
    return [subprocess.Popen(loop, preexec_fn=lower) for _ in range(n)]


def _longest_stuck(samples: list[tuple[float, str | None]]) -> float:
    """Longest run of one unchanged non-tracking state line [s] (no line counts as stuck too)."""
    longest, since = 0.0, 0.0
    last: str | None = "TRACKING"
    for t, line in samples:
        if line != last:
            since, last = t, line
        if last is None or not last.startswith("TRACKING"):
            longest = max(longest, t - since)
    return longest


def _pct(values: list[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]


def _longest_gap(times: list[float], start: float, end: float) -> float:
    edges = [start, *sorted(times), end]
    return max((b - a for a, b in itertools.pairwise(edges)), default=end - start)


def run(args: argparse.Namespace) -> dict[str, Any]:
    if shutil.which("tmux") is None:
        raise RuntimeError("tmux is not installed (bash .ci/dev setup installs it)")
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="armimic-soak-"))
    home, data = work / "home", work / "data"
    home.mkdir(parents=True, exist_ok=True)
    console = shutil.which("armimic-console") or str(
        Path(sys.executable).with_name("armimic-console"))
    _tmux("kill-session", "-t", SESSION, check=False)
    cmd = f"env -u ARMIMIC_DATA_DIR HOME={home} {console} --data-dir {data}; sleep 600"
    _tmux("new-session", "-d", "-s", SESSION, "-x", "80", "-y", "24", cmd)
    hogs = _hogs(args.hogs, args.nice)
    samples: list[tuple[float, str | None]] = []
    t0 = time.monotonic()
    load: list[float] = []
    rtts: list[float] = []
    try:
        while time.monotonic() - t0 < args.minutes * 60:
            time.sleep(CAPTURE_PERIOD_S)
            screen = _tmux("capture-pane", "-p", "-t", SESSION, check=False)
            if not screen:
                raise RuntimeError("the tmux session is gone")
            samples.append((time.monotonic() - t0, _state_line(screen)))
            rtts += [float(m) for m in RTT_RE.findall(screen)]
            load.append(os.getloadavg()[0])
            if not args.json and len(samples) % 30 == 0:
                print(f"[{samples[-1][0] / 60:5.1f} min] {samples[-1][1]}", flush=True)
        last_screen = _tmux("capture-pane", "-p", "-t", SESSION, check=False)
    finally:
        for h in hogs:
            h.kill()
        _tmux("send-keys", "-t", SESSION, "q", check=False)
        time.sleep(3)
        _tmux("kill-session", "-t", SESSION, check=False)
    elapsed = samples[-1][0] if samples else 0.0
    episodes = _armimic(data, "episodes", "list")["episodes"]
    starts = sorted((e["start_wall_ns"] - episodes[0]["start_wall_ns"]) / 1e9 for e in episodes) \
        if episodes else []  # fmt: skip
    replay = _armimic(data, "replay", "--all") if episodes else {"rate": None, "results": []}
    rate = replay.get("rate")
    result = {
        "minutes": round(elapsed / 60, 2),
        "hogs": args.hogs,
        "hog_nice": args.nice,
        "load_avg_1m_mean": round(sum(load) / max(len(load), 1), 2),
        "takes": len(episodes),
        "takes_per_min": round(len(episodes) / max(elapsed / 60, 1e-9), 2),
        "errors": sum(1 for e in episodes if e.get("error")),
        "replay_rate": rate,
        "replayed": len(replay.get("results", [])),
        "longest_state_stall_s": round(_longest_stuck(samples), 1),
        "longest_gap_between_takes_s": round(_longest_gap(starts, 0.0, starts[-1]), 1)
        if starts else None,
        "screens_without_state": sum(1 for _, s in samples if s is None),
        "rtt_ms_p50": _pct(rtts, 50),
        "rtt_ms_p90": _pct(rtts, 90),
        "rtt_ms_max": max(rtts, default=None),
        "work_dir": str(work),
    }
    result["ok"] = bool(
        result["takes"] and rate is not None and rate >= REPLAY_TARGET
        and result["longest_state_stall_s"] <= STALL_LIMIT_S
    )
    if not args.json:
        print(last_screen)
    return result


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="armimic bench console-soak",
                                description=(__doc__ or "").split("\n")[0])
    p.add_argument("--minutes", type=float, default=20.0, help="how long to leave it running")
    p.add_argument("--hogs", type=int, default=2, help="busy-loop processes beside it")
    p.add_argument("--nice", type=int, default=0, choices=range(20), metavar="N",
                   help="niceness of the hogs (default 0; 10 is how the console runs training)")
    p.add_argument("--keep", default=None, metavar="DIR", help="work folder (default: a temp dir)")
    p.add_argument("--json", action="store_true", help="print only the JSON line")
    args = p.parse_args(argv)
    if args.minutes <= 0 or args.hogs < 0:
        p.error("--minutes must be > 0 and --hogs >= 0")
    try:
        result = run(args)
    except (RuntimeError, subprocess.TimeoutExpired, OSError) as exc:
        print(json.dumps({"error": str(exc)}) if args.json else f"console-soak: error: {exc}")
        return 1
    if not args.json:
        width = max(len(k) for k in result)
        for k, v in result.items():
            print(f"{k:<{width}}  {v}")
    print(json.dumps(result))
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
