"""The station's operations beside the run engine: the heartbeat to the line database, `compass-eol doctor`'s
checks, the station's log (docs/architecture.md). Below stations: nothing here imports the run engine.
"""
