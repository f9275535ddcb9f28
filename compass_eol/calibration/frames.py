"""Frames, attitude and tilt-compensated heading (docs/conventions.md).

Body x forward, y right, z down; reference NED with magnetic north. ZYX Euler
angles: heading psi, pitch theta, roll phi, with

.. math:: C_{nb} = R_z(\\psi) R_y(\\theta) R_x(\\phi), \\qquad x_b = C_{nb}^T x_n .

All functions take and return whole arrays; angles in degrees at the API.
"""

from __future__ import annotations

import numpy as np

#: Standard gravity, m/s^2.
G0 = 9.80665


def wrap180(deg: np.ndarray) -> np.ndarray:
    """Wrap angles to (-180, 180] degrees."""
    w = np.mod(np.asarray(deg, dtype=float) + 180.0, 360.0) - 180.0
    return np.where(w == -180.0, 180.0, w)


def dcm_nb(heading: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Body-to-NED direction cosine matrices, shape (..., 3, 3), angles in degrees."""
    psi, th, ph = (np.radians(np.asarray(a, dtype=float)) for a in (heading, pitch, roll))
    cps, sps = np.cos(psi), np.sin(psi)
    cth, sth = np.cos(th), np.sin(th)
    cph, sph = np.cos(ph), np.sin(ph)
    c = np.empty(np.broadcast(psi, th, ph).shape + (3, 3))
    c[..., 0, 0] = cps * cth
    c[..., 0, 1] = cps * sth * sph - sps * cph
    c[..., 0, 2] = cps * sth * cph + sps * sph
    c[..., 1, 0] = sps * cth
    c[..., 1, 1] = sps * sth * sph + cps * cph
    c[..., 1, 2] = sps * sth * cph - cps * sph
    c[..., 2, 0] = -sth
    c[..., 2, 1] = cth * sph
    c[..., 2, 2] = cth * cph
    return c


def mounted(heading, pitch, roll, mount_deg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Attitude of a unit mounted at ``mount_deg`` (heading, pitch, roll) on a body at the given attitude:
    C_nb(unit) = C_nb(body) C_nb(mount). Degrees in and out, heading in [0, 360)."""
    c = dcm_nb(heading, pitch, roll) @ dcm_nb(*mount_deg)
    h = np.degrees(np.arctan2(c[..., 1, 0], c[..., 0, 0]))
    p = np.degrees(np.arcsin(np.clip(-c[..., 2, 0], -1.0, 1.0)))
    r = np.degrees(np.arctan2(c[..., 2, 1], c[..., 2, 2]))
    return np.mod(h, 360.0), p, r


def field_ned(intensity_uT: float, inclination_deg: float) -> np.ndarray:
    """Local field in the magnetic NED frame (declination removed), uT."""
    inc = np.radians(inclination_deg)
    return intensity_uT * np.array([np.cos(inc), 0.0, np.sin(inc)])


def body_field(heading, pitch, roll, intensity_uT: float, inclination_deg: float) -> np.ndarray:
    """Field the reference attitude predicts in body axes, shape (..., 3), uT.

    Long arrays go in blocks: the rotation matrices (9 floats a sample) are never held for all of them."""
    f = field_ned(intensity_uT, inclination_deg)
    heading, pitch, roll = np.broadcast_arrays(*(np.asarray(x, float) for x in (heading, pitch, roll)))
    if heading.ndim != 1 or len(heading) <= BLOCK:
        return np.einsum("...ji,j->...i", dcm_nb(heading, pitch, roll), f)
    return np.concatenate([np.einsum("...ji,j->...i", dcm_nb(heading[s:s + BLOCK], pitch[s:s + BLOCK],
                                                            roll[s:s + BLOCK]), f)
                           for s in range(0, len(heading), BLOCK)])


#: Samples per block of the per-sample rotations in :func:`body_field`.
BLOCK = 65536


def body_specific_force(pitch, roll) -> np.ndarray:
    """Specific force at rest in body axes, (n, 3) m/s^2; level gives (0, 0, -g)."""
    th, ph = np.radians(np.asarray(pitch, float)), np.radians(np.asarray(roll, float))
    return G0 * np.stack([np.sin(th), -np.cos(th) * np.sin(ph), -np.cos(th) * np.cos(ph)], axis=-1)


def tilt_from_accel(acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pitch and roll in degrees from specific force (n, 3)."""
    acc = np.asarray(acc, dtype=float)
    fx, fy, fz = acc[..., 0], acc[..., 1], acc[..., 2]
    roll = np.degrees(np.arctan2(-fy, -fz))
    pitch = np.degrees(np.arctan2(fx, np.hypot(fy, fz)))
    return pitch, roll


def tilt_compensated_heading(mag: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """Magnetic heading in [0, 360) degrees from body field (n, 3) and specific force (n, 3).

    The field is levelled with the accelerometer's pitch and roll, then
    :math:`\\psi = \\operatorname{atan2}(-B_{fy}, B_{fx})`.
    """
    mag = np.asarray(mag, dtype=float)
    pitch, roll = tilt_from_accel(acc)
    th, ph = np.radians(pitch), np.radians(roll)
    mx, my, mz = mag[..., 0], mag[..., 1], mag[..., 2]
    bfx = mx * np.cos(th) + (my * np.sin(ph) + mz * np.cos(ph)) * np.sin(th)
    bfy = my * np.cos(ph) - mz * np.sin(ph)
    return np.mod(np.degrees(np.arctan2(-bfy, bfx)), 360.0)
