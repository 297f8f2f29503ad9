"""A real OSC receiver for the sender tests: python-osc's UDP server on a loopback port, served on a thread,
keeping every message it is handed with the datagram it came in."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable

from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer

APPLY = "/VMC/Ext/Blend/Apply"
BLEND = "/VMC/Ext/Blend/Val"
BONE = "/VMC/Ext/Bone/Pos"


class _Server(BlockingOSCUDPServer):
    def __init__(self, address, dispatcher, owner: OscReceiver):
        self.owner = owner
        super().__init__(address, dispatcher)

    def verify_request(self, request, client_address) -> bool:
        self.owner.datagrams += 1
        return super().verify_request(request, client_address)


class OscReceiver:
    """python-osc receiving on ``host:port`` (port 0: a free one, in ``.port``); ``messages`` holds
    ``(datagram number, address, args)`` in arrival order."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.datagrams = 0
        self.messages: list[tuple[int, str, tuple]] = []
        dispatcher = Dispatcher()
        dispatcher.set_default_handler(
            lambda address, *args: self.messages.append((self.datagrams, address, args))
        )
        self.server = _Server((host, port), dispatcher, self)
        self.server.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.port = self.server.server_address[1]
        self._thread = threading.Thread(target=self.server.serve_forever, args=(0.02,), daemon=True)
        self._thread.start()

    def count(self, address: str) -> int:
        return sum(1 for _, a, _ in list(self.messages) if a == address)

    def wait(self, done: Callable[[], bool], timeout: float = 5.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if done():
                return True
            time.sleep(0.01)
        return done()

    def vmc_frames(self) -> list[dict]:
        """Each applied VMC frame: its blendshape values by name, ``"_head"`` the head bone's args, ``"_t"``."""
        frames, current = [], {}
        for _, address, args in list(self.messages):
            if address == BLEND:
                current[args[0]] = args[1]
            elif address == BONE and args[0] == "Head":
                current["_head"] = args[1:]
            elif address == "/VMC/Ext/T":
                current["_t"] = args[0]
            elif address == APPLY:
                frames.append(current)
                current = {}
        return frames

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        self._thread.join(2)

    def __enter__(self) -> OscReceiver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
