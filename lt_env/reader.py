"""One strict reader for every declaration: ``gym.make`` keyword arguments, scenario files and their sections.

Values are checked against the typed dataclasses they fill (or read one by one with :class:`Reader`'s
primitives); an unknown key, a wrong type or a bad range raises a :class:`DeclarationError` whose message is
``<kind> <source>: key '<key path>': <what was expected> (got <value>)``, the value cut to about 80 characters.
Each source has its subclass (``ConfigError``, ``ScenarioError``, ``ScheduleError``, ...) for ``except`` clauses.
Declaration files are read by :func:`load_yaml` alone: bounded in size and depth, strict (:mod:`lt_env.safe_yaml`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import reprlib
import stat
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from lt_env.safe_yaml import MAX_DEPTH, YamlProblem, join_key, parse_yaml

__all__ = [
    "YAML_MAX_BYTES", "YAML_MAX_BYTES_VAR", "DeclarationError", "Reader", "find_yaml_source", "load_yaml",
    "load_yaml_source", "short_repr",
]

_REPR_LIMIT = 80  # characters of a value shown in an error message
_KEY_LIMIT = 160  # characters of a key path shown in an error message
YAML_MAX_BYTES = 1_000_000  # default size limit of a declaration file
YAML_MAX_BYTES_VAR = "LT_ENV_YAML_MAX_BYTES"  # environment variable that overrides it


class _ShortRepr(reprlib.Repr):
    """reprlib's bounded repr (it never builds the whole repr of a huge value), also for ints too long to print."""

    def repr_int(self, x: int, level: int) -> str:
        if x.bit_length() > 4 * self.maxlong:  # repr() refuses ints of over 4300 digits
            return f"<int of {x.bit_length()} bits>"
        return super().repr_int(x, level)


_REPR = _ShortRepr()
_REPR.maxlevel, _REPR.maxstring, _REPR.maxlong, _REPR.maxother = 4, _REPR_LIMIT, _REPR_LIMIT, _REPR_LIMIT
_REPR.maxlist = _REPR.maxtuple = _REPR.maxset = _REPR.maxfrozenset = _REPR.maxdeque = _REPR.maxarray = 24
_REPR.maxdict = 12


def short_repr(value: Any, limit: int = _REPR_LIMIT) -> str:
    """``repr(value)`` cut to about ``limit`` characters, so a huge value cannot flood a message (nor take long)."""
    r = _REPR.repr(value)
    return r if len(r) <= limit else f"{r[: limit - 5]} ...{r[-1] if r[-1] in ')]}>' else ''}"


def _short_key(key: str) -> str:
    return key if len(key) <= _KEY_LIMIT else f"{key[: _KEY_LIMIT // 2 - 3]} ... {key[-(_KEY_LIMIT // 2 - 2):]}"


class DeclarationError(ValueError):
    """An invalid declaration: names the source (file), the key path and the value, and says what was expected."""

    kind = "declaration"

    def __init__(self, file: str | os.PathLike, key: str, value: Any, problem: str) -> None:
        self.file, self.key, self.value, self.problem = str(file), key, value, problem
        super().__init__(f"{self.kind} {self.file}: key '{_short_key(key) or '<root>'}': {problem} "
                         f"(got {short_repr(value)})")


_join = join_key


