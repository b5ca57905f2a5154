"""A ``haulwise worker`` whose only job kind is ``fault_sleep`` (slow, with progress), for the fault suite.

Run as ``python tests/faults/slow_worker.py``: the real :class:`service.worker.Worker` (claim with a lease,
heartbeat, finish only while holding the lease) with a short lease so a SIGKILLed worker's job is taken
over within seconds. Each execution is appended to ``$HAULWISE_FAULT_EXEC_LOG`` so the audit can show that
killed executions were re-run while the job's result was written once.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from service import tasks


def fault_sleep(ctx: Any) -> dict[str, Any]:
    log = os.environ["HAULWISE_FAULT_EXEC_LOG"]
    with open(log, "a") as f:
        f.write(f"{ctx.job_id} {os.getpid()}\n")
    steps = int(ctx.payload.get("steps", 8))
    for i in range(steps):
        time.sleep(float(ctx.payload.get("step_s", 0.25)))
        ctx.progress((i + 1) / steps)
    return {"job_id": ctx.job_id, "pid": os.getpid(), "token": ctx.payload["token"]}


def main() -> int:
    from service.db import get_engine
    from service.observability import configure_logging
    from service.worker import Worker

    tasks.HANDLERS.clear()
    tasks.HANDLERS["fault_sleep"] = fault_sleep
    configure_logging("INFO", True)
    Worker(get_engine(), concurrency=1, lease_s=float(os.environ.get("FAULT_LEASE_S", "3")), poll_s=0.2).run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
