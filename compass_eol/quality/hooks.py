"""The line's hooks: before a unit starts (may the unit run here?) and after its verdict (tell the MES).

A hook is a command or an HTTP URL, with a timeout ([hooks] in the station
config). It gets the run as JSON: on the command's standard input (and
COMPASS_EOL_SERIAL, COMPASS_EOL_STATION, COMPASS_EOL_RECIPE in its
environment), or as the body of a POST.

before_start: exit 0 (HTTP 2xx) lets the unit run; exit 1 (HTTP 403 or 409)
refuses it, the first line of its output (the response body) being the
reason; anything else (another exit status or HTTP status, a timeout, a
command that does not exist, a server that does not answer) is an ERROR
before motion: a hook that is down is never a silent skip.

after_verdict: called after the record is written; a hook that fails is a
warning of the run (the verdict stands, and it is in the record).
"""

from __future__ import annotations

import json
import os
import subprocess
import urllib.error
import urllib.request

from compass_eol.common.errors import BadInputError, DeviceError

from .config import Hook


class HookRefused(BadInputError, ValueError):
    """The line refused the unit (exit 2)."""


class HookDown(DeviceError, OSError):
    """The hook could not say yes or no: an ERROR before motion (exit 3)."""


def call(hook: Hook, doc: dict, what: str) -> str:
    """Run the hook; returns its first output line; raises HookRefused or HookDown."""
    body = json.dumps(doc, default=str).encode()
    if hook.url:
        return _http(hook, body, what)
    return _command(hook, body, doc, what)


def _command(hook: Hook, body: bytes, doc: dict, what: str) -> str:
    env = {**os.environ, "COMPASS_EOL_SERIAL": str(doc.get("serial") or ""),
           "COMPASS_EOL_STATION": str(doc.get("station_id") or ""),
           "COMPASS_EOL_RECIPE": str(doc.get("recipe", {}).get("name", ""))}
    try:
        p = subprocess.run(list(hook.command), input=body, capture_output=True, timeout=hook.timeout_s, env=env)
    except subprocess.TimeoutExpired:
        raise HookDown(f"hook {what} ({hook}) did not answer within {hook.timeout_s:g} s") from None
    except OSError as e:
        raise HookDown(f"hook {what} ({hook}) could not run: {e.strerror or e}") from None
    line = _first(p.stdout) or _first(p.stderr)
    if p.returncode == 0:
        return line
    if p.returncode == 1:
        raise HookRefused(f"refused by the line ({what} hook): {line or 'no reason given'}")
    raise HookDown(f"hook {what} ({hook}) failed with exit status {p.returncode}: {line}")


def _http(hook: Hook, body: bytes, what: str) -> str:
    req = urllib.request.Request(hook.url, data=body, method="POST", headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=hook.timeout_s) as r:
            return _first(r.read(4096))
    except urllib.error.HTTPError as e:
        text = _first(e.read(4096))
        if e.code in (403, 409):
            raise HookRefused(f"refused by the line ({what} hook): {text or e.reason}") from None
        raise HookDown(f"hook {what} ({hook}) answered HTTP {e.code}: {text or e.reason}") from None
    except (urllib.error.URLError, OSError) as e:
        reason = getattr(e, "reason", e)
        raise HookDown(f"hook {what} ({hook}) did not answer within {hook.timeout_s:g} s: {reason}") from None


def _first(raw: bytes) -> str:
    text = raw.decode("utf-8", "replace").strip()
    return text.splitlines()[0][:200] if text else ""