class Reader:
    """Strict checks of declared values that raise ``error(file, key path, value, problem)``.

    The primitives (:meth:`number`, :meth:`mapping`, ...) read one value; :meth:`convert`, :meth:`build` and
    :meth:`merge` check whole mappings against a dataclass's type hints.
    """

    def __init__(self, error: type[DeclarationError], file: str | os.PathLike, at: str = ""):
        self.error, self.file, self.at = error, str(file), at  # ``at``: key path of the section read, if nested
        self.vocabulary: Mapping[str, Iterable] | None = None  # extra known selector values (e.g. all racks)

    def fail(self, path: str, value: Any, problem: str) -> typing.NoReturn:
        raise self.error(self.file, _join(self.at, path) if path else self.at, value, problem)

    # ------------------------------------------------------------------ single values
    def mapping(self, value: Any, path: str) -> Mapping:
        if not isinstance(value, Mapping):
            self.fail(path, value, "expected a mapping")
        return value

    def keys(self, d: Mapping, path: str, known: Iterable[str]) -> None:
        known = tuple(known)
        for k in d:
            if k not in known:
                self.fail(_join(path, k), d[k], f"unknown key (known: {sorted(known)})")

    def list_of(self, value: Any, path: str) -> list:
        if not isinstance(value, list):
            self.fail(path, value, "expected a list")
        return value

    def number(self, value: Any, path: str, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(path, value, "expected a finite number")
        v = float(value)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            self.fail(path, value, f"must be {'>' if lo_open else '>='} {lo}")
        if hi is not None and v > hi:
            self.fail(path, value, f"must be <= {hi}")
        return v

    def integer(self, value: Any, path: str, lo: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(path, value, "expected an integer")
        if lo is not None and value < lo:
            self.fail(path, value, f"must be >= {lo}")
        return value

    def boolean(self, value: Any, path: str) -> bool:
        if not isinstance(value, bool):
            self.fail(path, value, "expected true or false")
        return value

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str):
            self.fail(path, value, "expected a string")
        return value

    def choice(self, value: Any, path: str, options: Sequence[str]) -> str:
        if not isinstance(value, str) or value not in options:
            self.fail(path, value, f"expected one of {list(options)}")
        return value

    def floats(self, value: Any, path: str, n: int) -> list[float]:
        if not isinstance(value, list) or len(value) != n:
            self.fail(path, value, f"expected a list of {n} numbers")
        return [self.number(v, f"{path}[{i}]") for i, v in enumerate(value)]

    def scalar_or_list(self, value: Any, path: str, tp: type) -> list:
        vals = value if isinstance(value, list) else [value]
        if not vals:
            self.fail(path, value, "expected a value or a non-empty list")
        for i, v in enumerate(vals):
            if isinstance(v, bool) or not isinstance(v, tp):
                self.fail(path if vals is not value else f"{path}[{i}]", v, f"expected {tp.__name__} values")
        return vals

    # ------------------------------------------------------------------ typed dataclasses
    def convert(self, value: Any, tp: Any, path: str) -> Any:
        """``value`` checked against (and converted to) type hint ``tp``; a dataclass from a mapping."""
        origin = typing.get_origin(tp)
        if tp is Any:
            return value
        if tp is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                self.fail(path, value, "expected a number")
            if not math.isfinite(float(value)):
                self.fail(path, value, "expected a finite number")
            return float(value)
        if tp is int:
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(path, value, "expected an integer")
            return value
        if tp is bool:
            return self.boolean(value, path)
        if tp is str:
            return self.string(value, path)
        if origin is tuple:
            args = typing.get_args(tp)
            if not isinstance(value, (list, tuple)):
                self.fail(path, value, "expected a list")
            if len(args) == 2 and args[1] is Ellipsis:
                return tuple(self.convert(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
            if len(value) != len(args):
                self.fail(path, value, f"expected a list of {len(args)} values")
            return tuple(self.convert(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
        if origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if value is None and len(args) < len(typing.get_args(tp)):
                return None
            if len(args) == 1:
                return self.convert(value, args[0], path)
            for a in args:
                try:
                    return self.convert(value, a, path)
                except self.error:
                    continue
            self.fail(path, value, f"expected one of {[getattr(a, '__name__', str(a)) for a in args]}")
        if dataclasses.is_dataclass(tp):
            if isinstance(value, tp):
                return value
            return self.build(tp, value, path)
        raise TypeError(f"unsupported field type {tp!r} at {path}")  # a programming error, not bad input

    def fields(self, cls: type, data: Any, path: str = "", skip: Iterable[str] = (),
               renames: Mapping[str, str] | None = None) -> dict[str, Any]:
        """Checked constructor arguments of dataclass ``cls`` from mapping ``data`` found at ``path``.

        Strict: an unknown key or a missing required one fails. ``skip`` names fields not read here;
        ``renames`` maps a declared key to the field it fills where the two differ.
        """
        if not isinstance(data, Mapping):
            self.fail(path or "<root>", data, "expected a mapping")
        skip = set(skip)
        hints = typing.get_type_hints(cls)
        key_of = {field_name: key for key, field_name in (renames or {}).items()}
        by_key = {key_of.get(f.name, f.name): f for f in dataclasses.fields(cls) if f.name not in skip}
        out: dict[str, Any] = {}
        for key, value in data.items():
            if key not in by_key:
                self.fail(_join(path, key), value, f"unknown key (known: {sorted(by_key)})")
            f = by_key[key]
            out[f.name] = self.convert(value, hints[f.name], _join(path, key))
        for key, f in by_key.items():
            if f.name not in out and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                self.fail(_join(path, key), None, "required key missing")
        return out

    def build(self, cls: type, data: Any, path: str = "") -> Any:
        """Dataclass ``cls`` from mapping ``data``, strictly (:meth:`fields`)."""
        return cls(**self.fields(cls, data, path))

    def merge(self, base: Any, overrides: Any, path: str = "") -> Any:
        """``base`` (a dataclass instance) with ``overrides`` applied strictly and recursively."""
        if not isinstance(overrides, Mapping):
            self.fail(path or "<root>", overrides, "expected a mapping")
        hints = typing.get_type_hints(type(base))
        names = {f.name for f in dataclasses.fields(base)}
        changes = {}
        for key, value in overrides.items():
            kp = _join(path, key)
            if key not in names:
                self.fail(kp, value, f"unknown key (known: {sorted(names)})")
            current = getattr(base, key)
            if dataclasses.is_dataclass(current) and isinstance(value, Mapping):
                changes[key] = self.merge(current, value, kp)
            else:
                changes[key] = self.convert(value, hints[key], kp)
        return dataclasses.replace(base, **changes)


def _max_bytes(path: str, error: type[DeclarationError], max_bytes: int | None) -> int:
    if max_bytes is None:
        raw = os.environ.get(YAML_MAX_BYTES_VAR, "").strip()
        if not raw:
            return YAML_MAX_BYTES
        if not raw.isdigit() or int(raw) < 1:
            raise error(path, "<file>", raw, f"{YAML_MAX_BYTES_VAR}: expected a size in bytes >= 1")
        return int(raw)
    if isinstance(max_bytes, bool) or not isinstance(max_bytes, int) or max_bytes < 1:
        raise error(path, "<file>", max_bytes, "max_bytes: expected a size in bytes >= 1")
    return max_bytes


def load_yaml(path: str | os.PathLike, error: type[DeclarationError], *, max_bytes: int | None = None,
              max_depth: int = MAX_DEPTH) -> Any:
    """The data of the YAML file ``path``, read strictly and within bounds; any failure an ``error`` naming the file.

    Refused: a file over ``max_bytes`` (default ``$LT_ENV_YAML_MAX_BYTES`` or 1 MB) before it is parsed, text
    that is not UTF-8, nesting deeper than ``max_depth`` levels, duplicate keys, and whatever
    :func:`lt_env.safe_yaml.parse_yaml` refuses (the message names the key path and the line).
    """
    name = str(path)
    limit = _max_bytes(name, error, max_bytes)
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise error(name, "<file>", name, "not a regular file")
        if st.st_size > limit:
            raise error(name, "<file>", f"{st.st_size} bytes", f"larger than the limit of {limit} bytes "
                        f"(raise it with {YAML_MAX_BYTES_VAR} or max_bytes)")
        with open(path, "rb") as fh:
            raw = fh.read(limit + 1)  # the file may have grown since
    except FileNotFoundError:
        raise error(name, "<file>", name, "file not found") from None
    except OSError as exc:
        raise error(name, "<file>", name, f"cannot read the file ({exc.strerror or exc})") from None
    if len(raw) > limit:
        raise error(name, "<file>", f"over {limit} bytes", f"larger than the limit of {limit} bytes "
                    f"(raise it with {YAML_MAX_BYTES_VAR} or max_bytes)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(name, "<file>", f"byte 0x{raw[exc.start]:02x} at offset {exc.start}", "not UTF-8 text") from None
    try:
        return parse_yaml(text, max_depth=max_depth, max_nodes=limit)
    except YamlProblem as p:
        raise error(name, p.key, p.where, p.problem) from None


def find_yaml_source(spec: str | os.PathLike, search: Sequence[Path]) -> Path | None:
    """The file :func:`load_yaml_source` reads for ``spec``: the path itself if absolute, else the first of
    ``search``/``spec`` (with or without ``.yaml``) that exists, then ``spec`` from the working folder."""
    p = Path(spec)
    names = (p, p.with_suffix(p.suffix + ".yaml"))
    tries = [p] if p.is_absolute() else [d / n for d in search for n in names]
    tries.append(p)
    return next((t for t in tries if t.is_file()), None)


def load_yaml_source(spec: str | os.PathLike, search: Sequence[Path], error: type[DeclarationError], *,
                     referrer: Reader | None = None, max_bytes: int | None = None) -> tuple[Any, str]:
    """Read a YAML file given as a path or as a name looked up (with or without ``.yaml``) in ``search``.

    A file that is not found is an error of ``referrer`` (the declaration that names it, at its key) when given.
    """
    found = find_yaml_source(spec, search)
    if found is not None:
        return load_yaml(found, error, max_bytes=max_bytes), str(found)
    problem = f"file not found (looked in {[str(d) for d in search]})"
    if referrer is not None:
        referrer.fail("", str(spec), problem)
    raise error(str(spec), "", str(spec), problem)
