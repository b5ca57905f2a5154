"""The isolation plugin (tests/isolation.py): isolated groups run in child processes beside the main one.

Each case runs a small generated test suite in a fresh ``pytest`` (pytester) with the plugin registered the
way ``tests/conftest.py`` does, and checks what the main process reported.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

REPO = Path(__file__).resolve().parents[1]

CONFTEST = """
from tests import isolation

def pytest_configure(config):
    isolation.configure(config)
"""

INI = """
[pytest]
markers =
    isolated(group=None): run in a child process
timeout = 120
"""


@pytest.fixture
def suite(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> pytest.Pytester:
    pytester.makeconftest(CONFTEST)
    pytester.makeini(INI)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    monkeypatch.delenv("HAULWISE_TEST_RESOURCES", raising=False)
    monkeypatch.delenv("HAULWISE_TEST_FLEET_CACHE", raising=False)
    monkeypatch.delenv("HAULWISE_ISOLATED_REPORTS", raising=False)
    return pytester


def _modules(suite: pytest.Pytester, flag: Path) -> None:
    """An in-process test that can pass only if the isolated test of another module runs at the same time."""
    suite.makepyfile(
        test_a_inprocess=f"""
import os, time
from pathlib import Path

def test_waits_for_the_isolated_test():
    flag = Path({str(flag)!r})
    deadline = time.monotonic() + float(os.environ.get("WAIT_S", "60"))
    while not flag.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert flag.exists(), "the isolated test did not run beside this one"
    assert int(flag.read_text()) != os.getpid()
""",
        test_b_isolated=f"""
import os
from pathlib import Path
import pytest

pytestmark = pytest.mark.isolated(group="g1")

def test_writes_flag():
    Path({str(flag)!r}).write_text(str(os.getpid()))

def test_fails_with_message():
    assert 1 + 1 == 3, "arithmetic as planted"
""",
    )


def test_background_child_runs_beside_the_main_process_and_reports_back(suite: pytest.Pytester, tmp_path: Path) -> None:
    _modules(suite, tmp_path / "flag")
    result = suite.runpytest_subprocess("-p", "no:cacheprovider", "-rA")
    result.assert_outcomes(passed=2, failed=1)
    result.stdout.fnmatch_lines(["*arithmetic as planted*"])
    result.stdout.fnmatch_lines(["*isolated subprocess (2 tests*: g1*"])


def test_inline_mode_runs_the_group_after_its_module_with_nothing_beside_it(
    suite: pytest.Pytester, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _modules(suite, tmp_path / "flag")
    monkeypatch.setenv("HAULWISE_TEST_BACKGROUND", "0")
    monkeypatch.setenv("WAIT_S", "3")
    result = suite.runpytest_subprocess("-p", "no:cacheprovider")
    # the in-process test runs first and alone: it gives up waiting for a flag nobody writes yet
    result.assert_outcomes(passed=1, failed=2)
    result.stdout.fnmatch_lines(["*the isolated test did not run beside this one*"])


def test_groups_queue_one_child_at_a_time_and_a_dead_child_is_replaced(suite: pytest.Pytester, tmp_path: Path) -> None:
    log = tmp_path / "log"
    body = f"""
import time
import pytest

def test_span():
    with open({str(log)!r}, "a") as f:
        f.write(f"start {{time.monotonic()}}\\n")
    time.sleep(1.0)
    with open({str(log)!r}, "a") as f:
        f.write(f"end {{time.monotonic()}}\\n")
"""
    suite.makepyfile(
        test_g1=body.replace("import pytest", "import pytest\npytestmark = pytest.mark.isolated(group='one')"),
        test_g2=body.replace("import pytest", "import pytest\npytestmark = pytest.mark.isolated(group='two')"),
        test_g3="""
import os
import pytest

pytestmark = pytest.mark.isolated(group="crashy")

def test_dies():
    os._exit(3)

def test_after():
    assert True

def test_after_too():
    assert True
""",
    )
    result = suite.runpytest_subprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=4, failed=1)
    result.stdout.fnmatch_lines(["*exited with 3 before*test_dies*"])
    lines = [ln.split() for ln in log.read_text().splitlines()]
    starts = sorted(float(t) for kind, t in lines if kind == "start")
    ends = sorted(float(t) for kind, t in lines if kind == "end")
    assert len(starts) == len(ends) == 2
    assert starts[1] >= ends[0], "the second group's child started before the first one's test ended"
