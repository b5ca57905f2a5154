"""Run heavy tests in a fresh pytest subprocess that gives its memory back, and account for the suite's resources.

The month-long acceptance tests build emulated fleets (hundreds of 20 Hz trips with their pipeline frames)
and keep them in per-process caches; run in the suite's own process they would add up to many GB. A test
(or module, via ``pytestmark``) marked ``@pytest.mark.isolated`` runs in a child ``python -m pytest``
instead: every isolated test of one *group* (its module by default, or ``isolated(group="name")`` for
modules that share a cached fleet) runs in one child, in order, so the group's caches are built once and
freed when the child exits. The child's reports (outcome, assertion message and traceback, captured
output, durations) are streamed back through pytest's own report serialisation and shown by the main
process as if the test had run there; ``-x``, ``-s``, ``--tb``, ``-k`` and ``--timeout`` carry over.
The child enforces each test's own timeout (pytest-timeout); the main process kills a child that stops
reporting for longer than the test's timeout plus a start-up allowance, and one that dies is reported
as the failure of the test it was running, with the tail of its output.

``HAULWISE_TEST_ISOLATION=off`` runs isolated tests in the main process (e.g. under a debugger).

**In the background.** By default (``HAULWISE_TEST_BACKGROUND=1``) the children run *while* the main process
runs the in-process tests: the isolated tests are moved to the end of the run, the first group's child starts
with the first test, and each next group's child starts when the previous one exits (one child at a time,
so with the main process two busy processes: the machine's two cores). When the main process reaches the
isolated tests it shows their reports, waiting for those not yet in. ``HAULWISE_TEST_BACKGROUND=0`` runs each
group when the main process reaches it, as one block after its module, with nothing else running;
``HAULWISE_TEST_BACKGROUND=N`` allows N children at once.

The main process also owns the session's emulated-fleet cache (:mod:`tests.fleet_cache`,
``$HAULWISE_TEST_FLEET_CACHE``), which its subprocesses share and which it removes at the end.

At the end the main process prints the peak resident set of itself and of every child, and the slowest
tests with their timeout and headroom (timeout / duration); with ``HAULWISE_TEST_RESOURCES=FILE`` it also
writes these figures as JSON for ``scripts/run_tests.sh``.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import pytest

from tests.fleet_cache import CACHE_ENV

CHILD_ENV = "HAULWISE_ISOLATED_REPORTS"  # set in a child: the JSON-lines file it streams its reports to
SWITCH_ENV = "HAULWISE_TEST_ISOLATION"
BACKGROUND_ENV = "HAULWISE_TEST_BACKGROUND"  # children running beside the main process (0: none, inline)
RESOURCES_ENV = "HAULWISE_TEST_RESOURCES"
STARTUP_GRACE_S = 180.0  # interpreter start, imports and collection of the child, under load
HEADROOM = 3.0  # a test should take at most 1/HEADROOM of its timeout when the machine is idle
GROUP_KEY = pytest.StashKey[str]()
TIMEOUT_KEY = pytest.StashKey[float]()


def item_timeout_s(item: pytest.Item) -> float:
    """The item's pytest-timeout timeout [s] (marker, then ``--timeout``, then the ini value); 0 means none."""
    marker = item.get_closest_marker("timeout")
    if marker is not None:
        value = marker.args[0] if marker.args else marker.kwargs.get("timeout")
        if value is not None:
            return float(value)
    cli = item.config.getoption("timeout", None)
    if cli is not None:
        return float(cli)
    try:
        return float(item.config.getini("timeout") or 0.0)
    except (ValueError, KeyError):
        return 0.0


def _warning_category(name: str) -> type[Warning]:
    """The warning class named ``module.qualname`` (``UserWarning`` if it cannot be imported here)."""
    module, _, qualname = name.rpartition(".")
    try:
        obj: Any = importlib.import_module(module)
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError, ValueError):
        return UserWarning
    return obj if isinstance(obj, type) and issubclass(obj, Warning) else UserWarning


def _gb(kb: int) -> str:
    return f"{kb / 2**20:.2f} GB"


