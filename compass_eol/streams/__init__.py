"""The streams of a run, below the run engine: both streams logged for a cycle (recorder), the reference
aligned onto the compass (aligned, slotlog), the verification scores, the live heading error, the run's data
files and the parameter block written back. Only calibration and fixture below them (docs/architecture.md).
"""
