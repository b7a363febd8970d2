"""Local metres (x east, y north, z up, Alice at the origin) <-> WGS84 about a home.

The conversion is pymap3d's ENU <-> geodetic on the WGS84 ellipsoid, so any other tool using
the same library and home gets the same numbers. The home altitude is taken as the
ellipsoidal height of the ENU origin; mission altitudes are relative to home (MAVLink frame
GLOBAL_RELATIVE_ALT), so the geoid separation cancels out.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

from ..errors import HomeError


@dataclass(frozen=True)
class Home:
    """The ENU origin: where Alice stands (and the vehicle's home)."""

    lat_deg: float
    lon_deg: float
    alt_m: float  # metres above mean sea level

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "alt_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise HomeError(f"home {name}: must be a finite number, got {v!r}")
        if not -90.0 <= self.lat_deg <= 90.0:
            raise HomeError(f"home lat_deg: must lie in [-90, 90] degrees, got {self.lat_deg!r}")
        if abs(self.lat_deg) > 89.0:
            # ENU about a pole is degenerate (east is undefined) and autopilots refuse it.
            raise HomeError("home lat_deg: must lie within 89 degrees of the equator, got "
                            f"{self.lat_deg!r}")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise HomeError(f"home lon_deg: must lie in [-180, 180] degrees, got {self.lon_deg!r}")
        if not -500.0 <= self.alt_m <= 10000.0:
            raise HomeError(f"home alt_m: must lie in [-500, 10000] m AMSL, got {self.alt_m!r}")

    def as_list(self) -> list[float]:
        return [float(self.lat_deg), float(self.lon_deg), float(self.alt_m)]


#: ArduPilot SITL's default location, CMAC (Canberra Model Aircraft Club).
CMAC = Home(-35.363261, 149.165230, 584.0)


def parse_home(text: str) -> Home:
    """`"LAT,LON,ALT"` (degrees, degrees, metres AMSL) -> Home; HomeError on bad input."""
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 3:
        raise HomeError(f"home: expected LAT,LON,ALT (three numbers), got {text!r}")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise HomeError(f"home: expected LAT,LON,ALT (three numbers), got {text!r}") from None
    return Home(lat, lon, alt)


def enu_to_geodetic(x_m: np.ndarray | float, y_m: np.ndarray | float, z_m: np.ndarray | float,
                    home: Home) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local ENU metres -> (lat_deg, lon_deg, h_m ellipsoidal) about `home`."""
    lat, lon, h = pymap3d.enu2geodetic(np.asarray(x_m, float), np.asarray(y_m, float),
                                       np.asarray(z_m, float), home.lat_deg, home.lon_deg,
                                       home.alt_m, deg=True)
    return np.asarray(lat, float), np.asarray(lon, float), np.asarray(h, float)


def geodetic_to_enu(lat_deg: np.ndarray | float, lon_deg: np.ndarray | float,
                    h_m: np.ndarray | float, home: Home) -> tuple[np.ndarray, np.ndarray,
                                                                  np.ndarray]:
    """(lat_deg, lon_deg, h_m ellipsoidal) -> local ENU metres about `home`."""
    e, n, u = pymap3d.geodetic2enu(np.asarray(lat_deg, float), np.asarray(lon_deg, float),
                                   np.asarray(h_m, float), home.lat_deg, home.lon_deg,
                                   home.alt_m, deg=True)
    return np.asarray(e, float), np.asarray(n, float), np.asarray(u, float)


def deg_to_e7(deg: np.ndarray | float) -> np.ndarray:
    """Degrees -> MAVLink int32 degE7 (rounded to nearest, 1e-7 deg ~ 1.1 cm)."""
    return np.rint(np.asarray(deg, float) * 1e7).astype(np.int64)


def relative_to_local(lat_e7: int, lon_e7: int, relative_alt_m: float, home: Home
                      ) -> tuple[float, float, float]:
    """A vehicle fix (degE7, height above home) -> local (x east, y north, z up) metres.

    x and y come from pymap3d about home; z is the height above home as the autopilot reports
    it (`GLOBAL_POSITION_INT.relative_alt`), the same reference the mission items use.
    """
    e, n, _ = geodetic_to_enu(lat_e7 / 1e7, lon_e7 / 1e7, home.alt_m + relative_alt_m, home)
    return float(e), float(n), float(relative_alt_m)
