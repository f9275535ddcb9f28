"""Recipes: what a station does to a unit and the limits it is judged by (TOML, validated before any motion).

A recipe names its sample rate, the calibration poses (each a full turn of
static points with dwell and settling), the method and model orders, the
verification sequence (static points and at least one full turn at a stated
rate, on the unit's own calibrated output) and the limits. Limits are named
measurements with units and low/high bounds, as in OpenHTF: the verdict
follows from them. docs/recipes.md documents every key.
"""

from __future__ import annotations

import enum
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

from compass_eol.common.errors import BadInputError
from compass_eol.common.fileio import InputError, read_bytes
from compass_eol.common.shipped import missing, resolve
from compass_eol.common.toml_table import TomlTable, read_toml

METHODS = ("dynamic", "multiposition", "ellipsoid")
RATES_HZ = (50, 100, 200)
MAX_TILT_DEG = 45.0
#: Poses per phase and full turns per verification pose: beyond these a recipe is a mistake, not a plan.
MAX_POSES = 24
MAX_TURNS = 8
#: Measurements a station produces; a limit must name one of these.
MEASUREMENTS = {
    "static_heading_rmse": "deg", "dynamic_heading_rmse": "deg", "static_heading_max_error": "deg",
    "dynamic_heading_max_error": "deg", "spectral_radius": "", "fit_residual_rms": "uT",
    "fit_static_heading_rmse": "deg", "fit_dynamic_heading_rmse": "deg", "stream_delay": "ms",
    # how the fit ended: 1 or 0 (recorded; a recipe may limit them)
    "fit_converged": "", "fit_at_constraint": "", "fit_iteration_cap": "", "fit_iterations": "",
    # a sensor axis's measured over predicted variation (a dead axis is near 0)
    "magnetometer_axis_response": "", "accelerometer_axis_response": "",
    # the hard iron the fit finds, per sensor axis (a magnetised fixture moves it for every unit)
    "hard_iron_x_uT": "uT", "hard_iron_y_uT": "uT", "hard_iron_z_uT": "uT",
}
#: Measurements taken on the unit's own output after write-back; a recipe without verification cannot limit them.
VERIFICATION_MEASUREMENTS = ("static_heading_rmse", "dynamic_heading_rmse", "static_heading_max_error",
                             "dynamic_heading_max_error")
#: Limits every recipe has, with and without a verification phase.
REQUIRED_LIMITS = {True: ("static_heading_rmse", "dynamic_heading_rmse"),
                   False: ("fit_static_heading_rmse", "fit_dynamic_heading_rmse")}


class PhaseName(enum.StrEnum):
    """The station's phases, declared here once: a recipe's ``phases`` names them, the phase runner's table
    (stations/slots.py) runs them, a golden check (quality/golden.py) leaves write-back out. A member is
    its text (``PhaseName.HOME == "home"``), as records, logs and the panel carry it."""

    SELF_CHECK = "self-check"
    HOME = "home"
    CALIBRATION = "calibration"
    FIT = "fit"
    WRITE_BACK = "write-back"
    VERIFICATION = "verification"


#: The station's phases in the only order they can run; "needs" must come earlier.
PHASES = tuple(PhaseName)
PHASE_NEEDS = {PhaseName.SELF_CHECK: (), PhaseName.HOME: (PhaseName.SELF_CHECK,),
               PhaseName.CALIBRATION: (PhaseName.HOME,), PhaseName.FIT: (PhaseName.CALIBRATION,),
               PhaseName.WRITE_BACK: (PhaseName.FIT,), PhaseName.VERIFICATION: (PhaseName.WRITE_BACK,)}
#: Fit's stability constraint when the recipe does not set one; the recipe's spectral_radius gate sits below it.
DEFAULT_MAX_SPECTRAL_RADIUS = 0.99


#: Operator steps before motion: at most this many, each this long; pictures of these kinds and size.
MAX_PROMPTS = 8
MAX_PROMPT_CHARS = 240
PICTURE_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml",
                 ".webp": "image/webp"}
MAX_PICTURE_BYTES = 2_000_000


class RecipeError(BadInputError, ValueError):
    """A recipe file is wrong; the message names the file and the key."""


