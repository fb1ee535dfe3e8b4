"""`armimic headset serve` (the link on its own) and `armimic headset-sim` (a fake headset)."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path
from typing import Any

from console.cli import add_common, emit
from hal.quest.config import DEFAULT_PORT, QuestConfig
from hal.quest.link import WEBXR_DIST
from hal.quest.model_json import robot_model_json
from hal.quest.responder import Responder
from hal.quest.server import HeadsetServer
from hal.quest.simulator import HeadsetSimulator
from hal.quest.sources import world_source

log = logging.getLogger("armimic.headset")


def register(subparsers: Any) -> None:
    headset = subparsers.add_parser("headset", help="the headset link (WebSocket protocol v1)")
    sub = headset.add_subparsers(dest="headset_command", metavar="ACTION")
    serve = sub.add_parser("serve", help="run the headset link server; print URL and token")
    add_common(serve, data="none")
    serve.add_argument("--bind", default="127.0.0.1", help="listen address (default loopback)")
    serve.add_argument("--port", type=int, default=DEFAULT_PORT, help="TCP port (0: any free)")
    serve.add_argument("--token", default=None, help="pairing token (default: a new one)")
    serve.add_argument("--tls", action="store_true", help="wss/https with a self-signed cert")
    serve.add_argument("--cert-dir", default=None, help="certificate folder (made if missing)")
    serve.add_argument("--static-dir", default=None,
                       help="folder served over HTTP (default: the packaged page)")  # fmt: skip
    serve.add_argument("--answer", action="store_true",
                       help="answer each sample with neutral feedback (no session)")  # fmt: skip
    serve.add_argument("--health-every", type=float, default=2.0, metavar="S",
                       help="log link health every S seconds")  # fmt: skip
    serve.add_argument("--seconds", type=float, default=None, help="stop after S seconds")
    serve.add_argument("--qr", action="store_true", help="also draw the page URL as a QR code")
    serve.set_defaults(func=cmd_serve)
    headset.set_defaults(func=lambda _args: headset.print_help() or 2)

    sim = subparsers.add_parser("headset-sim", help="a simulated headset playing the mock operator")
    add_common(sim, data="none")
    sim.add_argument("--url", required=True, help="link URL, e.g. ws://127.0.0.1:8765/ws")
    sim.add_argument("--token", required=True, help="pairing token the server printed")
    sim.add_argument("--task", default="pickplace", help="mock world task, or 'scripted'")
    sim.add_argument("--seed", type=int, default=0, help="mock world seed")
    sim.add_argument("--seconds", type=float, default=None, help="stop after S seconds")
    sim.add_argument("--rate", type=float, default=90.0, help="sample rate [Hz]")
    sim.add_argument("--image-rate", type=float, default=10.0, help="JPEG rate [Hz] (0: none)")
    sim.add_argument("--cafile", default=None, help="certificate to trust for wss://")
    sim.set_defaults(func=cmd_sim)


#: How to get the page when the package has none (a checkout whose build was deleted).
BUILD_HINT = "build it: python3 hal/quest/webxr/build_page.py (needs Node), or pass --static-dir"


def page_problem(static_dir: Path) -> str | None:
    """Why ``static_dir`` cannot serve the WebXR page, or None when its index.html is there."""
    if (static_dir / "index.html").is_file():
        return None
    hint = BUILD_HINT if static_dir == WEBXR_DIST else "point --static-dir at the page's build"
    return f"no WebXR page: {static_dir / 'index.html'} is missing ({hint})"


def cmd_serve(args: argparse.Namespace) -> int:
    static = Path(args.static_dir).expanduser().resolve() if args.static_dir else WEBXR_DIST
    missing = page_problem(static)
    if missing:
        print(f"armimic headset serve: warning: {missing}; serving the link only", file=sys.stderr)
    config = QuestConfig(bind=args.bind, port=args.port, token=args.token, tls=args.tls,
                         cert_dir=args.cert_dir,
                         static_dir=None if missing else str(static))  # fmt: skip
    server = HeadsetServer(config, model=robot_model_json)
    server.start()
    responder = Responder(server) if args.answer else None
    if responder:
        responder.start()
    page_url = None if missing else server.page_url
    emit(args, {"url": server.url, "page_url": page_url, "token": server.token,
                "static_dir": None if missing else str(static), "page_problem": missing,
                "cert": str(server.cert_path or "")},
         f"headset link {server.url}\npage       {page_url or '(none: ' + str(missing) + ')'}"
         f"\ntoken      {server.token}"
         + (f"\ncert       {server.cert_path}" if server.cert_path else ""))  # fmt: skip
    if args.qr and not args.json and page_url:
        import segno  # only for the QR code

        segno.make(page_url).terminal(compact=True)
    t_end = None if args.seconds is None else time.monotonic() + args.seconds
    try:
        while t_end is None or time.monotonic() < t_end:
            time.sleep(min(args.health_every, max(0.0, (t_end or 1e18) - time.monotonic())))
            health = server.health()
            emit(args, {"health": health.as_dict()}, f"link {health.line()}")
    finally:
        if responder:
            responder.stop()
        server.stop()
    return 0


def cmd_sim(args: argparse.Namespace) -> int:
    source = world_source(args.task, args.seed)
    sim = HeadsetSimulator(args.url, args.token, source, rate_hz=args.rate,
                           image_rate_hz=args.image_rate or 1.0, images=args.image_rate > 0,
                           seconds=args.seconds, cafile=args.cafile)  # fmt: skip
    stats = sim.run()
    payload = {
        "done": stats.done, "sent": stats.sent, "images_sent": stats.images_sent,
        "feedback": stats.feedback, "superseded": stats.superseded, "lost": stats.lost,
        "connects": stats.connects,
        "errors": dict(stats.errors), "rtt_ms_p50": stats.percentile(50),
        "rtt_ms_p99": stats.percentile(99),
    }  # fmt: skip
    emit(args, payload, " ".join(f"{k} {v}" for k, v in payload.items()))
    return 0 if not stats.errors else 1
