"""Run the test suite command and print its wall time and the peak resident set of its test processes.

``python scripts/suite_resources.py -- CMD…`` runs ``CMD`` (pytest), waits for it with ``wait4`` (its own
peak RSS and that of every process it started and reaped), and prints one line at the end, e.g.::

    suite wall 14m02s, peak RSS 1.20 GB (pytest main), 3.10 GB (largest subprocess: tests/reports/...)

The per-process figures come from the JSON file the suite writes (``$HAULWISE_TEST_RESOURCES``, see
``tests/isolation.py``); without it (pytest crashed) only the ``wait4`` figure is printed. Exits with the
command's exit code.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any


def _gb(kb: float) -> str:
    return f"{kb / 2**20:.2f} GB"


def _wall(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    return f"{m}m{s:02d}s"


def summary_line(wall_s: float, tree_maxrss_kb: int, figures: dict[str, Any] | None) -> str:
    """The end-of-suite line: wall time, pytest main's peak RSS, the largest subprocess's."""
    if figures is None:
        return f"suite wall {_wall(wall_s)}, peak RSS {_gb(tree_maxrss_kb)} (largest test process, no breakdown)"
    parts = [f"suite wall {_wall(wall_s)}", f"peak RSS {_gb(figures['main_maxrss_kb'])} (pytest main)"]
    isolated = figures.get("isolated") or []
    if isolated:
        top = max(isolated, key=lambda r: r["maxrss_kb"])
        parts.append(f"{_gb(top['maxrss_kb'])} (largest of {len(isolated)} isolated subprocesses: {top['group']})")
    parts.append(f"{_gb(figures['descendants_maxrss_kb'])} (largest of all processes pytest started)")
    return ", ".join(parts)


def main(argv: list[str]) -> int:
    if argv and argv[0] == "--":
        argv = argv[1:]
    if not argv:
        print("usage: suite_resources.py -- CMD...", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    child = subprocess.Popen(argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches pytest directly; we wait for its summary
    signal.signal(signal.SIGTERM, lambda *_: child.terminate())
    while True:
        try:
            _pid, status, usage = os.wait4(child.pid, 0)
            break
        except InterruptedError:
            continue
    child.returncode = rc = os.waitstatus_to_exitcode(status)
    wall_s = time.monotonic() - t0
    figures = None
    path = os.environ.get("HAULWISE_TEST_RESOURCES")
    if path and Path(path).is_file():
        try:
            figures = json.loads(Path(path).read_text())
        except ValueError:
            figures = None
    print(summary_line(wall_s, int(usage.ru_maxrss), figures), flush=True)
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
