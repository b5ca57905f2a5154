"""Haulwise numerics: pure functions over arrays and frames (no web, no ORM).

Data flows down: ``signals``/``tripdata``/``archive`` (raw data) → ``trip`` (per-trip steps) →
``fleet`` (fits across trips) → ``drivermodel`` (MPC driver models, AAP what-ifs). ``emulator``
produces realistic logger data with ground truth; ``can`` decodes raw FMS/J1939 frames.
"""

from pathlib import Path

#: Reference data shipped with the package (copies of shared/data with their licences).
DATA_DIR = Path(__file__).resolve().parent / "data"