class ChildPlugin:
    """Inside a child: stream every report, then the child's own peak RSS, to the file named by ``CHILD_ENV``."""

    def __init__(self, config: pytest.Config, path: str) -> None:
        self.config = config
        self.out = open(path, "a", encoding="utf-8")  # noqa: SIM115 - open for the whole session

    def _write(self, record: dict[str, Any]) -> None:
        self.out.write(json.dumps(record) + "\n")
        self.out.flush()

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        data = self.config.hook.pytest_report_to_serializable(config=self.config, report=report)
        self._write({"kind": "test", "report": data})

    def pytest_warning_recorded(
        self, warning_message: warnings.WarningMessage, when: str, nodeid: str, location: Any
    ) -> None:
        category = warning_message.category
        self._write(
            {
                "kind": "warning",
                "message": str(warning_message.message),
                "category": f"{category.__module__}.{category.__qualname__}",
                "filename": warning_message.filename,
                "lineno": warning_message.lineno,
                "when": when,
                "nodeid": nodeid,
            }
        )

    def pytest_collectreport(self, report: pytest.CollectReport) -> None:
        if report.failed:
            self._write({"kind": "collect", "nodeid": report.nodeid, "longrepr": str(report.longrepr)})

    @pytest.hookimpl(trylast=True)
    def pytest_sessionfinish(self, session: pytest.Session, exitstatus: int) -> None:
        self._write(
            {
                "kind": "end",
                "exitstatus": int(exitstatus),
                "maxrss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                "children_maxrss_kb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
            }
        )
        self.out.close()


@dataclass
class ChildRun:
    """One child pytest process running a group's isolated tests; its reports are read as they arrive."""

    group: str
    nodeids: list[str]
    popen: subprocess.Popen[bytes]
    reports_path: Path
    log_path: Path
    started: float
    reports: dict[str, list[dict[str, Any]]] = field(default_factory=dict)  # nodeid → serialised reports
    done: set[str] = field(default_factory=set)  # nodeids whose teardown report arrived
    collect_errors: list[str] = field(default_factory=list)
    warnings: list[dict[str, Any]] = field(default_factory=list)  # recorded by the child, not yet shown
    end: dict[str, Any] | None = None
    returncode: int | None = None
    maxrss_kb: int = 0  # the child's peak RSS (and that of its own children) from wait4
    wall_s: float = 0.0
    last_progress: float = 0.0  # monotonic time of the child's start or of its latest report line
    _offset: int = 0

    def poll_reports(self) -> None:
        """Read the whole lines the child has appended since the last poll."""
        try:
            with open(self.reports_path, "rb") as f:
                f.seek(self._offset)
                chunk = f.read()
        except FileNotFoundError:
            return
        end = chunk.rfind(b"\n")
        if end < 0:
            return
        self._offset += end + 1
        self.last_progress = time.monotonic()
        for line in chunk[: end + 1].decode("utf-8").splitlines():
            if not line.strip():
                continue
            rec = json.loads(line)
            if rec["kind"] == "test":
                nodeid = rec["report"]["nodeid"]
                self.reports.setdefault(nodeid, []).append(rec["report"])
                if rec["report"]["when"] == "teardown":
                    self.done.add(nodeid)
            elif rec["kind"] == "collect":
                self.collect_errors.append(f"{rec['nodeid']}: {rec['longrepr']}")
            elif rec["kind"] == "warning":
                self.warnings.append(rec)
            elif rec["kind"] == "end":
                self.end = rec

    def reap(self, block: bool = False) -> bool:
        """Whether the child has exited (records its status, peak RSS and wall time)."""
        if self.returncode is not None:
            return True
        pid, status, usage = os.wait4(self.popen.pid, 0 if block else os.WNOHANG)
        if pid == 0:
            return False
        self.returncode = os.waitstatus_to_exitcode(status)
        self.popen.returncode = self.returncode  # so Popen never waits on the reaped pid again
        self.maxrss_kb = int(usage.ru_maxrss)
        self.wall_s = time.monotonic() - self.started
        return True

    def kill(self) -> None:
        if self.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.popen.pid, signal.SIGKILL)  # the child and whatever it started
            self.reap(block=True)

    def log_tail(self, chars: int = 4000) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-chars:]
        except OSError:
            return "(no output file: with -s the child's output went to the terminal)"


