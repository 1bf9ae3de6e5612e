"""Shared behaviour of the polled motion axes (turntable and stage drivers).

See :mod:`devices.modbus_turntable` and :mod:`devices.zaber_stage`.

:class:`PolledAxis` owns the move/home/stop bookkeeping and the :meth:`~PolledAxis.wait` polling
loop; a driver supplies the status read, the commands and the small predicates and messages that
differ between devices.
"""

from __future__ import annotations

import threading
from typing import Self

from .errors import DeviceTimeoutError
from .protocols import AxisStatus, Clock


class PolledAxis:
    """Base for an axis that is commanded, then polled until its move ends.

    Subclasses set :attr:`units` and implement :meth:`connect`, :meth:`close`, :meth:`status`,
    :meth:`start_move`, :meth:`home`, :meth:`_send_stop`, :meth:`_raise_if_alarm` and
    :meth:`_finished`; :meth:`_idle` and :meth:`_timeout_detail` may be overridden.
    """

    units = ""

    clock: Clock
    poll_s: float
    move_timeout_s: float
    home_timeout_s: float
    name: str

    def _init_axis(
        self,
        *,
        clock: Clock,
        poll_s: float,
        move_timeout_s: float,
        home_timeout_s: float,
        name: str,
    ) -> None:
        self.clock = clock
        self.poll_s = poll_s
        self.move_timeout_s = move_timeout_s
        self.home_timeout_s = home_timeout_s
        self.name = name
        self.target: float | None = None
        self._homing = False
        self._stopped = threading.Event()

    # -- link ---------------------------------------------------------------------------------
    def connect(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- reads --------------------------------------------------------------------------------
    def status(self) -> AxisStatus:
        raise NotImplementedError

    # -- motion -------------------------------------------------------------------------------
    def start_move(self, target: float) -> None:
        raise NotImplementedError

    def home(self, *, timeout: float | None = None) -> AxisStatus:
        raise NotImplementedError

    def wait(self, *, timeout: float | None = None) -> AxisStatus:
        """Poll until the move ends; raise on alarm, on stop short of target, or after timeout."""
        limit = (
            timeout
            if timeout is not None
            else (self.home_timeout_s if self._homing else self.move_timeout_s)
        )
        deadline = self.clock.monotonic() + limit
        while True:
            st = self.status()
            self._raise_if_alarm(st)
            if self._idle(st):
                return self._finished(st)
            if self.clock.monotonic() >= deadline:
                what = "homing" if self._homing else f"move to {self.target:g} {self.units}"
                raise DeviceTimeoutError(
                    f"{self.name}: {what} not finished after {limit:g} s "
                    f"(at {st.position:g} {self.units}{self._timeout_detail(st)})"
                )
            self.clock.sleep(self.poll_s)

    def move_to(self, target: float, *, timeout: float | None = None) -> AxisStatus:
        """Move to ``target`` (in :attr:`units`) and wait until the move has ended there."""
        self.start_move(target)
        return self.wait(timeout=timeout)

    def stop(self) -> None:
        """Stop the axis: no limit or state check comes first, reconnects if needed."""
        self._stopped.set()
        self._send_stop()

    # -- helpers for subclasses ---------------------------------------------------------------
    def _begin_move(self) -> None:
        """Bookkeeping before a move command is sent."""
        self._stopped.clear()
        self._homing = False

    def _begin_home(self) -> None:
        """Bookkeeping before a home command is sent."""
        self._stopped.clear()
        self._homing = True
        self.target = None

    def _send_stop(self) -> None:
        raise NotImplementedError

    def _idle(self, st: AxisStatus) -> bool:
        """Whether ``st`` means the move (or homing) has ended; by default, not moving."""
        return not st.moving

    def _timeout_detail(self, st: AxisStatus) -> str:
        """Extra text after the position in the timeout message."""
        return ""

    def _raise_if_alarm(self, st: AxisStatus) -> None:
        raise NotImplementedError

    def _finished(self, st: AxisStatus) -> AxisStatus:
        raise NotImplementedError
