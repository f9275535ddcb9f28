"""Benchmarks (`compass-eol bench ...`): the figures of docs/benchmarks.md.

A front end: it drives the calibration methods, the simulated fixture, the station and the stores; only
the command line (cli/bench.py) imports it.
"""
