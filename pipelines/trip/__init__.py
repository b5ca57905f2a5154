"""Per-trip pipeline steps (thesis Chapter 2, §2.2–2.3): one module per physical concept.

``resample`` → ``filtering`` → ``gears`` → ``elevation``/``gradient`` → ``mass`` → ``traction`` →
``segmentation`` → ``states`` → ``junctions``. :mod:`pipelines.flows` composes them; steps never
import ``pipelines.fleet`` or ``service``.
"""


class TripInputError(ValueError):
    """Bad input to a trip step: the message names the field, the value and what was expected."""
