"""Process and move parameters: frozen, documented, validated, saved and loaded as TOML.

Units throughout hubopt: mm, s, N, MPa, micrometres (um) of removal depth, r/min for the spindle, rad for
angles.  Every field carries its unit and its valid range in the field's metadata; creation checks every value
and raises :class:`ValueError` (an :class:`~hubopt.errors.InputError`) that names the field, the value and the
valid range.

In a TOML file a value is either a plain number in the field's unit or a string ``"<number> <unit>"``; the
unit must be the field's own or one that converts to it (``"0.5 m"`` for a field in mm).  An unknown key or a
wrong unit is refused.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from .errors import InputError

T = TypeVar("T")

# Conversions to each of hubopt's units: {our unit: {other unit: factor to ours}}.
_CONVERSIONS: dict[str, dict[str, float]] = {
    "mm": {"mm": 1.0, "m": 1000.0, "cm": 10.0, "um": 1e-3},
    "um": {"um": 1.0, "mm": 1000.0, "m": 1e6},
    "MPa": {"MPa": 1.0, "kPa": 1e-3, "Pa": 1e-6, "N/mm^2": 1.0, "GPa": 1e3},
    "N": {"N": 1.0, "kN": 1000.0},
    "rad": {"rad": 1.0, "deg": math.pi / 180.0},
    "r/min": {"r/min": 1.0, "rpm": 1.0, "r/s": 60.0},
    "mm/s": {"mm/s": 1.0, "m/s": 1000.0, "mm/min": 1.0 / 60.0, "m/min": 1000.0 / 60.0},
    "mm/s^2": {"mm/s^2": 1.0, "m/s^2": 1000.0},
    "s": {"s": 1.0, "ms": 1e-3, "min": 60.0},
    "1": {"1": 1.0, "": 1.0},
    "kg": {"kg": 1.0, "g": 1e-3},
    "1/s": {"1/s": 1.0, "1/min": 1.0 / 60.0, "1/h": 1.0 / 3600.0},
    "um/(MPa*mm)": {"um/(MPa*mm)": 1.0},
}


def spec(default: Any, unit: str, doc: str, lo: float | None = None, hi: float | None = None,
         lo_open: bool = True, hi_open: bool = True) -> Any:
    """A dataclass field with its unit, documentation and valid range (open or closed ends)."""
    return field(default=default, metadata=dict(unit=unit, doc=doc, lo=lo, hi=hi,
                                                lo_open=lo_open, hi_open=hi_open))


def choice(default: str, choices: tuple[str, ...], doc: str) -> Any:
    """A dataclass field that takes one of a few words."""
    return field(default=default, metadata=dict(unit="", doc=doc, choices=tuple(choices)))


def _range_text(md: dict) -> str:
    lo, hi = md["lo"], md["hi"]
    left = "-inf" if lo is None else f"{lo:g}"
    right = "inf" if hi is None else f"{hi:g}"
    lb = "(" if (lo is None or md["lo_open"]) else "["
    rb = ")" if (hi is None or md["hi_open"]) else "]"
    return f"{lb}{left}, {right}{rb}"


def _kind(f: dataclasses.Field) -> str:
    """What a :func:`spec` field holds, from its default: "int", "tuple" (of numbers) or "float"."""
    if isinstance(f.default, bool):
        return "bool"
    if isinstance(f.default, int):
        return "int"
    return "tuple" if isinstance(f.default, tuple) else "float"


def check_fields(obj: Any) -> None:
    """Check every field of a dataclass made with :func:`spec` against its kind (a whole number where the default
    is one, a tuple of as many numbers as the default's, else one number) and its range; raise InputError."""
    name = type(obj).__name__
    for f in dataclasses.fields(obj):
        md = f.metadata
        if "unit" not in md:
            continue
        value = getattr(obj, f.name)
        if "choices" in md:
            if not isinstance(value, str) or value not in md["choices"]:
                raise InputError(f"{name}.{f.name} = {value!r}: expected one of {list(md['choices'])}")
            continue
        kind = _kind(f)
        if kind == "tuple":
            if not isinstance(value, tuple) or len(value) != len(f.default):
                raise InputError(f"{name}.{f.name} = {value!r}: expected {len(f.default)} numbers in {md['unit']}")
            values = value
        elif isinstance(value, (tuple, list)):
            raise InputError(f"{name}.{f.name} = {value!r}: expected one number in {md['unit']}, not a list")
        else:
            values = (value,)
        for v in values:
            if kind == "int" and (isinstance(v, bool) or not isinstance(v, (int, np.integer))):
                raise InputError(f"{name}.{f.name} = {v!r}: expected a whole number in {_range_text(md)}")
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise InputError(f"{name}.{f.name} = {v!r}: expected a number in {md['unit']}")
            if math.isnan(v):
                raise InputError(f"{name}.{f.name} = nan [{md['unit']}]: valid range {_range_text(md)}")
            lo, hi = md["lo"], md["hi"]
            bad_lo = lo is not None and (v <= lo if md["lo_open"] else v < lo)
            bad_hi = hi is not None and (v >= hi if md["hi_open"] else v > hi)
            if bad_lo or bad_hi or math.isinf(v):
                raise InputError(f"{name}.{f.name} = {v!r} [{md['unit']}] is outside the valid range "
                                 f"{_range_text(md)}")


def _parse_value(cls_name: str, f: dataclasses.Field, raw: Any) -> Any:
    """A TOML value for field ``f``: a word of its choices, a whole number for an int field, a list of numbers
    for a tuple field, else a number or ``"<number> <unit>"`` converted to the field's unit."""
    unit = f.metadata["unit"]
    where = f"{cls_name}.{f.name} = {raw!r}"
    if "choices" in f.metadata:
        if not isinstance(raw, str) or raw not in f.metadata["choices"]:
            raise InputError(f"{where}: expected one of {list(f.metadata['choices'])}")
        return raw
    kind = _kind(f)
    if kind == "tuple":
        if not isinstance(raw, list) or len(raw) != len(f.default):
            raise InputError(f"{where}: expected a list of {len(f.default)} numbers in {unit}")
        return tuple(_parse_number(where, unit, r) for r in raw)
    if isinstance(raw, (list, dict)):
        raise InputError(f"{where}: expected one number in {unit}, not a {type(raw).__name__}")
    if kind == "int":
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise InputError(f"{where}: expected a whole number in {_range_text(f.metadata)}")
        return raw
    return _parse_number(where, unit, raw)


def _parse_number(where: str, unit: str, raw: Any) -> float:
    if isinstance(raw, str):
        parts = raw.strip().split(maxsplit=1)
        try:
            number = float(parts[0])
        except (ValueError, IndexError):
            raise InputError(f"{where}: expected a number or '<number> {unit}'") from None
        given = parts[1].strip() if len(parts) > 1 else unit
        factors = _CONVERSIONS.get(unit, {unit: 1.0})
        if given not in factors:
            raise InputError(f"{where}: unit {given!r} does not convert to {unit}; "
                             f"use one of {sorted(k for k in factors if k)}")
        return number * factors[given]
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise InputError(f"{where}: expected a number in {unit}")
    return float(raw)


def from_mapping(cls: type[T], data: dict[str, Any]) -> T:
    """Build a :func:`spec` dataclass from a mapping, refusing unknown keys and wrong units."""
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise InputError(f"{cls.__name__}: unknown key(s) {unknown}; valid keys are {sorted(known)}")
    kwargs = {k: _parse_value(cls.__name__, known[k], v) for k, v in data.items()}
    return cls(**kwargs)


def to_toml_text(obj: Any, table: str | None = None) -> str:
    """TOML text for a :func:`spec` dataclass, each value with its unit and documentation as a comment."""
    lines = [f"[{table}]"] if table else []
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        text = "[" + ", ".join(repr(float(x)) for x in v) + "]" if isinstance(v, tuple) else repr(v)
        if isinstance(v, str):
            text = '"' + v + '"'
        unit = f"one of {list(f.metadata['choices'])}" if "choices" in f.metadata else f.metadata["unit"]
        lines.append(f"{f.name} = {text}  # [{unit}] {f.metadata['doc']}")
    return "\n".join(lines) + "\n"


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """The tables of a TOML file; InputError naming ``what`` (e.g. "config file") and the path when it is missing,
    unreadable or not TOML."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{what} not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{what} {path} cannot be read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None


class _TomlMixin:
    """TOML round trip for the parameter dataclasses (one table per class)."""

    TABLE: str = ""

    def __post_init__(self) -> None:
        check_fields(self)

    @classmethod
    def from_dict(cls: type[T], data: dict[str, Any]) -> T:
        return from_mapping(cls, data)

    @classmethod
    def from_toml(cls: type[T], path: str | Path) -> T:
        """Load from a TOML file: the table named ``cls.TABLE`` if present, else the top level."""
        data = read_toml(path, "parameter file")
        return from_mapping(cls, data.get(cls.TABLE, data))

    def to_toml(self, path: str | Path) -> None:
        Path(path).write_text(to_toml_text(self, self.TABLE))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class ProcessParams(_TomlMixin):
    """Grinding process parameters; defaults are the paper's Table 1 (plus force and depth targets)."""

    TABLE = "process"

    stiffness_mpa: float = spec(0.84, "MPa", "pad stiffness E in p = E (delta/H)^beta", lo=0.0)
    beta: float = spec(0.89, "1", "pressure exponent beta of the pad", lo=0.0, hi=5.0, hi_open=False)
    pad_thickness_mm: float = spec(10.0, "mm", "pad thickness H", lo=0.0, hi=2000.0)
    disc_radius_mm: float = spec(37.5, "mm", "disc radius R_d", lo=0.0, hi=2000.0)
    tilt_rad: float = spec(0.2094, "rad", "tilt omega of the disc about y_c", lo=0.0, hi=math.pi / 2)
    spindle_rpm: float = spec(5000.0, "r/min", "spindle speed", lo=0.0)
    preston_k: float = spec(0.0408, "um/(MPa*mm)", "Preston coefficient K: depth = K p v t", lo=0.0)
    v_max_mm_s: float = spec(50.0, "mm/s", "largest feed V_max", lo=0.0, hi=1e6)
    v_min_mm_s: float = spec(0.2, "mm/s", "slowest feed while grinding: bounds the dwell everywhere, and a force too "
                             "small to remove the wanted depth at this feed is refused", lo=0.0)
    a_max_mm_s2: float = spec(10.0, "mm/s^2", "largest feed acceleration A_max", lo=0.0, hi=1e12)
    ds_mm: float = spec(1.0, "mm", "spacing of path points ds", lo=0.1, hi=10.0, lo_open=False, hi_open=False)
    force_n: float = spec(12.0, "N", "normal (axial) grinding force F", lo=0.0)
    target_depth_um: float = spec(80.0, "um", "wanted removal depth", lo=0.0)
    max_over_um: float = spec(20.0, "um", "largest allowed depth above the wanted depth", lo=0.0,
                              lo_open=False)
    wear_per_s: float = spec(0.0, "1/s", "paper wear: the Preston coefficient falls as K exp(-rate t), t the grinding "
                             "time since the last paper change (0: no wear)", lo=0.0, hi=1.0, lo_open=False)
    paper_change: str = choice("sub-region", ("sub-region", "interval", "never"),
                               "when the paper is changed: at the start of every sub-region (as in the paper), "
                               "at the first touch-down after every paper_change_s of grinding, or never")
    paper_change_s: float = spec(300.0, "s", "grinding time between paper changes (paper_change = 'interval')",
                                 lo=1.0, hi=1e6, lo_open=False)
    landing_rise_s: float = spec(0.0, "s", "rise time tau of the force at touch-down, F(t) = F (1 - exp(-t/tau)) "
                                 "(0: the set force at once); what the tool does meanwhile is touch_down's",
                                 lo=0.0, hi=10.0, lo_open=False)
    touch_down: str = choice("hold", ("hold", "moving"),
                             "how the tool meets the face with a force rise (landing_rise_s > 0): 'hold' stays "
                             "where it touches down until the force reaches 95 % (3 tau), then moves on (a press "
                             "start, which grinds a spot); 'moving' meets the face already moving at the run's "
                             "first feed, the force rising along the way (no spot; the run's first few tau of feed "
                             "ground less)")

    def __post_init__(self) -> None:
        check_fields(self)
        if self.v_min_mm_s >= self.v_max_mm_s:
            raise InputError(f"ProcessParams.v_min_mm_s = {self.v_min_mm_s:g} mm/s: expected below v_max_mm_s = "
                             f"{self.v_max_mm_s:g} mm/s")

    @property
    def spindle_rad_s(self) -> float:
        """Spindle angular speed [rad/s]."""
        return self.spindle_rpm * 2.0 * math.pi / 60.0

    @property
    def dt_min_s(self) -> float:
        """Shortest dwell per path point, ds / V_max [s]."""
        return self.ds_mm / self.v_max_mm_s


@dataclass(frozen=True)
class MoveParams(_TomlMixin):
    """Lifted (interval) moves between sub-regions; defaults are the paper's experiment 4.1."""

    TABLE = "moves"

    contact_feed_mm_s: float = spec(10.0, "mm/s", "feed while grinding, when no dwell plan is given", lo=0.0)
    travel_mm_s: float = spec(20.0, "mm/s", "speed of lifted travel moves", lo=0.1, hi=5000.0, lo_open=False,
                              hi_open=False)
    landing_mm_s: float = spec(10.0, "mm/s", "speed of the vertical lift and landing moves", lo=0.1, hi=5000.0,
                               lo_open=False, hi_open=False)
    lift_mm: float = spec(10.0, "mm", "lift height above the surface for a travel move", lo=0.0, hi=1000.0,
                          lo_open=False, hi_open=False)
    approach_mm: float = spec(3.0, "mm", "a landing flies at the landing speed down to this far above where the "
                              "pad first touches the face (its compression under the force at the run's first "
                              "waypoint), and from there at the run's first feed; a lift flies at the feed until "
                              "the pad is this far clear, then at the landing speed (an allowance for the part's "
                              "position and shape)", lo=0.0, hi=1000.0, lo_open=False, hi_open=False)
    start_mm: tuple = spec((0.0, 0.0, 100.0), "mm", "tool start position (x, y, z)")
    hop_mm: float = spec(2.0, "mm", "height of the hop between neighbouring passes (ramps off and on at the "
                         "passes' feeds, across at the travel speed); 0: stay in contact on the surface",
                         lo=0.0, lo_open=False)
    max_turn_deg_s: float = spec(90.0, "deg/s", "fastest turn of the tool while grinding: on a tight curve (an "
                                 "arc near the axis) the feed is held to this turn rate, which the wrists of the "
                                 "cell's arms meet away from their singularity ([cell] checks the joints)", lo=1.0,
                                 hi=3600.0, lo_open=False, hi_open=False)

