"""Run callables and generators off the GUI thread; deliver their events on it.

A :class:`Worker` runs one plain callable or generator in a Python ``threading.Thread``
(not a ``QThreadPool``: pool threads outlive their work, and a thread we own can be joined
on close and is visible to the test suite's leaked-thread guard). Everything the thread
reports — each yielded event, the return value, an error, the end — crosses to the GUI
thread through one queued signal, so a slot never runs on the worker thread however it was
connected.

Abort always works: a flag checked between yields (a generator is then closed, running its
``finally``), plus ``on_abort`` callbacks (e.g. ``axis.stop``) for a callable blocked in a
device wait. Pause is not iterating: the thread parks between yields until resumed.
"""

from __future__ import annotations

import inspect
import threading
import traceback
from collections.abc import Callable, Iterable
from typing import Any

from PySide6.QtCore import QObject, Qt, Signal, Slot

_YIELDED, _RETURNED, _ERRORED, _FINISHED = range(4)


class Aborted(Exception):
    """Raised inside a worker's job by :meth:`Worker.check` once abort was requested."""


class Worker(QObject):
    """One job on its own thread.

    Parameters
    ----------
    fn
        A callable; if it returns a generator (or is a generator function), each value it
        yields is an event.
    *args, **kwargs
        Passed to ``fn``. If ``fn`` accepts a keyword ``worker``, it receives this worker
        (to call :meth:`check` or :meth:`report` from a long plain callable).
    name
        Thread name suffix, for logs and the leak guard's message.
    on_abort
        Callables run (on the aborting thread) when :meth:`abort` is called.

    Signals (all delivered on the GUI thread)
    ----------------------------------------
    yielded(object)   an event from a generator, or a :meth:`report` call
    returned(object)  the callable's return value (not emitted after an error or abort)
    errored(object)   the exception; ``exc.gui_traceback`` holds the formatted traceback
    finished()        always last
    """

    yielded = Signal(object)
    returned = Signal(object)
    errored = Signal(object)
    finished = Signal()
    _cross = Signal(int, object)  # worker thread -> GUI thread, always queued

    def __init__(
        self,
        fn: Callable[..., Any],
        *args: Any,
        name: str = "job",
        on_abort: Iterable[Callable[[], None]] = (),
        motion: bool = False,
        **kwargs: Any,
    ) -> None:
        super().__init__()
        self.fn, self.args, self.kwargs = fn, args, kwargs
        self.name = name
        self.motion = motion  # moves devices: the emergency stop aborts it
        self._on_abort = list(on_abort)
        self._abort = threading.Event()
        self._running = threading.Event()
        self._running.set()  # cleared while paused
        self._thread: threading.Thread | None = None
        self._done = False
        self._cross.connect(self._deliver, Qt.ConnectionType.QueuedConnection)
        try:
            if "worker" in inspect.signature(fn).parameters:
                self.kwargs["worker"] = self
        except (TypeError, ValueError):  # builtins without a signature
            pass

    # -- control (GUI thread) ---------------------------------------------------------------
    def start(self) -> Worker:
        if self._thread is not None:
            raise RuntimeError(f"worker {self.name} already started")
        self._thread = threading.Thread(target=self._run, name=f"gui-{self.name}", daemon=True)
        self._thread.start()
        return self

    def abort(self, *, callbacks: bool = True) -> None:
        """Ask the job to end: flag for the next yield or check, then the abort callbacks.

        ``callbacks=False`` only sets the flag, for a caller that stops the devices itself on
        another thread (the emergency stop: a device stop may wait one reply timeout).
        """
        self._abort.set()
        self._running.set()  # a paused job must wake up to see the flag
        if not callbacks:
            return
        for stop in self._on_abort:
            try:
                stop()
            except Exception:  # an abort callback failing must not keep the others from running
                traceback.print_exc()

    def pause(self) -> None:
        self._running.clear()

    def resume(self) -> None:
        self._running.set()

    @property
    def paused(self) -> bool:
        return not self._running.is_set()

    @property
    def aborted(self) -> bool:
        return self._abort.is_set()

    def is_alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def done(self) -> bool:
        """The thread has ended and ``finished`` has been delivered."""
        return self._done

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the thread; True when it has ended."""
        if self._thread is not None:
            self._thread.join(timeout)
        return not self.is_alive()

    # -- for the job (worker thread) --------------------------------------------------------
    def check(self) -> None:
        """Block while paused; raise :class:`Aborted` once abort was requested."""
        self._running.wait()
        if self._abort.is_set():
            raise Aborted(self.name)

    def report(self, event: Any) -> None:
        """Send an event to the GUI thread from a plain callable (as a generator's yield)."""
        self._send(_YIELDED, event)

    def sleep(self, seconds: float) -> None:
        """Sleep that ends early on abort (for demo pacing and polling)."""
        self._abort.wait(seconds)
        self.check()

    # -- internals --------------------------------------------------------------------------
    def _send(self, kind: int, payload: object) -> None:
        try:
            self._cross.emit(kind, payload)
        except RuntimeError:  # the window (and this QObject) is gone: nobody left to tell
            self._abort.set()

    def _run(self) -> None:
        try:
            result = self.fn(*self.args, **self.kwargs)
            if inspect.isgenerator(result):
                self._iterate(result)
            elif not self._abort.is_set():
                self._send(_RETURNED, result)
        except Aborted:
            pass
        except Exception as err:  # every error reaches the operator, none kills the thread
            err.gui_traceback = traceback.format_exc()  # type: ignore[attr-defined]
            self._send(_ERRORED, err)
        finally:
            self._send(_FINISHED, None)

    def _iterate(self, gen: Any) -> None:
        try:
            while True:
                self.check()
                try:
                    event = next(gen)
                except StopIteration as stop:
                    self._send(_RETURNED, stop.value)
                    return
                self._send(_YIELDED, event)
        finally:
            gen.close()  # runs the generator's own clean-up, on this thread

    @Slot(int, object)
    def _deliver(self, kind: int, payload: object) -> None:
        if kind == _YIELDED:
            self.yielded.emit(payload)
        elif kind == _RETURNED:
            self.returned.emit(payload)
        elif kind == _ERRORED:
            self.errored.emit(payload)
        else:
            self._done = True
            self.finished.emit()


class WorkerPool(QObject):
    """The workers a window has started, so close can abort and join them all."""

    changed = Signal()

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._workers: list[Worker] = []
        self._threads: list[threading.Thread] = []

    def start(
        self,
        fn: Callable[..., Any],
        *args: Any,
        name: str = "job",
        on_yielded: Callable[[Any], None] | None = None,
        on_returned: Callable[[Any], None] | None = None,
        on_errored: Callable[[BaseException], None] | None = None,
        on_finished: Callable[[], None] | None = None,
        on_abort: Iterable[Callable[[], None]] = (),
        motion: bool = False,
        **kwargs: Any,
    ) -> Worker:
        """Create, wire and start a worker; it leaves the pool when it has finished."""
        w = Worker(fn, *args, name=name, on_abort=on_abort, motion=motion, **kwargs)
        for signal, slot in (
            (w.yielded, on_yielded),
            (w.returned, on_returned),
            (w.errored, on_errored),
            (w.finished, on_finished),
        ):
            if slot is not None:
                signal.connect(slot)
        w.finished.connect(lambda w=w: self._forget(w))
        self._workers.append(w)
        w.start()
        self.changed.emit()
        return w

    def _forget(self, w: Worker) -> None:
        if w in self._workers:
            self._workers.remove(w)
            self.changed.emit()

    @property
    def workers(self) -> list[Worker]:
        return list(self._workers)

    def busy(self, name: str | None = None) -> bool:
        return any(w.is_alive() and (name is None or w.name == name) for w in self._workers)

    def abort_all(self) -> None:
        for w in list(self._workers):
            w.abort()

    def abort_motion(self) -> None:
        """Flag every worker that moves devices (no callbacks: the caller stops the axes)."""
        for w in list(self._workers):
            if w.motion:
                w.abort(callbacks=False)

    def join_all(self, timeout: float = 10.0) -> list[str]:
        """Abort and join every worker; names of those still running after ``timeout``."""
        self.abort_all()
        stuck = []
        for w in list(self._workers):
            if not w.join(timeout):
                stuck.append(w.name)
        for t in self._threads:
            t.join(timeout)
            if t.is_alive():
                stuck.append(t.name)
        self._threads = [t for t in self._threads if t.is_alive()]
        return stuck

    def start_thread(self, fn: Callable[[], None], name: str) -> threading.Thread:
        """A bare thread for work that must wait for nothing (the emergency stop): no queue,
        no signals, so a busy or stuck worker cannot delay it."""
        self._threads = [t for t in self._threads if t.is_alive()]
        t = threading.Thread(target=fn, name=f"gui-{name}", daemon=True)
        self._threads.append(t)
        t.start()
        return t
