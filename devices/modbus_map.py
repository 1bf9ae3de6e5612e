"""The register map of a Modbus turntable drive, with defaults matching the simulator.

Defaults (0-based holding registers)::

    0-1  target position   int32, high word first, 0.01 degree per count
    2-3  actual position   int32, read-only
    4    speed             0.1 degree/s per unit
    5    command           1 move absolute, 2 stop, 3 home, 4 reset alarm
    6    status bits       bit 0 moving, 1 in position, 2 homed, 3 alarm
    7    alarm code

Manuals that number registers 4xxxx from 1 are matched with ``base = 40001``: every address
in the map is then written as in the manual and the protocol address is ``number - base``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Literal

from .settings import Section


@dataclass(frozen=True)
class Commands:
    """Values written to the command register."""

    move: int = 1
    stop: int = 2
    home: int = 3
    reset: int = 4


@dataclass(frozen=True)
class StatusBits:
    """Bit numbers in the status register."""

    moving: int = 0
    in_position: int = 1
    homed: int = 2
    alarm: int = 3


@dataclass(frozen=True)
class RegisterMap:
    """Where a drive keeps what the turntable driver reads and writes.

    Addresses are as written in the rig config; :meth:`address` subtracts ``base``.
    """

    base: int = 0
    word_order: Literal["big", "little"] = "big"
    target: int = 0
    actual: int = 2
    speed: int = 4
    command: int = 5
    status: int = 6
    alarm_code: int = 7
    counts_per_degree: float = 100.0
    speed_units_per_degree_s: float = 10.0
    commands: Commands = field(default_factory=Commands)
    bits: StatusBits = field(default_factory=StatusBits)

    REGISTERS = ("target", "actual", "speed", "command", "status", "alarm_code")

    def address(self, name: str) -> int:
        """Protocol address (0-based) of register ``name``."""
        return int(getattr(self, name)) - self.base

    def labels(self) -> dict[int, tuple[str, int]]:
        """Protocol address -> (key in the rig file, width in registers) of each register."""
        return {self.address(n): (n, 2 if n in ("target", "actual") else 1) for n in self.REGISTERS}

    def block(self) -> tuple[int, int]:
        """``(first, count)`` of the smallest contiguous block holding every register."""
        spans = [(self.address(n), 2 if n in ("target", "actual") else 1) for n in self.REGISTERS]
        first = min(a for a, _ in spans)
        last = max(a + w for a, w in spans)
        return first, last - first

    def runs(self) -> list[tuple[int, int]]:
        """``(first, count)`` of each contiguous run of mapped registers, for block reads
        that never touch an unmapped address (drives answer those with exception 2)."""
        spans = sorted(
            (self.address(n), 2 if n in ("target", "actual") else 1) for n in self.REGISTERS
        )
        runs: list[list[int]] = []
        for a, w in spans:
            if runs and runs[-1][0] + runs[-1][1] == a:
                runs[-1][1] += w
            else:
                runs.append([a, w])
        return [(a, n) for a, n in runs]

    def to_counts(self, degrees: float) -> int:
        """Degrees to drive counts, rounded to the nearest count."""
        return round(degrees * self.counts_per_degree)

    def to_degrees(self, counts: int) -> float:
        """Drive counts to degrees."""
        return counts / self.counts_per_degree

    @classmethod
    def from_section(cls, sec: Section) -> RegisterMap:
        """Read a ``[<role>.map]`` table; absent keys keep the defaults above."""
        d = cls()
        base = sec.int("base", d.base, min=0, max=65535)
        kwargs: dict = {"base": base}
        kwargs["word_order"] = sec.str("word_order", d.word_order, choices=("big", "little"))
        for name in cls.REGISTERS:
            kwargs[name] = sec.int(name, getattr(d, name), min=base, max=base + 65535)
        kwargs["counts_per_degree"] = sec.float(
            "counts_per_degree", d.counts_per_degree, positive=True
        )
        kwargs["speed_units_per_degree_s"] = sec.float(
            "speed_units_per_degree_s", d.speed_units_per_degree_s, positive=True
        )
        cmd_sec = sec.table("commands")
        kwargs["commands"] = Commands(
            **{f.name: cmd_sec.int(f.name, f.default, min=0, max=65535) for f in fields(Commands)}
        )
        cmd_sec.finish()
        bit_sec = sec.table("status_bits")
        kwargs["bits"] = StatusBits(
            **{f.name: bit_sec.int(f.name, f.default, min=0, max=15) for f in fields(StatusBits)}
        )
        bit_sec.finish()
        sec.finish()
        rmap = cls(**kwargs)
        rmap._check_overlap(sec)
        return rmap

    def _check_overlap(self, sec: Section) -> None:
        taken: dict[int, str] = {}
        for name in self.REGISTERS:
            a = self.address(name)
            for addr in range(a, a + (2 if name in ("target", "actual") else 1)):
                if addr in taken:
                    raise sec.error(name, f"register {addr + self.base} is also {taken[addr]}")
                taken[addr] = name
        values = [getattr(self.commands, f.name) for f in fields(Commands)]
        if len(set(values)) != len(values):
            raise sec.error("commands", f"command codes must differ, got {values}")
        bits = [getattr(self.bits, f.name) for f in fields(StatusBits)]
        if len(set(bits)) != len(bits):
            raise sec.error("status_bits", f"status bits must differ, got {bits}")


def int32_to_registers(value: int, word_order: str = "big") -> list[int]:
    """A signed 32-bit value as two 16-bit registers in ``word_order`` (``"big"``: high first)."""
    if not -(2**31) <= value < 2**31:
        raise ValueError(f"{value} does not fit in int32")
    u = value & 0xFFFFFFFF
    words = [u >> 16, u & 0xFFFF]
    return words if word_order == "big" else words[::-1]


def registers_to_int32(words: list[int], word_order: str = "big") -> int:
    """Two 16-bit registers in ``word_order`` as a signed 32-bit value."""
    hi, lo = words if word_order == "big" else words[::-1]
    u = (hi << 16) | lo
    return u - (1 << 32) if u & 0x80000000 else u
