"""A recipe's TOML written from its parsed document (what tomllib read), for the recipes a tool makes
(``recipe design``): the standard library reads TOML but does not write it, and a recipe needs only
tables, arrays of tables, strings, numbers, booleans, lists of numbers and inline tables of strings.
What it writes reads back (tomllib) as the document it was given."""

from __future__ import annotations

import json
import math


def recipe_toml(doc: dict, header: str = "") -> str:
    """The TOML text of ``doc``, its tables in the document's own order; ``header``'s lines as comments on top."""
    out = [f"# {line}".rstrip() for line in header.splitlines()] + ([""] if header else [])
    for key, value in doc.items():
        if _is_tables(value):
            for item in value:
                out += [f"[[{key}]]", *_table_body(item, key), ""]
        else:
            out += [f"[{key}]", *_table_body(value, key), ""]
    return "\n".join(out).rstrip("\n") + "\n"


def _table_body(table: dict, path: str) -> list[str]:
    lines = [f"{k} = {_value(v)}" for k, v in table.items() if not _is_tables(v)]
    for k, v in table.items():
        if _is_tables(v):
            for item in v:
                lines += ["", f"[[{path}.{k}]]", *_table_body(item, f"{path}.{k}")]
    return lines


def _is_tables(value) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(x, dict) for x in value)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"{v!r} has no place in a recipe")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)        # a JSON string is a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"a recipe holds no {type(v).__name__}")


def _key(k: str) -> str:
    bare = k and all(c.isascii() and (c.isalnum() or c in "-_") for c in k)
    return k if bare else json.dumps(k, ensure_ascii=False)
