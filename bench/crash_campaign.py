"""Crash campaign: SIGKILL realtime recordings at random moments under a CPU hog, then check it all.

Each kill starts ``armimic record --realtime`` (the mock world, the checkout this script lives in)
with ``ARMIMIC_RECORDER_SUBMIT_LOG`` set, so every sample the recorder accepted is logged with one
unbuffered write; once the first sample is logged it waits a random delay (0 for a fraction of the
kills: the start itself is the target) and SIGKILLs the process. Meanwhile ``--hogs`` busy loops
load the CPUs. Afterwards the episode store is opened once (that recovers what the kills left) and
checked: every row consistent with its file (frames and size), none stuck (``recording`` or no
footer), every file read completely by the stock ``mcap`` reader (``make_reader``, summary and all
messages). Loss per kill = the last sample handed to the recorder minus the last sample the
recovered file holds [s] (when it holds none: the span handed plus one period).

    armimic bench crash-campaign [--kills 100] [--max-delay 4] [--hogs 1] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from sessions import schema
from sessions.mcapfile import has_footer, read_header
from sessions.recorder import SUBMIT_LOG_ENV
from sessions.store import EpisodeStore

REPO = Path(__file__).resolve().parents[1]
PERIOD_S = 0.1  # the mock session's recording grid [s]


@dataclass(frozen=True)
class Kill:
    """One run: delay_s after its first accepted sample [s]; handed: sample times the recorder
    accepted [ns, session clock]; outcome: killed | ended (exited before the kill) | no-sample."""

    k: int
    episode: str
    delay_s: float
    handed: tuple[int, ...]
    outcome: str


def _read_log(log: Path) -> list[tuple[str, int]]:
    if not log.exists():
        return []
    out = []
    for line in log.read_text().splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[1].isdigit():  # a line cut by the kill is not a sample
            out.append((parts[0], int(parts[1])))
    return out


def one_kill(k: int, data: Path, logs: Path, delay_s: float, start_timeout_s: float,
             hal: str | None) -> Kill:  # fmt: skip
    log = logs / f"{k:04d}.log"
    env = {**os.environ, SUBMIT_LOG_ENV: str(log), "ARMIMIC_MIN_FREE_MB": "0",
           "PYTHONPATH": str(REPO)}  # fmt: skip
    cmd = [str(Path(sys.executable).with_name("armimic")), "record", "--realtime", "--no-ego",
           "--seed", str(k), "--data-dir", str(data), "--json",
           *(["--hal", hal] if hal else [])]  # fmt: skip
    with open(logs / f"{k:04d}.err", "wb") as err:  # the run's own messages, for a post-mortem
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=err)
    deadline = time.monotonic() + start_timeout_s
    while proc.poll() is None and time.monotonic() < deadline and not _read_log(log):
        time.sleep(0.01)
    outcome = "killed"
    if proc.poll() is None:
        time.sleep(delay_s)
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    else:
        outcome = "ended"
    proc.wait()
    handed = _read_log(log)
    if not handed:
        outcome = "no-sample"
    return Kill(k, handed[0][0] if handed else "", delay_s, tuple(t for _, t in handed), outcome)


@dataclass(frozen=True)
class Check:
    rows: int
    recovered: int
    discarded: int
    stuck: list[str]
    unreadable: list[str]
    inconsistent: list[str]
    unindexed: list[str]
    problems: list[str]


def read_samples(path: Path) -> list[int]:
    """Log times of every /armimic/sample message, read with the stock reader, on the session
    clock the submit log uses [ns] (the file's log_time is Unix time: minus its offset)."""
    clock = read_header(path).clock
    with open(path, "rb") as f:
        reader = make_reader(f)
        reader.get_summary()
        return [clock.to_session(m.log_time) for _, ch, m in reader.iter_messages()
                if ch.topic == schema.SAMPLE]  # fmt: skip


def check_store(data: Path) -> tuple[Check, dict[str, list[int]]]:
    """Open the store (recovering) and check every row against its file; also returns the
    sample times each episode's file holds [ns]."""
    kept: dict[str, list[int]] = {}
    stuck, unreadable, inconsistent = [], [], []
    with EpisodeStore(data) as store:
        report = store.last_scan
        rows = store.episodes() + store.episodes(trashed=True)
        for r in rows:
            path = store.file_path(r)
            if r.status == "recording" or not path.exists() or not has_footer(path):
                stuck.append(r.id)
                continue
            try:
                kept[r.id] = read_samples(path)
            except Exception as exc:  # any reader failure counts, whatever its type
                unreadable.append(f"{r.id}: {type(exc).__name__}: {exc}")
                continue
            if r.frames != len(kept[r.id]) or r.size != path.stat().st_size:
                inconsistent.append(f"{r.id}: row frames {r.frames} size {r.size}, file "
                                    f"{len(kept[r.id])} samples {path.stat().st_size} bytes")
        indexed = {r.file for r in rows}
        unindexed = [str(p) for folder in (store.recordings, store.trash)
                     for p in folder.glob("*.mcap") if str(p.relative_to(data)) not in indexed]
        leftovers = [str(p) for p in store.recordings.iterdir()
                     if p.suffix != ".mcap" and p.suffix != ".json"]  # fmt: skip
    # earlier kills are recovered by the next run's own store open: count by status instead
    recovered = sum(r.status in ("recovered", "error") for r in rows)
    return Check(len(rows), recovered, len(report.discarded), stuck, unreadable,
                 inconsistent, unindexed + leftovers,
                 [f"{p.path}: {p.reason}" for p in report.problems]), kept  # fmt: skip


def loss_s(kill: Kill, kept: list[int]) -> float:
    last = max(kill.handed)
    if kept:
        return max(0.0, (last - max(kept)) / 1e9)
    return (last - min(kill.handed)) / 1e9 + PERIOD_S


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="armimic bench crash-campaign",
                                description=__doc__.split("\n")[0])  # fmt: skip
    p.add_argument("--kills", type=int, default=100,
                   help="how many recordings to SIGKILL (after their first sample)")
    p.add_argument("--max-delay", type=float, default=4.0,
                   help="kill at a uniform delay in [0, this] after the first sample [s]")
    p.add_argument("--at-start", type=float, default=0.1,
                   help="fraction of kills right at the first sample (delay 0)")
    p.add_argument("--hogs", type=int, default=1, help="busy-loop processes loading the CPUs")
    p.add_argument("--seed", type=int, default=0, help="random seed of the kill delays")
    p.add_argument("--start-timeout", type=float, default=20.0,
                   help="give up on a run whose first sample takes longer [s]")
    p.add_argument("--hal", default=None, metavar="CONFIG",
                   help="HAL TOML passed to armimic record (default: the mock world, 640x480)")
    p.add_argument("--data-dir", default=None, help="where to record (default: a temp folder)")
    p.add_argument("--json", action="store_true", help="print only the JSON line")
    args = p.parse_args(argv)
    if args.kills < 1 or args.max_delay < 0 or not 0 <= args.at_start <= 1:
        p.error("--kills must be >= 1, --max-delay >= 0, --at-start in [0, 1]")
    rng = random.Random(args.seed)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # stop the hogs on the way out
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.data_dir or tmp)
        data, logs = root / "data", root / "submit-logs"
        logs.mkdir(parents=True, exist_ok=True)
        hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
                for _ in range(args.hogs)]  # fmt: skip
        loads, t0 = [], time.monotonic()
        try:
            kills: list[Kill] = []
            k = 0
            # runs whose recording never starts (the mock operator stalls under load) are not
            # kills: go on until --kills kills, within twice as many runs
            while sum(x.outcome == "killed" for x in kills) < args.kills and k < 2 * args.kills:
                k += 1
                delay = 0.0 if rng.random() < args.at_start else rng.uniform(0, args.max_delay)
                kills.append(one_kill(k, data, logs, delay, args.start_timeout, args.hal))
                loads.append(os.getloadavg()[0])
                if not args.json:
                    print(f"run {k}: {kills[-1].outcome} after "
                          f"{delay:.2f} s, {len(kills[-1].handed)} samples handed, "
                          f"load {loads[-1]:.1f}", file=sys.stderr, flush=True)
        finally:
            for h in hogs:
                h.kill()
                h.wait()
        wall_s = time.monotonic() - t0
        check, kept = check_store(data)
    measured = [k for k in kills if k.outcome == "killed"]
    losses = np.array([loss_s(k, kept.get(k.episode, [])) for k in measured if k.episode in kept])
    lost_eps = [k.episode for k in measured if k.episode not in kept]
    q = (lambda f: float(f(losses)) if losses.size else float("nan"))  # noqa: E731
    fig = {"median_s": q(np.median), "p90_s": q(lambda a: np.percentile(a, 90)),
           "max_s": q(np.max), "mean_s": q(np.mean)}  # fmt: skip
    out = {"bench": "crash_campaign", "kills": len(measured), "runs": len(kills),
           "ended_before_kill": sum(k.outcome == "ended" for k in kills),
           "no_sample": sum(k.outcome == "no-sample" for k in kills),
           "loss": fig, "episodes_missing": lost_eps, **asdict(check),
           "stuck_count": len(check.stuck), "unreadable_count": len(check.unreadable),
           "load_average": {"min": min(loads), "median": float(np.median(loads)),
                            "max": max(loads)},
           "cpus": os.cpu_count(), "hogs": args.hogs, "hal": args.hal,
           "wall_s": wall_s}  # fmt: skip
    if not args.json:
        print(f"{'kills':>6} {'median s':>9} {'p90 s':>7} {'max s':>7} {'stuck':>6} "
              f"{'unread':>7} {'incons':>7} {'unindexed':>9} {'load':>5}")
        print(f"{len(measured):6d} {fig['median_s']:9.2f} {fig['p90_s']:7.2f} "
              f"{fig['max_s']:7.2f} {len(check.stuck):6d} {len(check.unreadable):7d} "
              f"{len(check.inconsistent):7d} {len(check.unindexed):9d} "
              f"{float(np.median(loads)):5.1f}")
        print(f"{check.rows} rows, {check.recovered} recovered, {check.discarded} dropped (killed "
              f"before their first write), {out['ended_before_kill']} ended before the kill, "
              f"{out['no_sample']} without a sample; {wall_s / 60:.1f} min on {os.cpu_count()} "
              f"CPUs with {args.hogs} hog(s)")
        for what, lines in (("stuck", check.stuck), ("unreadable", check.unreadable),
                            ("inconsistent", check.inconsistent), ("unindexed", check.unindexed),
                            ("problem", check.problems)):  # fmt: skip
            for line in lines:
                print(f"  {what}: {line}")
    print(json.dumps(out))
    return 0 if not (check.stuck or check.unreadable or check.inconsistent or check.unindexed
                     or lost_eps) else 1


if __name__ == "__main__":
    raise SystemExit(main())
