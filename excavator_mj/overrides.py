"""``--set key=value`` parsing: values are TOML literals (``1.5e7``, ``[7.5, -1.0]``, ``"p+ff"``);
a bare word that is not TOML is taken as a string (``controller.kind=p+ff``)."""

from __future__ import annotations

import tomllib

from .errors import UserError


def parse_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if text and all(c.isalnum() or c in "+-_./" for c in text) and not text[0].isdigit():
            return text
        raise UserError(f"--set: '{text}' is not a TOML value (numbers like 1.5e7, lists like [7.5, -1.0])") from None


def parse_sets(items: list[str] | None) -> dict:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UserError(f"--set: expected key=value, got '{item}'")
        out[key] = parse_value(value.strip())
    return out
