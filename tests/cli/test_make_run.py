"""``make run``'s demo script end to end (issue 18 item 5) in a fresh clone of the repository: progress
while feeding, the note that results are still being computed, a second run that reuses the demo
fleet and its token, and a busy port named with nothing left running. The clone borrows this
checkout's ``.venv`` (installing one takes minutes; ``make venv`` is what every developer runs)."""

from __future__ import annotations

import os
import socket
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _alive(pidfile: Path) -> bool:
    if not pidfile.exists():
        return False
    try:
        os.kill(int(pidfile.read_text()), 0)
    except (OSError, ValueError):
        return False
    return True


@pytest.mark.slow
@pytest.mark.isolated  # a child beside the in-process tests (tests/isolation.py)
def test_make_run_twice_from_a_fresh_clone(tmp_path: Path) -> None:
    clone = tmp_path / "haulwise"
    subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True, timeout=120)
    (clone / ".venv").symlink_to(REPO / ".venv")
    env = {k: v for k, v in os.environ.items() if not k.startswith("HAULWISE_")}
    env["HAULWISE_DATABASE_URL"] = f"sqlite:///{clone / 'var' / 'haulwise.db'}"
    env["HAULWISE_ARCHIVE_DIR"] = str(clone / "var" / "archive")
    env["HAULWISE_DEMO_SEED"] = ""  # the default: the first run feeds "Demo fleet 1"
    port = str(_free_port())
    hw = str(clone / ".venv" / "bin" / "haulwise")

    def demo(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            ["bash", "scripts/run_demo.sh", *args], cwd=clone, env=env, capture_output=True, text=True, timeout=900
        )

    try:
        subprocess.run([hw, "db", "upgrade"], cwd=clone, env=env, check=True, capture_output=True, timeout=120)
        first = demo("127.0.0.1", port)
        assert first.returncode == 0, (first.stdout[-2000:], first.stderr[-2000:])
        assert "feeding an emulated fleet" in first.stdout
        assert "trips sent" in first.stderr and "registered with 2 trucks" in first.stderr  # progress
        assert "results are computed by the worker in the background" in first.stdout
        token = (clone / "var" / "manager-token").read_text().strip()
        assert token in first.stdout and _alive(clone / "var" / "worker.pid")

        second = demo("127.0.0.1", port)
        assert second.returncode == 0, (second.stdout[-2000:], second.stderr[-2000:])
        assert "reusing 'Demo fleet 1'" in second.stdout and "feeding" not in second.stdout
        assert (clone / "var" / "manager-token").read_text().strip() == token
        assert b"\x00" not in (clone / "var" / "serve.log").read_bytes()
        fleets = subprocess.run([hw, "admin", "show-fleet", "Demo fleet 2"], cwd=clone, env=env, capture_output=True)
        assert fleets.returncode == 2  # no second demo fleet was made

        demo("--stop")
        with socket.socket() as busy:  # the port taken by someone else
            busy.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            busy.bind(("127.0.0.1", int(port)))
            busy.listen(64)
            third = demo("127.0.0.1", port)
        assert third.returncode == 1 and f"port {port}" in third.stderr and "already in use" in third.stderr
        assert not _alive(clone / "var" / "serve.pid") and not _alive(clone / "var" / "worker.pid")
    finally:
        demo("--stop")