@dataclass(frozen=True)
class Limit:
    """A named measurement's bounds; a missing or NaN value fails it (as OpenHTF's InRange)."""

    name: str
    units: str
    low: float | None = None
    high: float | None = None
    doc: str = ""

    def check(self, value: float | None) -> bool:
        if value is None or not math.isfinite(value):
            return False
        return (self.low is None or value >= self.low) and (self.high is None or value <= self.high)

    def __str__(self) -> str:
        u = f" {self.units}" if self.units else ""
        if self.low is not None and self.high is not None:
            return f"{self.low:g} <= x <= {self.high:g}{u}"
        return f"x >= {self.low:g}{u}" if self.low is not None else f"x <= {self.high:g}{u}"


@dataclass(frozen=True)
class Pose:
    name: str
    pitch_deg: float
    roll_deg: float
    #: Turntable angles (deg, from the pose's start) of the static points, in order.
    headings_deg: tuple[float, ...]
    turn_rate_dps: float
    accel_dps2: float
    dwell_s: float
    settle_s: float
    #: Verification only: full turns after the static points, at these rates (deg/s).
    turns_dps: tuple[float, ...] = ()


@dataclass(frozen=True)
class Prompt:
    """An operator step the panel shows before motion starts, confirmed by the operator."""

    text: str
    #: Absolute path of a picture beside the recipe, or "".
    picture: str = ""
    #: Its SHA-256 (the recipe's hash covers only the TOML text).
    picture_sha256: str = ""
    #: The text in other languages: ((language, text), ...) from ``texts = { de = "...", zh-CN = "..." }``.
    texts: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class Recipe:
    name: str
    version: str
    description: str
    sample_rate_hz: int
    method: str
    p: int
    q: int
    #: The fit's stability constraint (every iterate stays inside it); the gate is the spectral_radius limit.
    max_spectral_radius: float
    poses: tuple[Pose, ...]
    verification: tuple[Pose, ...]
    limits: tuple[Limit, ...]
    path: str = ""
    sha256: str = ""
    #: The phases this recipe runs, in order (see PHASES).
    phases: tuple[PhaseName, ...] = PHASES
    #: Operator steps before motion (the panel; the command line prints them).
    prompts: tuple[Prompt, ...] = ()

    def limit(self, name: str) -> Limit | None:
        return next((lim for lim in self.limits if lim.name == name), None)

    def high(self, name: str) -> float | None:
        """The upper limit on the measurement ``name``; None if the recipe sets none."""
        lim = self.limit(name)
        return None if lim is None else lim.high


def load_recipe(path: str | Path) -> Recipe:
    """A recipe by path, or by the name of a shipped one (``five_pose``, ``fast``, ``quick``)."""
    path = resolve(path, __package__)
    if not path.exists():
        raise RecipeError(missing(path, "recipe", __package__))
    doc, raw = read_toml(path, "recipe", RecipeError)
    return parse_recipe(doc, str(path), hashlib.sha256(raw).hexdigest())


def _printable(t: TomlTable, key: str) -> str:
    """A name that goes into records, reports, exports and terminal lines: printable, 1-64 characters (a
    control character, a terminal's escape code, made the JUnit export not well-formed XML)."""
    v = t.get(key, str)
    if not (1 <= len(v) <= 64 and v.isprintable()):
        raise t.err(key, f"{v[:40]!r}: 1-64 printable characters")
    return v


