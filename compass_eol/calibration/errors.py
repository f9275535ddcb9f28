"""Errors raised by the calibration package.

All subclass :class:`ValueError`, so a caller may catch either. Each message
names the file, row, column or parameter at fault; the CLI prints it as one
line and exits with status 2.
"""

from compass_eol.common.errors import BadInputError


class CalibrationError(BadInputError, ValueError):
    """Base class of every error this package raises on bad input or data."""


class DatasetError(CalibrationError):
    """A calibration dataset (CSV or sidecar) is malformed."""


class FieldError(CalibrationError):
    """The local magnetic field is missing or out of range."""


class ParamsError(CalibrationError):
    """A parameters file is malformed or describes an unusable model."""


class InsufficientDataError(CalibrationError):
    """The data lack the samples or excitation the requested model needs."""


class UnstableModelError(CalibrationError):
    """A recursive model whose spectral radius is at or above the limit."""


class SensorFaultError(CalibrationError):
    """The data show a faulty sensor (for example a magnetometer axis that does not respond).

    ``measurement``/``value``/``low``: the response that failed (measured over
    predicted variation of the weakest axis) and its lower bound, so a station
    can record the defect as a failed measurement.
    """

    def __init__(self, message: str, measurement: str = "", value: float | None = None, low: float | None = None):
        super().__init__(message)
        self.measurement, self.value, self.low = measurement, value, low
