"""A plain `pip install` gives a working `armimic headset serve`: the WebXR page's build ships
inside the package and matches its sources; torch is a range, the CPU pin lives in .ci/."""

from __future__ import annotations

import json
import os
import runpy
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from console.cli import main

ROOT = Path(__file__).resolve().parents[1]
WEBXR = ROOT / "hal" / "quest" / "webxr"
build_page = runpy.run_path(str(WEBXR / "build_page.py"))


def test_the_committed_page_is_the_build_of_its_sources() -> None:
    """Fails when the page's sources changed without a rebuild: run
    ``python3 hal/quest/webxr/build_page.py`` and commit hal/quest/webxr/dist/."""
    assert build_page["problem"]() is None


def test_a_source_edit_makes_the_page_stale(tmp_path: Path) -> None:
    for name in ("index.html", "vite.config.js", "package.json", "package-lock.json"):
        (tmp_path / name).write_bytes((WEBXR / name).read_bytes())
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "main.js").write_text("export const a = 1;\n")
    assert "is missing" in build_page["problem"](tmp_path)
    (tmp_path / "dist").mkdir()
    (tmp_path / "dist" / "index.html").write_text("<html></html>")
    (tmp_path / "dist" / "SOURCES.sha256").write_text(build_page["sources_digest"](tmp_path))
    assert build_page["problem"](tmp_path) is None
    (tmp_path / "src" / "main.js").write_text("export const a = 2;\n")
    assert "stale" in build_page["problem"](tmp_path)


@pytest.mark.parametrize(("found", "ok"), [("v20.18.1", False), ("v20.19.0", True),
                                           ("v21.7.0", False), ("v22.12.0", True),
                                           ("v18.0.0", False), ("v24.1.0", True)])  # fmt: skip
def test_node_is_checked_against_what_vite_declares(tmp_path: Path, found: str, ok: bool) -> None:
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "node").write_text(f"#!/bin/sh\necho {found}\n")
    (fake / "npm").write_text("#!/bin/sh\n")
    for f in fake.iterdir():
        f.chmod(0o755)
    need = build_page["node_requirement"]()
    assert need == "^20.19.0 || >=22.12.0"  # vite 8's engines field (package-lock.json)
    old = os.environ["PATH"]
    os.environ["PATH"] = f"{fake}:{old}"
    try:
        wrong = build_page["check_node"]()
    finally:
        os.environ["PATH"] = old
    assert (wrong is None) == ok
    if not ok:
        assert found in wrong and need in wrong


def test_torch_is_a_range_and_the_cpu_pin_a_constraint() -> None:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    [torch] = [d for d in deps if d.startswith("torch")]
    assert "==" not in torch and ">=" in torch
    assert "torch==2.13.0" in (ROOT / ".ci" / "constraints.txt").read_text().splitlines()
    assert "-c .ci/constraints.txt" in (ROOT / ".ci" / "dev").read_text()


@pytest.mark.slow
def test_the_wheel_carries_the_page(tmp_path: Path) -> None:
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                    "--no-build-isolation", "-w", str(tmp_path), str(ROOT)],
                   check=True, timeout=300, cwd=tmp_path)  # fmt: skip
    [wheel] = tmp_path.glob("armimic-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    dist = "hal/quest/webxr/dist/"
    assert {dist + "index.html", dist + "SOURCES.sha256"} <= names
    assert any(n.startswith(dist + "assets/") and n.endswith(".js") for n in names)


def test_serve_says_at_start_when_the_page_is_missing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["headset", "serve", "--port", "0", "--seconds", "0", "--static-dir", str(tmp_path)]
    assert main([*argv, "--json"]) == 0
    out, err = capsys.readouterr()
    first = json.loads(out.splitlines()[0])
    assert first["page_url"] is None and str(tmp_path / "index.html") in first["page_problem"]
    assert "warning: no WebXR page" in err
    assert main(argv) == 0
    out, _ = capsys.readouterr()
    assert "?token=" not in out and "page       (none: no WebXR page" in out
