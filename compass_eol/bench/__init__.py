"""Benchmarks (`compass-eol bench ...`) and the simulated datasets they and the tests use.

Above every other layer: it drives the calibration methods, the simulated
fixture, the station and the stores, and writes docs/benchmarks.md. Nothing
below imports it.
"""