def _pose(t: TomlTable, defaults: TomlTable, verification: bool) -> Pose:
    name = _printable(t, "name")
    pitch = t.get("pitch_deg", float, lo=-MAX_TILT_DEG, hi=MAX_TILT_DEG)
    roll = t.get("roll_deg", float, lo=-MAX_TILT_DEG, hi=MAX_TILT_DEG)
    if math.hypot(pitch, roll) > MAX_TILT_DEG:
        raise t.err("roll_deg", f"pitch {pitch:g} and roll {roll:g} tilt the unit beyond {MAX_TILT_DEG:g} deg")
    if "headings_deg" in t.data or "headings_deg" in defaults.data:
        src = t if "headings_deg" in t.data else defaults
        hd = src.numbers("headings_deg", ..., -360.0, 720.0, min_len=2)
        if any(b <= a for a, b in zip(hd, hd[1:], strict=False)) or hd[-1] - hd[0] >= 360:
            raise src.err("headings_deg", "angles must increase and span less than one turn")
        t.used.add("static_points")
        defaults.used.add("static_points")
    else:
        n = t.get("static_points", int, lo=2 if not verification else 1, hi=72, fallback=defaults)
        hd = tuple(360.0 * i / n for i in range(n))
    turn = t.get("turn_rate_dps", float, 30.0, lo=1.0, hi=180.0, fallback=defaults)
    turns = ()
    if verification:
        src = t if "turns_dps" in t.data else defaults
        turns = src.numbers("turns_dps", [], 1.0, 180.0)
        t.used.add("turns_dps")
        if len(turns) > MAX_TURNS:
            raise src.err("turns_dps", f"{len(turns)} turns; at most {MAX_TURNS} per pose")
    pose = Pose(name, pitch, roll, hd, turn,
                t.get("accel_dps2", float, 120.0, lo=1.0, hi=2000.0, fallback=defaults),
                t.get("dwell_s", float, 2.0, lo=0.2, hi=60.0, fallback=defaults),
                t.get("settle_s", float, 0.5, lo=0.0, hi=30.0, fallback=defaults), turns)
    t.done()
    return pose


def parse_recipe(doc: dict, path: str = "<recipe>", sha256: str = "") -> Recipe:
    top = TomlTable(path, "", doc, RecipeError)
    r = top.table("recipe")
    name, version = _printable(r, "name"), _printable(r, "version")
    desc = r.get("description", str, "")
    phases = _phases(r)
    r.done()
    lg = top.table("logging")
    rate = lg.get("sample_rate_hz", int, choices=RATES_HZ)
    lg.done()

    cal = top.table("calibration")
    method = cal.get("method", str, choices=METHODS)
    p = cal.get("p", int, 2, lo=0, hi=7)
    q = cal.get("q", int, 1, lo=0, hi=4)
    rho = cal.get("max_spectral_radius", float, DEFAULT_MAX_SPECTRAL_RADIUS, lo=0.1, hi=0.999)
    poses = tuple(_pose(t, cal, False) for t in _pose_tables(cal))
    for k in ("turn_rate_dps", "accel_dps2", "static_points", "dwell_s", "settle_s", "headings_deg"):
        cal.used.add(k)
    cal.done()
    if method != "ellipsoid" and len({(po.pitch_deg, po.roll_deg) for po in poses}) < 2:
        raise RecipeError(f"{path}: calibration.poses: {method} needs at least two tilts (level only cannot "
                          "separate the vertical soft-iron terms)")

    verifies = PhaseName.VERIFICATION in phases
    vposes: tuple[Pose, ...] = ()
    ver = top.table("verification", required=verifies)
    if ver is not None:
        vposes = tuple(_pose(t, ver, True) for t in _pose_tables(ver))
        for k in ("turn_rate_dps", "accel_dps2", "static_points", "dwell_s", "settle_s", "headings_deg",
                  "turns_dps"):
            ver.used.add(k)
        ver.done()
        if verifies and not any(po.turns_dps for po in vposes):
            raise RecipeError(f"{path}: verification.poses: at least one pose needs a full turn (turns_dps)")

    limits = []
    for t in top.tables("limits"):
        n = t.get("name", str, choices=tuple(MEASUREMENTS))
        units = t.get("units", str, MEASUREMENTS[n])
        if units != MEASUREMENTS[n]:
            raise t.err("units", f"{n} is measured in {MEASUREMENTS[n] or 'no unit'!r}, not {units!r}")
        lo, hi = t.get("low", float, None), t.get("high", float, None)
        if lo is None and hi is None:
            raise t.err("high", "a limit needs low, high or both")
        if lo is not None and hi is not None and lo > hi:
            raise t.err("low", f"{lo:g} is above high {hi:g}")
        if n in VERIFICATION_MEASUREMENTS and not verifies:
            raise t.err("name", f"{n} is measured in the verification phase, which recipe.phases leaves out")
        if n == "spectral_radius" and hi is not None and hi >= rho:
            raise t.err("high", f"{hi:g} is not below calibration.max_spectral_radius {rho:g} (the fit's "
                        "constraint), so this gate could never fail")
        limits.append(Limit(n, units, lo, hi, t.get("doc", str, "")))
        t.done()
    names = [lim.name for lim in limits]
    if len(set(names)) != len(names):
        raise RecipeError(f"{path}: limits: {next(n for n in names if names.count(n) > 1)} is limited twice")
    for need in REQUIRED_LIMITS[verifies]:
        if need not in names:
            raise RecipeError(f"{path}: limits: missing the {need} limit")
    prompts = _prompts(top, path)
    top.done()
    return Recipe(name, version, desc, rate, method, p, q, rho, poses, vposes, tuple(limits), path, sha256, phases,
                  prompts)


