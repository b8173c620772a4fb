"""Validation of JSON documents (guidance configs, scene files) with errors that name the field."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

Vec3 = tuple[float, float, float]


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


class ConfigError(ValueError):
    """A document that does not validate; the message names the file, the field and the form."""


class JsonReader:
    """Reads one JSON object, naming the source file and the field path in every error."""

    def __init__(self, data: Any, where: str, source: str) -> None:
        self.source = source
        self.where = where
        if not isinstance(data, dict):
            self.fail(where, "must be a JSON object", data)
        self.data: dict[str, Any] = data

    def fail(self, where: str, expected: str, got: Any) -> None:
        raise ConfigError(f"{self.source}: {where}: {expected}, got {got!r}")

    def _at(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = ...) -> Any:
        if key not in self.data:
            if default is ...:
                self.fail(self._at(key), "is required", None)
            return default
        return self.data[key]

    def number(
        self, key: str, default: Any = ..., positive: bool = False, minimum: float | None = None
    ) -> float:
        value = self.raw(key, default)
        ok = (
            isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        )
        if ok and positive and not value > 0:
            ok = False
        if ok and minimum is not None and value < minimum:
            ok = False
        if not ok:
            want = "a finite number" + (" > 0" if positive else "")
            want += f" >= {minimum}" if minimum is not None else ""
            self.fail(self._at(key), f"must be {want}", value)
        return float(value)

    def integer(self, key: str, default: Any = ..., minimum: int = 0) -> int:
        value = self.raw(key, default)
        if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
            self.fail(self._at(key), f"must be an integer >= {minimum}", value)
        return int(value)

    def boolean(self, key: str, default: Any = ...) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            self.fail(self._at(key), "must be true or false", value)
        return bool(value)

    def choice(self, key: str, options: tuple[str, ...], default: Any = ...) -> Any:
        value = self.raw(key, default)
        if value not in options:
            self.fail(self._at(key), f"must be one of {{{', '.join(options)}}}", value)
        return value

    def text(self, key: str, default: Any = ...) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str) or not value:
            self.fail(self._at(key), "must be a non-empty string", value)
        return value

    def vector(
        self,
        key: str,
        length: int,
        default: Any = ...,
        where: str | None = None,
        value: Any = ...,
        form: str | None = None,
    ) -> tuple[float, ...]:
        """A list of `length` finite numbers (from `key`, or the given `value` named `where`)."""
        if value is ...:
            value = self.raw(key, default)
        ok = (
            isinstance(value, (list, tuple))
            and len(value) == length
            and all(_is_number(v) for v in value)
        )
        if not ok:
            form = form or f"a list of {length} finite numbers"
            self.fail(where or self._at(key), f"must be {form}", value)
        return tuple(float(v) for v in value)

    def vec3(
        self, key: str, default: Any = ..., where: str | None = None, value: Any = ...
    ) -> Vec3:
        """[x, y, z] in metres."""
        form = "[x, y, z], three finite numbers (metres)"
        x, y, z = self.vector(key, 3, default, where, value, form)
        return (x, y, z)

    def objects(self, key: str) -> list[JsonReader]:
        value = self.raw(key, [])
        if not isinstance(value, list):
            self.fail(self._at(key), "must be a list", value)
        return [
            JsonReader(item, f"{self._at(key)}[{i}]", self.source) for i, item in enumerate(value)
        ]

    def unknown(self, allowed: set[str]) -> None:
        extra = sorted(set(self.data) - allowed)
        if extra:
            self.fail(
                self._at(extra[0]),
                f"is not a known field (known: {', '.join(sorted(allowed))})",
                self.data[extra[0]],
            )


def read_json_file(path: str | os.PathLike[str]) -> Any:
    """Parses a JSON file; unreadable files and syntax errors become a ConfigError naming it."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as error:
        raise ConfigError(f"{source}: cannot read ({error.strerror})") from error
    except UnicodeDecodeError as error:
        raise ConfigError(f"{source}: not UTF-8 text (byte {error.start})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        where = f"line {error.lineno}, column {error.colno}"
        raise ConfigError(f"{source}: not valid JSON ({where}: {error.msg})") from error
