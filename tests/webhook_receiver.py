"""A real local HTTP server that receives webhooks and answers as a test tells it to."""

from __future__ import annotations

import json
import ssl
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


class Receiver:
    """POSTs are recorded (headers, body); ``answers`` are the status codes to give in turn
    (the last one repeats); ``hang_s`` makes every answer wait that long first; ``tls`` (a
    server context) makes it answer HTTPS."""

    def __init__(self, port: int = 0, answers: tuple[int, ...] = (200,), hang_s: float = 0.0,
                 tls: ssl.SSLContext | None = None):
        self.answers, self.hang_s = list(answers), hang_s
        self.received: list[tuple[dict[str, str], str]] = []
        self._lock = threading.Lock()
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 (http.server's name)
                body = self.rfile.read(int(self.headers.get("content-length", 0))).decode()
                with receiver._lock:
                    receiver.received.append(({k.lower(): v for k, v in self.headers.items()},
                                              body))
                    code = receiver.answers.pop(0) if len(receiver.answers) > 1 else \
                        receiver.answers[0]
                if receiver.hang_s:
                    time.sleep(receiver.hang_s)
                try:
                    self.send_response(code)
                    self.send_header("content-length", "0")
                    self.end_headers()
                except OSError:
                    pass  # the sender gave up waiting and closed the connection

            def log_message(self, *args) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", port), Handler)
        self.server.daemon_threads = True
        if tls is not None:
            self.server.socket = tls.wrap_socket(self.server.socket, server_side=True)
        self.port = self.server.server_address[1]
        self.url = f"http://127.0.0.1:{self.port}/hook"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def events(self) -> list[dict]:
        with self._lock:
            return [json.loads(body) for _, body in self.received]

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()

    def __enter__(self) -> "Receiver":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
