"""The local geomagnetic field: given explicitly or from WMM2025 via pygeomag."""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass

from .errors import FieldError

#: Accepted total intensity, uT. Earth's surface field is 22-67 uT; the margin
#: allows for shielded rooms and test coils without accepting unit mistakes (nT, G).
INTENSITY_RANGE_UT = (5.0, 100.0)
#: The least horizontal field a heading can be taken from, uT: below it (within a few degrees of a
#: magnetic dip pole, where compasses are specified not to work) a tenth of a uT of sensor noise is
#: degrees of heading, and at an inclination of +-90 deg there is no heading at all.
MIN_HORIZONTAL_UT = 2.0


@dataclass(frozen=True)
class LocalField:
    """Total intensity (uT), inclination (deg, positive down) and declination (deg, east positive)."""

    #: Total field intensity F, uT.
    intensity_uT: float
    #: Inclination (dip) I, degrees, positive when the field points below the horizon.
    inclination_deg: float
    #: Declination D, degrees east of true north. Calibration uses magnetic heading and ignores it.
    declination_deg: float = 0.0

    def __post_init__(self) -> None:
        lo, hi = INTENSITY_RANGE_UT
        f, i, d = self.intensity_uT, self.inclination_deg, self.declination_deg
        if not (isinstance(f, (int, float)) and math.isfinite(f) and lo <= f <= hi):
            raise FieldError(f"field intensity {f!r} uT is outside {lo:g}..{hi:g} uT")
        if not (isinstance(i, (int, float)) and math.isfinite(i) and -90.0 <= i <= 90.0):
            raise FieldError(f"field inclination {i!r} deg is outside -90..90 deg")
        if not (isinstance(d, (int, float)) and math.isfinite(d) and -180.0 <= d <= 180.0):
            raise FieldError(f"field declination {d!r} deg is outside -180..180 deg")
        if self.horizontal_uT < MIN_HORIZONTAL_UT:
            raise FieldError(f"field inclination {i:g} deg at {f:g} uT leaves {self.horizontal_uT:.2f} uT horizontal, "
                             f"under the {MIN_HORIZONTAL_UT:g} uT a heading needs (no heading at a magnetic dip pole)")

    @property
    def horizontal_uT(self) -> float:
        return self.intensity_uT * math.cos(math.radians(self.inclination_deg))

    @classmethod
    def from_wmm(cls, latitude_deg: float, longitude_deg: float, altitude_km: float,
                 date: _dt.date) -> LocalField:
        """Field from the World Magnetic Model 2025 (valid 2025-2030)."""
        from pygeomag import GeoMag, decimal_year_from_date

        if not -90.0 <= latitude_deg <= 90.0:
            raise FieldError(f"latitude {latitude_deg} deg is outside -90..90")
        if not -180.0 <= longitude_deg <= 360.0:
            raise FieldError(f"longitude {longitude_deg} deg is outside -180..360")
        gm = GeoMag(coefficients_file="wmm/WMM_2025.COF")
        try:
            r = gm.calculate(glat=latitude_deg, glon=longitude_deg, alt=altitude_km,
                             time=decimal_year_from_date(date))
        except Exception as e:  # pygeomag raises bare Exception outside the model's lifespan
            raise FieldError(f"WMM2025 cannot give the field for {date.isoformat()}: {e}") from e
        return cls(intensity_uT=r.f / 1000.0, inclination_deg=r.i, declination_deg=r.d)