class IsolationPlugin:
    """In the main process: hands isolated tests to child processes and reports the suite's resources."""

    def __init__(self, config: pytest.Config) -> None:
        self.config = config
        self.enabled = os.environ.get(SWITCH_ENV, "on").lower() not in ("0", "off", "no", "false")
        self.background = max(0, int(os.environ.get(BACKGROUND_ENV, "1") or 0))
        self.queue: list[str] = []  # groups in the order their children start
        self.started: set[str] = set()  # groups whose (first) child has been started
        self.per_item = hasattr(config, "workerinput")  # an xdist worker does not know its later items
        self.runs: dict[str, ChildRun] = {}
        self.finished: list[ChildRun] = []
        self.timeouts: dict[str, float] = {}  # nodeid → timeout [s]
        self.durations: dict[str, float] = {}  # nodeid → setup + call + teardown [s]
        self.items: list[pytest.Item] = []
        self.processed: set[str] = set()  # isolated tests already reported
        self.fleet_cache: Path | None = None  # the session's emulated-fleet cache, made and removed here

    def pytest_sessionstart(self, session: pytest.Session) -> None:
        if not os.environ.get(CACHE_ENV):
            basetemp = self.config._tmp_path_factory.getbasetemp()  # type: ignore[attr-defined]
            self.fleet_cache = basetemp / "fleet-cache"
            os.environ[CACHE_ENV] = str(self.fleet_cache)  # inherited by the isolated subprocesses

    # collection: find the groups, keep each group's tests together, and let the child enforce timeouts
    @pytest.hookimpl(trylast=True)
    def pytest_collection_modifyitems(self, session: pytest.Session, config: pytest.Config, items: list[Any]) -> None:
        for item in items:
            self.timeouts[item.nodeid] = item_timeout_s(item)
        if not self.enabled:
            return
        # Each group runs as one block, placed after the last test of the module holding its first test:
        # every module's in-process tests stay together, so module fixtures are set up once.
        groups: dict[str, list[Any]] = {}
        anchored: dict[str, list[str]] = {}  # module → groups that start in it, in order
        for item in items:
            marker = item.get_closest_marker("isolated")
            if marker is None:
                continue
            module = item.nodeid.split("::")[0]
            group = item.nodeid if self.per_item else marker.kwargs.get("group") or module
            item.stash[GROUP_KEY] = group
            item.stash[TIMEOUT_KEY] = self.timeouts[item.nodeid]
            item.add_marker(pytest.mark.timeout(0), append=False)  # the child applies the real timeout
            if group not in groups:
                groups[group] = []
                anchored.setdefault(module, []).append(group)
            groups[group].append(item)
        self.queue = list(groups)
        if self.background:  # in-process tests first; the groups' children run beside them
            items[:] = [it for it in items if GROUP_KEY not in it.stash] + [it for g in groups for it in groups[g]]
            self.items = list(items)
            return
        order: list[Any] = []
        for k, item in enumerate(items):
            if GROUP_KEY not in item.stash:
                order.append(item)
            module = item.nodeid.split("::")[0]
            if k + 1 == len(items) or items[k + 1].nodeid.split("::")[0] != module:  # the module's last test
                for group in anchored.pop(module, []):
                    order.extend(groups[group])
        items[:] = order
        self.items = list(items)

    def _child_argv(self, nodeids: list[str], basetemp: Path) -> list[str]:
        opt = self.config.option
        argv = [sys.executable, "-m", "pytest", *nodeids, "-p", "no:cacheprovider", "-q", "--no-header"]
        argv += [f"--basetemp={basetemp}", f"--capture={getattr(opt, 'capture', 'fd')}"]
        argv += [f"--tb={getattr(opt, 'tbstyle', 'auto')}"]
        if getattr(opt, "showlocals", False):
            argv.append("--showlocals")
        if getattr(opt, "timeout", None) is not None:
            argv.append(f"--timeout={opt.timeout}")
        for w in getattr(opt, "pythonwarnings", None) or []:
            argv += ["-W", w]
        return argv

    def _start(self, group: str) -> ChildRun:
        # the group's tests not yet run (after a child died, a new one takes over from the next test)
        nodeids = [
            it.nodeid for it in self.items if it.stash.get(GROUP_KEY, None) == group and it.nodeid not in self.processed
        ]
        slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", group)[-80:]
        root = self.config._tmp_path_factory.mktemp(f"isolated-{slug}", numbered=True)  # type: ignore[attr-defined]
        reports, log = root / "reports.jsonl", root / "output.log"
        env = dict(os.environ, **{CHILD_ENV: str(reports)})
        env.pop(RESOURCES_ENV, None)
        live = getattr(self.config.option, "capture", "fd") == "no"  # -s: the child prints to our terminal
        with open(os.devnull if live else log, "wb") as out:
            popen = subprocess.Popen(
                self._child_argv(nodeids, root / "tmp"),
                cwd=self.config.rootpath,
                env=env,
                stdout=None if live else out,
                stderr=None if live else subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,  # killed as a group: the child and anything it started
            )
        now = time.monotonic()
        run = ChildRun(group, nodeids, popen, reports, log, now, last_progress=now)
        self.runs[group] = run
        self.started.add(group)
        return run

    def _pump(self) -> None:
        """Start queued groups' children while fewer than ``background`` children are still running."""
        if not self.background:
            return
        running = sum(1 for r in self.runs.values() if not r.reap())
        for group in self.queue:
            if running >= self.background:
                break
            if group not in self.started:
                self._start(group)
                running += 1

    def _finish(self, run: ChildRun) -> None:
        deadline = time.monotonic() + 120.0
        while not run.reap() and time.monotonic() < deadline:
            time.sleep(0.1)
        run.kill()
        run.poll_reports()
        self._emit_warnings(run)
        self.runs.pop(run.group, None)
        self.finished.append(run)

    def _wait_for(self, run: ChildRun, item: pytest.Item) -> str | None:
        """Wait until ``item``'s reports are in; a failure text if the child died or hung first."""
        limit = item.stash.get(TIMEOUT_KEY, 0.0)
        waiting_since = time.monotonic()
        while True:
            run.poll_reports()
            self._pump()
            # the child started this test at about its latest report (or its own start): the allowance
            # runs from then, so a child that ran in the background is judged by its own progress
            first = not run.reports and not run.done
            allowance = (limit if limit > 0 else 3600.0) + 60.0 + (STARTUP_GRACE_S if first else 0.0)
            deadline = max(waiting_since, run.last_progress) + allowance
            if item.nodeid in run.done:
                return None
            if run.reap():
                run.poll_reports()
                if item.nodeid in run.done:
                    return None
                why = "; ".join(run.collect_errors) or "it did not report this test"
                return (
                    f"isolated pytest subprocess for {run.group} exited with {run.returncode} before "
                    f"{item.nodeid} finished ({why}); output {run.log_path}:\n{run.log_tail()}"
                )
            if time.monotonic() > deadline:
                run.kill()
                return (
                    f"isolated pytest subprocess for {run.group} gave no result for {item.nodeid} within "
                    f"{allowance:.0f} s (timeout {limit:.0f} s + allowance); killed. Output {run.log_path}:\n"
                    f"{run.log_tail()}"
                )
            time.sleep(0.05)

    def _emit_warnings(self, run: ChildRun) -> None:
        """Pass the child's recorded warnings to our own warning summary."""
        for w in run.warnings:
            category = _warning_category(w["category"])
            msg = warnings.WarningMessage(category(w["message"]), category, w["filename"], w["lineno"])
            self.config.hook.pytest_warning_recorded.call_historic(
                kwargs={"warning_message": msg, "when": w["when"], "nodeid": w["nodeid"], "location": None}
            )
        run.warnings.clear()

    @pytest.hookimpl(tryfirst=True)
    def pytest_runtest_protocol(self, item: pytest.Item, nextitem: pytest.Item | None) -> bool | None:
        self._pump()
        group = item.stash.get(GROUP_KEY, None)
        if group is None:
            return None
        run = self.runs.get(group) or self._start(group)
        ihook = item.ihook
        ihook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
        # what pytest's own teardown phase would do: finish the fixtures (of earlier tests) that the next
        # test does not share, so that it starts from a consistent setup stack
        finish = pytest.CallInfo.from_call(lambda: item.session._setupstate.teardown_exact(nextitem), "teardown")
        problem = self._wait_for(run, item)
        self._emit_warnings(run)
        if problem is None:
            for data in run.reports.pop(item.nodeid):
                rep = self.config.hook.pytest_report_from_serializable(config=self.config, data=data)
                ihook.pytest_runtest_logreport(report=rep)
        else:
            got = run.reports.pop(item.nodeid, [])
            for data in got:
                ihook.pytest_runtest_logreport(
                    report=self.config.hook.pytest_report_from_serializable(config=self.config, data=data)
                )
            phase: Literal["setup", "call"] = "call" if any(d["when"] == "setup" for d in got) else "setup"
            rep = pytest.TestReport(item.nodeid, item.location, {}, "failed", problem, phase, [], 0.0)
            ihook.pytest_runtest_logreport(report=rep)
        if finish.excinfo is not None:  # a fixture of an earlier test failed to finish
            ihook.pytest_runtest_logreport(report=pytest.TestReport.from_item_and_call(item, finish))
        ihook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
        self.processed.add(item.nodeid)
        # done with this child after its last test, or when it died without this test's result (the next
        # test of the group then gets a new child); a child that ran ahead in the background and exited
        # after its last report is not finished before the main process has shown all of its reports
        if item.nodeid == run.nodeids[-1] or (problem is not None and run.returncode is not None):
            self._finish(run)
        return True

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        self.durations[report.nodeid] = self.durations.get(report.nodeid, 0.0) + float(report.duration)

    def pytest_sessionfinish(self, session: pytest.Session, exitstatus: int) -> None:
        for run in list(self.runs.values()):  # -x, Ctrl-C: stop children that still run
            run.kill()
            self._finish(run)

    def pytest_unconfigure(self, config: pytest.Config) -> None:
        if self.fleet_cache is not None:  # GBs of pickled fleets: never leave them behind
            shutil.rmtree(self.fleet_cache, ignore_errors=True)
            os.environ.pop(CACHE_ENV, None)

    # the end-of-run account
    def figures(self) -> dict[str, Any]:
        return {
            "main_maxrss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
            "descendants_maxrss_kb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
            "isolated": [
                {
                    "group": r.group,
                    "tests": len(r.nodeids),
                    "maxrss_kb": r.maxrss_kb,
                    "child_self_maxrss_kb": (r.end or {}).get("maxrss_kb"),
                    "wall_s": round(r.wall_s, 1),
                    "returncode": r.returncode,
                }
                for r in sorted(self.finished, key=lambda r: -r.maxrss_kb)
            ],
            "slowest": [
                {"nodeid": n, "duration_s": round(d, 2), "timeout_s": self.timeouts.get(n, 0.0)}
                for n, d in self.slowest(25)
            ],
        }

    def slowest(self, n: int) -> Iterator[tuple[str, float]]:
        yield from sorted(self.durations.items(), key=lambda kv: -kv[1])[:n]

    def pytest_terminal_summary(self, terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
        tr = terminalreporter
        figs = self.figures()
        tr.write_sep("=", "slowest tests and their timeouts (headroom = timeout / duration, target ≥ 3)")
        for row in figs["slowest"][:15]:
            t, d = row["timeout_s"], row["duration_s"]
            room = t / d if t > 0 and d > 0 else float("inf")
            flag = "  <-- under 3x" if room < HEADROOM else ""
            tr.write_line(f"{d:8.1f} s  timeout {t:6.0f} s  headroom {room:6.1f}x  {row['nodeid']}{flag}")
        tr.write_sep("=", "peak resident set per test process")
        tr.write_line(f"{_gb(figs['main_maxrss_kb']):>9}  pytest main")
        for r in figs["isolated"]:
            tr.write_line(
                f"{_gb(r['maxrss_kb']):>9}  isolated subprocess ({r['tests']} tests, {r['wall_s']:.0f} s): {r['group']}"
            )
        tr.write_line(f"{_gb(figs['descendants_maxrss_kb']):>9}  largest of all processes pytest main started")
        path = os.environ.get(RESOURCES_ENV)
        if path:
            Path(path).write_text(json.dumps(figs, indent=1))


def configure(config: pytest.Config) -> None:
    """Register the child or the main-process side (called from ``tests/conftest.py``'s ``pytest_configure``)."""
    child = os.environ.get(CHILD_ENV)
    if child:
        config.pluginmanager.register(ChildPlugin(config, child), "haulwise-isolation-child")
    elif not config.pluginmanager.has_plugin("haulwise-isolation"):
        config.pluginmanager.register(IsolationPlugin(config), "haulwise-isolation")
