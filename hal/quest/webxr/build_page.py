"""Build the WebXR headset page into dist/ and stamp it with the digest of its sources.

The build is committed under the ``hal.quest`` package (pyproject.toml lists it as package data),
so ``pip install`` gives a working ``armimic headset serve`` without Node on the target. After
editing the page: ``python3 hal/quest/webxr/build_page.py`` (checks Node against what vite needs,
runs ``npm ci`` when node_modules is missing or older than the lock file, then ``npm run build``),
and commit dist/. ``--check`` says whether dist/ was built from the sources as they are now; a
test runs it. Standard library only: it runs before the project's virtual environment exists.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
DIST = HERE / "dist"
STAMP = DIST / "SOURCES.sha256"
#: What the build reads; a change to any of them makes dist/ stale.
SOURCES = ("index.html", "vite.config.js", "package.json", "package-lock.json", "src")


def source_files(root: Path = HERE) -> list[Path]:
    """Every file the build reads, sorted by path relative to ``root``."""
    files: list[Path] = []
    for name in SOURCES:
        p = root / name
        files.extend(sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else [p])
    return sorted(files, key=lambda f: f.relative_to(root).as_posix())


def sources_digest(root: Path = HERE) -> str:
    """sha256 over each source file's relative path and bytes (hex)."""
    h = hashlib.sha256()
    for f in source_files(root):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def problem(root: Path = HERE) -> str | None:
    """Why ``root``/dist is not the build of the current sources, or None when it is."""
    dist = root / "dist"
    if not (dist / "index.html").is_file():
        return f"the WebXR page is not built: {dist / 'index.html'} is missing"
    stamp = dist / STAMP.name
    if not stamp.is_file():
        return f"{stamp} is missing: dist/ was not built by build_page.py"
    if stamp.read_text().strip() != sources_digest(root):
        return f"{dist} is stale: the page's sources changed after it was built"
    return None


def _version(text: str) -> tuple[int, int, int]:
    a, b, c = ([int(x) for x in re.findall(r"\d+", text)[:3]] + [0, 0, 0])[:3]
    return a, b, c


def _satisfies(version: tuple[int, int, int], clause: str) -> bool:
    """One clause of an npm engines range: ``^a.b.c``, ``>=a.b.c`` or ``a.b.c`` (all we meet)."""
    clause = clause.strip()
    if clause.startswith("^"):
        low = _version(clause)
        return version >= low and version[0] == low[0]
    if clause.startswith(">="):
        return version >= _version(clause)
    return version == _version(clause)


def node_requirement(root: Path = HERE) -> str:
    """The Node range vite (the build tool) declares in package-lock.json, e.g. ``^20.19.0``."""
    lock = json.loads((root / "package-lock.json").read_text())
    return str(lock["packages"]["node_modules/vite"]["engines"]["node"])


def check_node(root: Path = HERE) -> str | None:
    """What is wrong with the Node on PATH for building, or None when it will do."""
    need = node_requirement(root)
    node = shutil.which("node")
    if node is None or shutil.which("npm") is None:
        return f"node and npm are not on PATH; the build needs Node {need}"
    found = subprocess.run([node, "--version"], capture_output=True, text=True).stdout.strip()
    if not any(_satisfies(_version(found), c) for c in need.split("||")):
        return f"Node {found} is too old or too new: vite needs Node {need}"
    return None


def build(root: Path = HERE) -> None:
    """npm ci (when needed), npm run build, then write the stamp."""
    modules = root / "node_modules"
    lock = root / "package-lock.json"
    if not modules.is_dir() or modules.stat().st_mtime < lock.stat().st_mtime:
        subprocess.run(["npm", "ci", "--no-audit", "--no-fund", "--loglevel=error"],
                       cwd=root, check=True)  # fmt: skip
    subprocess.run(["npm", "run", "build", "--silent"], cwd=root, check=True)
    (root / "dist" / STAMP.name).write_text(sources_digest(root) + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="only say whether dist/ is up to date")
    args = ap.parse_args(argv)
    if args.check:
        why = problem()
        print(why or f"{DIST} matches its sources")
        return 1 if why else 0
    wrong = check_node()
    if wrong:
        print(f"build_page: {wrong}", file=sys.stderr)
        return 2
    build()
    print(f"built {DIST}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
