"""The Zaber ASCII protocol: command lines and reply parsing (no I/O here).

A command is ``/<device> [<axis>] <command> [<data>]`` ending in a newline, e.g.
``/1 1 move abs 20000``. A reply is ``@<device> <axis> <OK|RJ> <IDLE|BUSY> <flag> <data>``,
e.g. ``@01 1 OK IDLE -- 20000``; ``RJ`` carries the reason in the data field
(``@01 1 RJ IDLE -- BADDATA``). Lines starting ``#`` are info and ``!`` alerts; a driver
skips them while waiting for its reply. An optional ``:XX`` checksum suffix is verified.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .errors import ProtocolError

_REPLY = re.compile(
    r"^@(?P<device>\d{2}) (?P<axis>\d+) (?:(?P<id>\d{1,2}) )?(?P<reply>OK|RJ) "
    r"(?P<status>IDLE|BUSY) (?P<flag>[A-Z-]{2}) (?P<data>\S+(?: \S+)*)$"
)

#: Flag meaning the axis has no reference position (not homed).
NO_REFERENCE = "WR"


@dataclass(frozen=True)
class Reply:
    """A parsed ``@`` reply line."""

    device: int
    axis: int
    ok: bool
    busy: bool
    flag: str
    data: str

    @property
    def fault(self) -> bool:
        """The warning flag is a fault (Zaber's ``F`` class: stalled, driver disabled, ...)."""
        return self.flag.startswith("F")


def command_line(device: int, command: str, axis: int | None = None) -> bytes:
    """Encode ``/<device> [<axis>] <command>\\n`` as ASCII bytes."""
    parts = [f"/{device}"]
    if axis is not None:
        parts.append(str(axis))
    if command:
        parts.append(command)
    return (" ".join(parts) + "\n").encode("ascii")


def _checksum_ok(body: str, checksum: str) -> bool:
    total = sum(body.encode("ascii")) + int(checksum, 16)
    return total & 0xFF == 0


def parse_reply(line: bytes | str) -> Reply:
    """Parse one reply line; raise :class:`ProtocolError` if it is not a valid ``@`` reply."""
    try:
        text = line.decode("ascii") if isinstance(line, bytes) else line
    except UnicodeDecodeError as err:
        raise ProtocolError(f"garbled reply {line!r}") from err
    text = text.strip("\r\n")
    if len(text) > 3 and text[-3] == ":":
        body, checksum = text[:-3], text[-2:]
        try:
            ok = _checksum_ok(body[1:], checksum)
        except ValueError:
            ok = False
        if not ok:
            raise ProtocolError(f"reply with a bad checksum {text!r}")
        text = body
    m = _REPLY.match(text)
    if not m:
        raise ProtocolError(f"garbled reply {text!r}")
    return Reply(
        device=int(m["device"]),
        axis=int(m["axis"]),
        ok=m["reply"] == "OK",
        busy=m["status"] == "BUSY",
        flag=m["flag"],
        data=m["data"],
    )


def is_message(line: bytes) -> bool:
    """Whether ``line`` is an ``@`` reply (``#`` info and ``!`` alert lines are not)."""
    return line.lstrip()[:1] == b"@"
