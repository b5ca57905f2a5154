"""ASGI entry point for uvicorn (``service.asgi:app``): the app built from the environment's settings.

Once the app is built, every object that exists is moved out of the garbage collector's reach
(``gc.freeze``): a full collection over the ≈ 300 k objects of an imported app takes 0.1–0.4 s and
would stall every request in flight — the largest source of ingest tail latency before (issue 17).
"""

import gc

from service.app import create_app

app = create_app()
gc.collect()
gc.freeze()
