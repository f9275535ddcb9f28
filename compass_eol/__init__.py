"""compass-eol: the end-of-line calibration station for tilt-compensated electronic compasses.

Rooms, bottom to top (docs/architecture.md): common, calibration, fixture, sim, recipes, results,
quality, stations; the front ends bench, panel and cli on top. Imports go downward only.
"""