def _prompts(top: TomlTable, path: str) -> tuple[Prompt, ...]:
    """[[prompts]]: text (one line, printable), an optional picture beside the recipe file."""
    tables = top.tables("prompts", required=False)
    if len(tables) > MAX_PROMPTS:
        raise top.err("prompts", f"{len(tables)} prompts; at most {MAX_PROMPTS}")
    out = []
    for t in tables:
        text = _prompt_text(t, "text", t.get("text", str))
        pic = t.get("picture", str, "")
        out.append(Prompt(text, *(_picture(t, path, pic) if pic else ("", "")), _prompt_texts(t)))
        t.done()
    return tuple(out)


def _prompt_text(t: TomlTable, key: str, text: str) -> str:
    text = text.strip() if isinstance(text, str) else ""
    if not text or len(text) > MAX_PROMPT_CHARS or not text.isprintable():
        raise t.err(key, f"one line of 1-{MAX_PROMPT_CHARS} printable characters")
    return text


def _prompt_texts(t: TomlTable) -> tuple[tuple[str, str], ...]:
    """texts = { de = "...", zh-CN = "..." }: the step in the shipped languages."""
    from compass_eol.common.catalogue import LANGUAGES
    texts = t.get("texts", dict, {})
    for lang in texts:
        if lang not in LANGUAGES:
            raise t.err(f"texts.{lang}", f"not a shipped language ({', '.join(LANGUAGES)})")
    return tuple((lang, _prompt_text(t, f"texts.{lang}", v)) for lang, v in sorted(texts.items()))


def _picture(t: TomlTable, recipe_path: str, pic: str) -> tuple[str, str]:
    """The picture's absolute path and hash: a file of a known kind beside (or under) the recipe."""
    base = Path(recipe_path).resolve().parent
    f = (base / pic).resolve()
    if Path(pic).is_absolute() or not f.is_relative_to(base):
        raise t.err("picture", f"{pic!r}: give a path relative to the recipe's folder, inside it")
    if f.suffix.lower() not in PICTURE_TYPES:
        raise t.err("picture", f"{pic!r}: a {', '.join(PICTURE_TYPES)} file")
    try:
        raw = read_bytes(f, MAX_PICTURE_BYTES, "picture", regular=True)     # /dev/zero or a FIFO: refused, not read
    except InputError as e:
        raise t.err("picture", f"{pic!r}: {e}") from None
    return str(f), hashlib.sha256(raw).hexdigest()


def _pose_tables(t: TomlTable) -> list[TomlTable]:
    tables = t.tables("poses")
    if len(tables) > MAX_POSES:
        raise t.err("poses", f"{len(tables)} poses; at most {MAX_POSES}")
    return tables


def _phases(r: TomlTable) -> tuple[PhaseName, ...]:
    """recipe.phases: a subsequence of PHASES in which every phase's needs come earlier."""
    ph = r.get("phases", list, list(PHASES))
    bad = next((x for x in ph if x not in PHASES), None) if all(isinstance(x, str) for x in ph) else ph
    if bad is not None:
        raise r.err("phases", f"unknown phase {bad!r} (known: {', '.join(PHASES)})")
    if list(ph) != sorted(ph, key=PHASES.index) or len(set(ph)) != len(ph):
        raise r.err("phases", f"phases run in this order, once each: {', '.join(PHASES)}")
    for x in ph:
        for need in PHASE_NEEDS[x]:
            if need not in ph:
                raise r.err("phases", f"{x} needs {need}")
    if PhaseName.SELF_CHECK not in ph:
        raise r.err("phases", "self-check is always run (identity, e-stop and alarms before any motion)")
    return tuple(PhaseName(x) for x in ph)
