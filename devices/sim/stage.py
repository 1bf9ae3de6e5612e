"""A simulated Zaber ASCII stage over TCP (``socket://127.0.0.1:N``) and over a pty.

One thread runs a ``select`` loop over the listening socket, its clients and the pty master,
so both transports reach the same device. The motion model runs on an injectable clock.
Commands it understands: ``/1`` (status), ``get pos``, ``move abs|rel N``, ``move min|max``,
``home``, ``stop``, ``get maxspeed``, ``get limit.max``; anything else answers ``RJ`` with
Zaber's reason word (``BADCOMMAND``, ``BADDATA``, ``BADAXIS``).

Fault hooks: :meth:`StageSimulator.set_silent`, :meth:`~StageSimulator.garble_next`,
:meth:`~StageSimulator.raise_fault`, :meth:`~StageSimulator.drop_connections`,
:meth:`~StageSimulator.unplug`.
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
import threading
import tty

from devices.clock import RealClock
from devices.protocols import Clock

from .motion import MotionAxis


class StageSimulator:
    """A one-axis Zaber ASCII device.

    Parameters
    ----------
    port
        TCP port on 127.0.0.1 (0 picks a free one); ``None`` serves no TCP.
    pty
        Also serve on a pseudo-terminal (:attr:`pty_path`).
    clock
        Time source of the motion model.
    device
        Device number (``/1``); replies are ``@01``.
    microsteps_per_mm, travel_mm, speed_mm_s, accel_mm_s2, settle_s
        Units and motion model.
    homed
        Whether the axis starts with a reference position (else flag ``WR``).
    """

    def __init__(
        self,
        *,
        port: int | None = 0,
        pty: bool = False,
        clock: Clock | None = None,
        device: int = 1,
        microsteps_per_mm: float = 20000.0,
        travel_mm: float = 100.0,
        speed_mm_s: float = 10.0,
        accel_mm_s2: float = 50.0,
        settle_s: float = 0.0,
        homed: bool = False,
    ) -> None:
        self.clock = clock or RealClock()
        self.device = device
        self.steps_per_mm = microsteps_per_mm
        self.max_steps = round(travel_mm * microsteps_per_mm)
        self.axis = MotionAxis(
            self.clock,
            speed=speed_mm_s * microsteps_per_mm,
            accel=accel_mm_s2 * microsteps_per_mm,
            settle_s=settle_s,
            homed=homed,
        )
        self.host = "127.0.0.1"
        self.port = port
        self.want_pty = pty
        self.pty_path: str | None = None
        self.received: list[str] = []  # every command line, for tests and logs
        self.fault = ""  # a two-letter F flag while a fault is latched
        self._silent = False
        self._garble = 0
        self._prefix = ""
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._listener: socket.socket | None = None
        self._clients: dict[socket.socket, bytearray] = {}
        self._master: int | None = None
        self._slave: int | None = None
        self._pty_buf = bytearray()
        self._wake_r, self._wake_w = -1, -1
        self._drop: threading.Event | None = None
        self._unplug: threading.Event | None = None

    # -- lifecycle ----------------------------------------------------------------------------
    def start(self) -> StageSimulator:
        """Open the endpoints and start the loop thread."""
        if self._thread is not None:
            return self
        if self.port is not None:
            self._listener = socket.create_server((self.host, self.port))
            self.port = self._listener.getsockname()[1]
        if self.want_pty:
            self._master, self._slave = os.openpty()
            tty.setraw(self._slave)  # no echo, no line discipline: bytes pass as on a serial line
            self.pty_path = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        self._stopping = False
        self._thread = threading.Thread(target=self._loop, name="stage-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the loop, join the thread, close every endpoint (idempotent)."""
        if self._thread is None:
            return
        self._stopping = True
        os.write(self._wake_w, b"x")
        self._thread.join(10)
        self._thread = None
        for sock in list(self._clients):
            sock.close()
        self._clients.clear()
        if self._listener is not None:
            self._listener.close()
            self._listener = None
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            if fd is not None and fd >= 0:
                os.close(fd)
        self._master = self._slave = None
        self._wake_r = self._wake_w = -1

    def __enter__(self) -> StageSimulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def url(self) -> str:
        """``socket://127.0.0.1:N`` for the TCP endpoint (the pty's path if TCP is off)."""
        if self.port is None:
            return str(self.pty_path)
        return f"socket://{self.host}:{self.port}"

    # -- fault hooks --------------------------------------------------------------------------
    def set_silent(self, silent: bool = True) -> None:
        """Read commands and answer nothing."""
        with self._lock:
            self._silent = silent

    def garble_next(self, count: int = 1) -> None:
        """Corrupt the next ``count`` replies (line noise)."""
        with self._lock:
            self._garble = count

    def prefix_next(self, lines: str) -> None:
        """Send ``lines`` (``#`` info, ``!`` alerts) before the next reply."""
        with self._lock:
            self._prefix = lines

    def raise_fault(self, flag: str = "FS") -> None:
        """Latch a fault flag (``FS`` stalled, ``FD`` driver disabled); motion stops dead."""
        with self._lock:
            self.fault = flag
            self.axis.raise_alarm(1)

    def clear_fault(self) -> None:
        """Clear a latched fault."""
        with self._lock:
            self.fault = ""
            self.axis.reset_alarm()

    def drop_connections(self) -> None:
        """Close every TCP client from the server side; returns once they are closed."""
        done = threading.Event()
        with self._lock:
            self._drop = done
        os.write(self._wake_w, b"d")
        done.wait(5)

    def unplug(self) -> None:
        """The device vanishes (a USB-serial adapter pulled): the pty closes on this side, so
        the driver's port fails with EIO, and every TCP client and the listener close, so
        nothing reconnects. Returns once it is done; :meth:`stop` still ends the thread."""
        done = threading.Event()
        with self._lock:
            self._unplug = done
        os.write(self._wake_w, b"u")
        done.wait(5)

    # -- loop ---------------------------------------------------------------------------------
    def _loop(self) -> None:
        while not self._stopping:
            readers: list = [self._wake_r, *self._clients]
            if self._listener is not None:
                readers.append(self._listener)
            if self._master is not None:
                readers.append(self._master)
            ready, _, _ = select.select(readers, [], [], 1.0)
            for r in ready:
                if r == self._wake_r:
                    os.read(self._wake_r, 64)
                    self._maybe_drop()
                    if self._maybe_unplug():
                        break  # the descriptors in `ready` may be closed now
                elif r is self._listener:
                    conn, _ = self._listener.accept()
                    self._clients[conn] = bytearray()
                elif r == self._master:
                    try:
                        data = os.read(self._master, 4096)
                    except OSError:
                        continue
                    self._feed(self._pty_buf, data, lambda b: os.write(self._master, b))
                else:
                    self._serve_client(r)

    def _maybe_drop(self) -> None:
        with self._lock:
            drop, self._drop = self._drop, None
        if drop is not None:
            for sock in list(self._clients):
                sock.close()
            self._clients.clear()
            drop.set()

    def _maybe_unplug(self) -> bool:
        with self._lock:
            unplug, self._unplug = self._unplug, None
        if unplug is None:
            return False
        for sock in list(self._clients):
            sock.close()
        self._clients.clear()
        if self._listener is not None:
            self._listener.close()
            self._listener = None
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None
        unplug.set()
        return True

    def _serve_client(self, sock: socket.socket) -> None:
        try:
            data = sock.recv(4096)
        except OSError:
            data = b""
        if not data:
            sock.close()
            self._clients.pop(sock, None)
            return
        with contextlib.suppress(OSError):
            self._feed(self._clients[sock], data, sock.sendall)

    def _feed(self, buf: bytearray, data: bytes, send) -> None:
        buf.extend(data)
        while b"\n" in buf:
            raw, _, rest = bytes(buf).partition(b"\n")
            buf[:] = rest
            line = raw.decode("ascii", "replace").strip()
            reply = self._handle(line)
            if reply is not None:
                send(reply)

    # -- protocol -----------------------------------------------------------------------------
    def _handle(self, line: str) -> bytes | None:
        with self._lock:
            self.received.append(line)
            if not line.startswith("/") or self._silent:
                return None  # Zaber devices ignore lines that are not commands
            words = line[1:].split()
            device = int(words[0]) if words and words[0].isdigit() else 0
            if words and words[0].isdigit():
                words = words[1:]
            if device not in (0, self.device):
                return None  # addressed to another device on the chain
            axis = 0
            if words and words[0].isdigit():
                axis = int(words.pop(0))
            reply, data = self._execute(axis, words)
            status = "BUSY" if self.axis.moving() else "IDLE"
            if self.fault:
                flag = self.fault
            elif not self.axis.homed:
                flag = "WR"
            else:
                flag = "--"
            text = f"@{self.device:02d} {axis} {reply} {status} {flag} {data}\r\n"
            if self._garble:
                self._garble -= 1
                text = text[:2] + "#\x15" + text[3:].replace("OK", "0K")  # line noise
            text, self._prefix = self._prefix + text, ""
            return text.encode("ascii", "replace")

    def _execute(self, axis: int, words: list[str]) -> tuple[str, str]:
        if axis not in (0, 1):
            return "RJ", "BADAXIS"
        if not words:
            return "OK", "0"
        cmd = words[0]
        if cmd == "get" and len(words) == 2:
            values = {
                "pos": round(self.axis.position()),
                "maxspeed": round(self.axis.speed / 1.6384),  # Zaber's speed unit
                "limit.max": self.max_steps,
            }
            if words[1] not in values:
                return "RJ", "BADCOMMAND"
            return "OK", str(values[words[1]])
        if cmd == "stop" and len(words) == 1:
            self.axis.stop()
            return "OK", "0"
        if cmd == "home" and len(words) == 1:
            if self.fault:
                return "RJ", "DRIVERDISABLED"
            self.axis.home()
            return "OK", "0"
        if cmd == "move" and len(words) >= 2:
            return self._move(words[1:])  # axis 0 on a one-axis device means that axis
        return "RJ", "BADCOMMAND"

    def _move(self, args: list[str]) -> tuple[str, str]:
        kind = args[0]
        if kind in ("min", "max") and len(args) == 1:
            target = 0 if kind == "min" else self.max_steps
        elif kind in ("abs", "rel") and len(args) == 2:
            try:
                value = int(args[1])
            except ValueError:
                return "RJ", "BADDATA"
            target = value if kind == "abs" else round(self.axis.position()) + value
        else:
            return "RJ", "BADCOMMAND"
        if not 0 <= target <= self.max_steps:
            return "RJ", "BADDATA"
        if self.fault:
            return "RJ", "DRIVERDISABLED"
        self.axis.move(target)
        return "OK", "0"
