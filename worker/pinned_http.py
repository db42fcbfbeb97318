"""urllib openers that connect to an address vetted beforehand, not to whatever the host's
name resolves to by the time the connection is made.

Checking a webhook host's addresses and then letting the request resolve the name again
leaves a window in which a host can start answering with a private address (DNS rebinding).
Here the request connects to the vetted address itself and keeps the name for everything
else: the Host header, TLS SNI and the certificate check.
"""

from __future__ import annotations

import http.client
import socket
import ssl
import urllib.request


def _connect(host_port: tuple[str, int], address: str, timeout, source_address) -> socket.socket:
    return socket.create_connection((address, host_port[1]), timeout, source_address)


class _PinnedHTTPConnection(http.client.HTTPConnection):
    address = ""

    def connect(self) -> None:
        self.sock = _connect((self.host, self.port), self.address, self.timeout,
                             self.source_address)


class _PinnedHTTPSConnection(http.client.HTTPSConnection):
    address = ""

    def connect(self) -> None:
        sock = _connect((self.host, self.port), self.address, self.timeout, self.source_address)
        # server_hostname is the name, not the address: SNI and certificate matching use it.
        self.sock = self._context.wrap_socket(sock, server_hostname=self.host)


def opener(address: str, *handlers, context: ssl.SSLContext | None = None
           ) -> urllib.request.OpenerDirector:
    """An opener whose http and https connections all go to ``address`` (an IP); ``context``
    verifies TLS (default: the system's trust store)."""
    http_cls = type("PinnedHTTP", (_PinnedHTTPConnection,), {"address": address})
    https_cls = type("PinnedHTTPS", (_PinnedHTTPSConnection,), {"address": address})

    class HTTP(urllib.request.HTTPHandler):
        def http_open(self, req):
            return self.do_open(http_cls, req)

    class HTTPS(urllib.request.HTTPSHandler):
        def https_open(self, req):
            return self.do_open(https_cls, req, context=self._context)

    return urllib.request.build_opener(HTTP, HTTPS(context=context), *handlers)
