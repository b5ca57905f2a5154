"""Fleet emulator: physics-based trucks, drivers, roads and loggers with ground truth (issue 3).

Entry points (see each module):

* :func:`pipelines.emulator.fleet.simulate_fleet` / :func:`~pipelines.emulator.fleet.write_fleet` with a
  :class:`~pipelines.emulator.fleet.FleetConfig` — the whole fleet, trip by trip, or written to disk.
* :func:`pipelines.emulator.logger.transmit` — reorder/duplicate packets like a phone on a flaky link.
* Building blocks: :mod:`~pipelines.emulator.engine` (VECTO map scaled to Table 2-2),
  :mod:`~pipelines.emulator.vehicle` (100 Hz longitudinal model + driver), :mod:`~pipelines.emulator.roads`
  (generated routes, DEM), :mod:`~pipelines.emulator.osm` (real OSM roads), :mod:`~pipelines.emulator.drivers`
  (styles), :mod:`~pipelines.emulator.logger` (Table 2-1 signals), :mod:`~pipelines.emulator.truth`.
"""
