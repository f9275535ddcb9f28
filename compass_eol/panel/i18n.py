"""The operator texts: one message catalogue per shipped language (static/i18n/<tag>.json), the same keys
in each (a test checks it). The page renders every text of its own from the catalogue of its language
(the station's panel.language, or the one chosen on the page); a recipe's steps carry their own
translations (recipes/recipe.py, ``texts``). Lines the station writes itself (a gate's refusal, a
device's detail) stay in English, as they are in the records and the log."""

from __future__ import annotations

import functools
import json
from pathlib import Path

from compass_eol.common.catalogue import LANGUAGES

FOLDER = Path(__file__).with_name("static") / "i18n"


@functools.cache
def catalogue(language: str) -> dict[str, str]:
    if language not in LANGUAGES:
        raise KeyError(language)
    return json.loads((FOLDER / f"{language}.json").read_text(encoding="utf-8"))


def english(key: str, **params: str) -> str:
    """A message in English with its parameters (message keys as parameters are rendered too)."""
    cat = catalogue("en")
    return cat[key].format(**{k: cat.get(v, v) for k, v in params.items()})
