"""The languages the operator texts ship in (the panel's message catalogues, panel/static/i18n/), by their
BCP 47 tags: a station config or a recipe naming another is refused when it is read."""

LANGUAGES = ("en", "de", "zh-CN")
