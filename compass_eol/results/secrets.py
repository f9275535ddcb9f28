"""Line-store URLs without their secrets: what may be printed, logged or stored.

A PostgreSQL URL may carry its password in the userinfo
(``postgresql://u:pw@h/db``), as a query parameter (``?password=pw``), or
not at all (``PGPASSWORD``, ``.pgpass``, a service file: libpq reads those
itself and this software never does). Only ``postgresql://user@host:port/db``
is ever shown, and any message that might echo the password is scrubbed.
"""

from __future__ import annotations

import os
import re
from urllib.parse import parse_qs, unquote, urlsplit


def _password(url: str) -> str | None:
    try:
        u = urlsplit(url)
    except ValueError:
        return None
    pw = u.password
    if pw is None:
        q = parse_qs(u.query)
        pw = (q.get("password") or [None])[0]
    return unquote(pw) if pw else None


def display_url(url: str) -> str:
    """``postgresql://user@host:port/db``: the parts an engineer needs, never a password."""
    try:
        u = urlsplit(url)
        host, port, user = u.hostname or "", u.port, u.username
    except ValueError:
        return "postgresql://<malformed URL>"
    q = parse_qs(u.query)
    host = host or (q.get("host") or ["localhost"])[0]
    port = port or (q.get("port") or ["5432"])[0]
    user = user or (q.get("user") or [""])[0]
    db = u.path.lstrip("/") or (q.get("dbname") or [""])[0]
    return f"postgresql://{user + '@' if user else ''}{host}:{port}/{db}"


def scrub(text: str, url: str | None = None) -> str:
    """``text`` with every password it might contain replaced by ``***``: the URL's, the
    environment's ``PGPASSWORD``, and any ``password=...`` or ``user:pw@`` it shows."""
    secrets = [s for s in (_password(url) if url else None, os.environ.get("PGPASSWORD")) if s]
    for s in secrets:
        text = text.replace(s, "***")
        text = text.replace(_quote_all(s), "***")
    text = re.sub(r"(password\s*=\s*)('[^']*'|[^\s&]+)", r"\1***", text, flags=re.I)
    return re.sub(r"(//[^:/@\s]+):[^@\s]*@", r"\1:***@", text)


def _quote_all(s: str) -> str:
    from urllib.parse import quote
    return quote(s, safe="")
