"""Bench helper: run the service under uvicorn with the report cache on or off (``--cache-size 0``), the
rollup on or off (``HAULWISE_REPORT_ROLLUP``), and ``POST /_bench/clear-cache`` to make the next request cold."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def main() -> None:
    import uvicorn

    from service.app import create_app
    from service.reports import service as svc
    from service.settings import Settings

    ap = argparse.ArgumentParser()
    ap.add_argument("--db", required=True)
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--cache-size", type=int, default=64)
    a = ap.parse_args()
    svc.PERIOD_CACHE.size = a.cache_size
    app = create_app(Settings(database_url=a.db, log_json=False, log_level="WARNING"))

    def clear() -> dict[str, bool]:  # bench only: the next request of every period is cold
        svc.PERIOD_CACHE.clear()
        return {"cleared": True}

    app.add_api_route("/_bench/clear-cache", clear, methods=["POST"])
    uvicorn.run(app, host="127.0.0.1", port=a.port, log_level="warning", access_log=False)


if __name__ == "__main__":
    main()
