"""The simulated fixture on the real wire protocols: drives, the reference, the compass firmware and its
physics, faults, the [sim] table, simulated datasets (docs/protocols.md).
"""
