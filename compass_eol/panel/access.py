"""Who may use the panel: the bind, the token, the Host header, CSRF on every state change.

- Bound to loopback, the panel needs no token (the station PC's own screen),
  but answers only requests whose Host names the loopback (a web page
  elsewhere cannot reach it by rebinding a DNS name to 127.0.0.1).
- Bound to anything else, the Host header must name this machine (its host names, the bind address,
  the loopback, or a name the station config lists in panel.hostnames: 421 otherwise), and every
  request and the event stream need the token:
  ``Authorization: Bearer``, or the cookie set when the page is opened once
  with ``?token=`` (the page then reloads without it, so it stays out of the
  history and of any Referer). The cookie's name is the station's and the
  port's (a browser keeps one cookie per name and host, whatever the port:
  two panels on one host must not overwrite each other's).
- Every POST needs the page's CSRF value in ``X-CSRF-Token``, a JSON body,
  and an Origin (when the browser sends one) that is the panel's own.
The token is compared in constant time, never logged and never printed: a generated one is written to a
file only its owner can read, and the command prints where it is.
"""

from __future__ import annotations

import hmac
import ipaddress
import re
import secrets
import socket
from dataclasses import dataclass
from http.cookies import SimpleCookie
from urllib.parse import parse_qs

from compass_eol.common.errors import BadInputError
from compass_eol.common.fileio import InputError, read_line

COOKIE = "compass_eol_panel"
#: A POST whose CSRF value is not this process's: a page from before a restart, which fetches it again.
STALE_CSRF = "missing or wrong X-CSRF-Token (fetch /api/session: the panel may have restarted)"
LOOPBACK_NAMES = ("localhost",)


class AccessError(BadInputError, ValueError):
    """The panel cannot be served as asked (a public bind without a token, an unreadable token file)."""


def is_loopback(host: str) -> bool:
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def parse_bind(text: str) -> tuple[str, int]:
    """HOST:PORT (an IPv6 host in brackets); PORT 0 lets the system choose."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise AccessError(f"--bind {text!r}: expected HOST:PORT, e.g. 127.0.0.1:8080")
    try:
        p = int(port)
    except ValueError:
        p = -1
    if not 0 <= p <= 65535:
        raise AccessError(f"--bind {text!r}: port {port!r} is not 0-65535")
    return host.strip("[]"), p


#: A token file holds one line of a few dozen characters.
MAX_SECRET_FILE_BYTES = 4096


def read_token_file(path: str) -> str:
    """The token on the file's first line; the file bounded (the panel is a service: a token_file of
    /dev/zero must not take the host's memory), every way it is unusable one AccessError naming it."""
    try:
        token = read_line(path, MAX_SECRET_FILE_BYTES, "token file")
    except InputError as e:
        raise AccessError(str(e)) from None
    if len(token) < 16:
        raise AccessError(f"{path}: panel token shorter than 16 characters")
    return token


def machine_names(host: str) -> frozenset[str]:
    """The names a request to this machine may carry in its Host header: the bind address (unless a
    wildcard: then every address of the machine's interfaces it answers on, a wall screen or a tablet opened
    by http://192.0.2.2:8080), this machine's host name, its fully qualified name and their addresses."""
    from compass_eol.common.netaddr import wildcard_addresses
    names = set(wildcard_addresses(host)) if host in ("0.0.0.0", "::") else {host.lower()}
    for n in {socket.gethostname(), socket.getfqdn()}:
        names.add(n.lower())
        try:
            names.update(a[4][0] for a in socket.getaddrinfo(n, None))
        except OSError:
            pass
    return frozenset(names)


@dataclass(frozen=True)
class Access:
    host: str
    port: int
    #: None: no token (loopback only).
    token: str | None
    csrf: str
    #: The Host names a non-loopback bind answers (the loopback's are always answered).
    names: frozenset[str] = frozenset()
    #: Whether the panel serves HTTPS (the Origin of its own page then starts with https).
    tls: bool = False
    #: The station's id: part of the cookie's name.
    station: str = ""

    @classmethod
    def for_bind(cls, host: str, port: int, token: str | None, csrf: str, hostnames=(), tls: bool = False,
                 station: str = "") -> Access:
        """A loopback bind may go without a token; any other needs one (generated when not given)."""
        if token is None and not is_loopback(host):
            token = secrets.token_urlsafe(24)
        names = machine_names(host) | {n.lower() for n in hostnames} if not is_loopback(host) else frozenset()
        return cls(host, port, token, csrf, names, tls, station)

    @property
    def public(self) -> bool:
        return not is_loopback(self.host)

    def host_ok(self, host_header: str) -> bool:
        """The loopback's names always; on a public bind the machine's and the configured names too. Any
        other Host is refused (DNS rebinding, a request meant for another server)."""
        name = host_header.rsplit(":", 1)[0] if not host_header.endswith("]") else host_header
        name = name.strip("[]").lower()
        if not name:
            return False
        return is_loopback(name) or (self.public and name in self.names)

    def cookie_name(self, port: int) -> str:
        """This panel's cookie: the station's and the listening port's (``port``, the one the request came
        in on: a bind to port 0 learns its port only once it listens)."""
        return f"{COOKIE}_{re.sub(r'[^A-Za-z0-9_-]', '_', self.station)}_{port}"

    def token_ok(self, headers: dict[str, str], query: str, port: int) -> tuple[bool, bool]:
        """(allowed, came in the query: set the cookie and reload without it)."""
        if self.token is None:
            return True, False
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer ") and _same(auth[7:].strip(), self.token):
            return True, False
        jar = SimpleCookie()
        try:
            jar.load(headers.get("cookie", ""))
        except Exception:
            jar = SimpleCookie()
        name = self.cookie_name(port)
        if name in jar and _same(jar[name].value, self.token):
            return True, False
        q = parse_qs(query).get("token", [""])[0]
        if q and _same(q, self.token):
            return True, True
        return False, False

    def csrf_ok(self, headers: dict[str, str], scheme: str) -> str:
        """'' if a state-changing request is the panel's own page, else why not."""
        if not _same(headers.get("x-csrf-token", ""), self.csrf):
            return STALE_CSRF
        if headers.get("content-type", "").split(";")[0].strip() != "application/json":
            return "expected a JSON body"
        origin = headers.get("origin")
        if origin is not None and origin != f"{scheme}://{headers.get('host', '')}":
            return "cross-origin request refused"
        return ""

    def cookie_header(self, port: int) -> str:
        return (f"{self.cookie_name(port)}={self.token}; Path=/; HttpOnly; SameSite=Strict"
                + ("; Secure" if self.tls else ""))


def _same(a: str, b: str) -> bool:
    return hmac.compare_digest(a.encode(), b.encode())
