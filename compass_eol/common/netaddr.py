"""This machine's own IP addresses, from its network interfaces (Linux): what a browser on the line may put
in the Host header of a request to a server bound to every address (``--bind 0.0.0.0:PORT``).

IPv4 addresses by the SIOCGIFADDR ioctl on each interface (an interface without one is skipped), IPv6 from
/proc/net/if_inet6. Link-local IPv6 addresses are left out: a browser names them with a zone ("%eth0") that
a Host header cannot carry."""

from __future__ import annotations

import fcntl
import ipaddress
import socket
import struct

SIOCGIFADDR = 0x8915
IF_INET6 = "/proc/net/if_inet6"


def _ipv4(name: str) -> str | None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            packed = fcntl.ioctl(s.fileno(), SIOCGIFADDR, struct.pack("256s", name.encode()[:15]))
        except OSError:                          # no IPv4 address on it (down, or IPv6 only)
            return None
    return socket.inet_ntoa(packed[20:24])


def _ipv6(path: str = IF_INET6) -> list[str]:
    try:
        with open(path, encoding="ascii") as f:
            rows = [line.split() for line in f]
    except OSError:                              # no IPv6 on this kernel
        return []
    out = []
    for row in rows:
        if row and len(row[0]) == 32:
            addr = ipaddress.IPv6Address(bytes.fromhex(row[0]))
            if not addr.is_link_local:
                out.append(str(addr))
    return out


def interface_addresses(family: int | None = None) -> frozenset[str]:
    """Every address of this machine's interfaces (``family``: socket.AF_INET or AF_INET6 only), loopback
    included."""
    v4 = {a for _, name in socket.if_nameindex() if (a := _ipv4(name))} if family != socket.AF_INET6 else set()
    v6 = set(_ipv6()) if family != socket.AF_INET else set()
    return frozenset(v4 | v6)


def wildcard_addresses(host: str) -> frozenset[str]:
    """The addresses a server bound to ``host`` answers on when ``host`` is a wildcard (0.0.0.0: IPv4; '::':
    both, as Linux binds it dual-stack by default); none for any other host (its own address is its name)."""
    if host == "0.0.0.0":
        return interface_addresses(socket.AF_INET)
    if host in ("::", ""):
        return interface_addresses()
    return frozenset()
