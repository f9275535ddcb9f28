"""ACME S1: a compass with its own ASCII protocol that holds only the static calibration model."""
