"""The installed software's version, for records and --version (a light import)."""


def software_version() -> str:
    try:
        from importlib.metadata import version
        return version("compass-eol")
    except Exception:                   # not installed (running from a checkout)
        return "unknown"
