"""urllib openers that connect to an address vetted beforehand, not to whatever the host's
name resolves to by the time the connection is made.

Checking a webhook host's addresses and then letting the request resolve the name again
leaves a window in which a host can start answering with a private address (DNS rebinding).
Here the request connects to the vetted addresses themselves and keeps the name for everything
else: the Host header, TLS SNI and the certificate check.
"""

from __future__ import annotations

import http.client
import socket
import ssl
import urllib.request


def _connect(addresses: tuple[str, ...], port: int, timeout, source_address) -> socket.socket:
    # In turn, as socket.create_connection does with what the name resolves to: a host with
    # an IPv6 and an IPv4 address stays reachable from a machine without IPv6.
    error: OSError | None = None
    for address in addresses:
        try:
            return socket.create_connection((address, port), timeout, source_address)
        except OSError as exc:
            error = exc
    raise error or OSError("no address to connect to")


class _PinnedHTTPConnection(http.client.HTTPConnection):
    addresses: tuple[str, ...] = ()

    def connect(self) -> None:
        self.sock = _connect(self.addresses, self.port, self.timeout, self.source_address)


class _PinnedHTTPSConnection(http.client.HTTPSConnection):
    addresses: tuple[str, ...] = ()

    def connect(self) -> None:
        sock = _connect(self.addresses, self.port, self.timeout, self.source_address)
        # server_hostname is the name, not the address: SNI and certificate matching use it.
        self.sock = self._context.wrap_socket(sock, server_hostname=self.host)


def opener(addresses: list[str], *handlers, context: ssl.SSLContext | None = None
           ) -> urllib.request.OpenerDirector:
    """An opener whose http and https connections go to ``addresses`` (IPs, tried in turn);
    ``context`` verifies TLS (default: the system's trust store)."""
    pinned = {"addresses": tuple(addresses)}
    http_cls = type("PinnedHTTP", (_PinnedHTTPConnection,), pinned)
    https_cls = type("PinnedHTTPS", (_PinnedHTTPSConnection,), pinned)

    class HTTP(urllib.request.HTTPHandler):
        def http_open(self, req):
            return self.do_open(http_cls, req)

    class HTTPS(urllib.request.HTTPSHandler):
        def https_open(self, req):
            return self.do_open(https_cls, req, context=self._context)

    return urllib.request.build_opener(HTTP, HTTPS(context=context), *handlers)
