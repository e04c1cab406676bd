"""Loading a configuration: defaults <- TOML file (or text) <- --set assignments, keys and types
checked against SCHEMA (unknown keys are errors naming the closest valid key); TOML output."""
from __future__ import annotations

import codecs
import copy
import difflib
import math
import tomllib
from pathlib import Path

from ..errors import ConfigError
from .resolve import resolve
from .schema import HDF5_SIGNATURE, INT_RANGES, SCHEMA, defaults

def _closest(name, candidates):
    m = difflib.get_close_matches(name, list(candidates), n=1, cutoff=0.4)
    return m[0] if m else None


def _coerce(section, key, value):
    p = SCHEMA[section][key]
    where = f"{section}.{key}"
    if p.kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} = {value!r}: expected a number [{p.units}] ({p.doc})")
        if not _is_finite_number(value):  # TOML has nan and inf; an integer may be too large for a float
            raise ConfigError(f"{where} = {value!r}: must be finite")
        value = float(value)
    elif p.kind is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: expected an integer ({p.doc})")
        if where in INT_RANGES:
            lo, hi, text = INT_RANGES[where]
            if not lo <= value <= hi:
                raise ConfigError(f"{where} = {value}: must be an integer in {text}")
    elif p.kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: expected true or false ({p.doc})")
    elif p.kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string ({p.doc})")
    elif p.kind is list:
        if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise ConfigError(f"{where} = {value!r}: expected a list of numbers [{p.units}]")
        bad = [v for v in value if not _is_finite_number(v)]
        if bad:
            raise ConfigError(f"{where} = {value!r}: {bad[0]!r} is not a finite number; give finite numbers "
                              f"[{p.units}]")
        value = [float(v) for v in value]
    if p.choices is not None and value not in p.choices:
        raise ConfigError(f"{where} = {value!r}: must be one of {', '.join(map(repr, p.choices))}")
    return value


def _is_finite_number(v) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:  # an integer beyond the float range
        return False


def merge(base: dict, updates: dict, origin: str = "configuration") -> dict:
    """Return base updated with `updates` (section -> key -> value); unknown keys are errors."""
    out = copy.deepcopy(base)
    for section, keys in updates.items():
        if section not in SCHEMA:
            hint = _closest(section, SCHEMA)
            raise ConfigError(f"unknown section [{section}] in {origin}"
                              + (f"; did you mean [{hint}]?" if hint else "")
                              + f" Valid sections: {', '.join(SCHEMA)}")
        if not isinstance(keys, dict):
            raise ConfigError(f"[{section}] in {origin} must be a table of keys")
        for key, value in keys.items():
            if key not in SCHEMA[section]:
                # a key placed in the wrong section is the commonest slip: search everywhere
                flat = {f"{s}.{k}" for s in SCHEMA for k in SCHEMA[s]}
                hint = _closest(f"{section}.{key}", flat)
                raise ConfigError(f"unknown key '{section}.{key}' in {origin}"
                                  + (f"; did you mean '{hint}'?" if hint else ""))
            out[section][key] = _coerce(section, key, value)
    return out


def parse_set(assignments) -> dict:
    """Parse ['section.key=VALUE', ...] (VALUE in TOML syntax; bare words are strings)."""
    upd: dict = {}
    for item in assignments or []:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. --set lees_edwards.shear_rate=2.0")
        key, raw = item.split("=", 1)
        key = key.strip()
        if key.count(".") != 1:
            raise ConfigError(f"--set {item!r}: KEY must be section.key, e.g. run.t_end")
        section, name = key.split(".")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        upd.setdefault(section, {})[name] = value
    return upd


def load(path=None, assignments=None, text=None, validate=True) -> dict:
    """Defaults <- TOML file (or text) <- --set assignments; validated and resolved.

    validate=False: keys and types are checked, values are not (for discretisation_assignments, whose
    preset may be what makes the user's values consistent; load the result again with validation).
    """
    cfg = defaults()
    if path is not None:
        path = Path(path)
        cfg = merge(cfg, _parse_toml(_read_config(path), str(path)), str(path))
    if text is not None:
        cfg = merge(cfg, _parse_toml(text, "configuration text"), "configuration text")
    if assignments:
        upd = parse_set(assignments)
        cfg = merge(cfg, upd, "--set")
    return validated(cfg) if validate else cfg


def validated(cfg: dict) -> dict:
    """cfg checked by resolve(), with box.lengths filled in (the stored configuration names the box)."""
    cfg["box"]["lengths"] = list(resolve(cfg).lengths)
    return cfg


def _parse_toml(text, origin):
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{origin}: not valid TOML: {e}") from None


def _read_config(path: Path) -> str:
    """The text of a CONFIG file; ConfigError saying what the path is when it is not a TOML text file."""
    if path.is_dir():
        raise ConfigError(f"configuration file {path} is a directory, not a TOML file (did you mean --out {path}?)")
    if not path.exists():
        raise ConfigError(f"configuration file {path} not found")
    if not path.is_file():
        raise ConfigError(f"configuration file {path} is not a regular file: CONFIG must be a TOML text file")
    try:
        with path.open("rb") as f:
            head = f.read(1 << 16)  # judged before reading the rest: a checkpoint may be gigabytes
            what = _binary_kind(head)
            if what:
                raise ConfigError(f"{path} {what}")
            raw = head + f.read()
    except OSError as e:
        raise ConfigError(f"configuration file {path} cannot be read: {e.strerror or e}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path} {_not_text(raw, e.start)}") from None


def _not_text(data, where):
    return f"is not a UTF-8 text file (byte {where} is {data[where:where + 1]!r}); CONFIG must be a TOML text file"


def _binary_kind(head: bytes):
    """What the first bytes of a file say it is instead of UTF-8 text (the rest of a message), or None."""
    if any(head[k:k + 8] == HDF5_SIGNATURE for k in (0, *(512 << i for i in range(8)))):
        return ("looks like an HDF5 file (a checkpoint or time series?); CONFIG must be a TOML text file; "
                "to continue from a checkpoint use --restart FILE")
    nul = head.find(b"\0")
    if nul >= 0:  # TOML allows no control characters: NUL marks binary data (or UTF-16)
        return _not_text(head, nul)
    try:
        codecs.getincrementaldecoder("utf-8")().decode(head, final=False)  # a character split at the end is fine
    except UnicodeDecodeError as e:
        return _not_text(head, e.start)
    return None


def to_toml(cfg: dict, comments: bool = False) -> str:
    """Render cfg as TOML (with the schema's units and docs as comments when asked)."""
    lines = []
    for section, keys in SCHEMA.items():
        lines.append(f"[{section}]")
        for key, p in keys.items():
            val = cfg[section][key]
            lines.append(f"{key} = {_toml_value(val)}" + (f"    # [{p.units}] {p.doc}" if comments else ""))
        lines.append("")
    return "\n".join(lines)


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    return str(v)
