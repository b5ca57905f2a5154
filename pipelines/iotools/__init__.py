"""Readers of third-party trip files into :class:`~pipelines.tripdata.RawTrip` (file I/O kept out of the numerics)."""
