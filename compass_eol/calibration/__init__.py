"""The calibration methods on whole arrays: frames, heading, the local field, the dataset format, the
dynamic model, multi-position and ellipsoid fitting, metrics (docs/calibration.md). No device I/O.
"""
