"""``brdflab device ROLE status|home|move --to X|reset --rig RIG.toml|sim``: drive one axis.

A command that moves the axis (``home``, ``move``) sends it stop on every way out that is not
a finished move — an error (a timeout, a lost link, an alarm), Ctrl-C — and says so before
the error line. ``reset`` writes the drive's alarm-reset command (a Modbus turntable's
``map.commands.reset``) and fails if the alarm is still set after it.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from dataclasses import asdict

from core.errors import ConfigError
from devices.errors import SoftLimitError

from ..rig_link import reset_alarm, stop_axes, stop_note

ACTIONS = ("status", "home", "move", "reset")


def register(sub):
    p = sub.add_parser("device", help="read, move or reset one axis of a rig (turntable, stage)")
    p.add_argument("role", choices=("turntable", "stage"), help="which axis")
    p.add_argument(
        "action",
        choices=ACTIONS,
        help="what to do: read the status, home, move --to X, or reset a drive alarm",
    )
    p.add_argument("--to", type=float, default=None, help="target of move (degrees or mm)")
    p.add_argument(
        "--rig",
        default="sim",
        help="rig file, or a shipped simulated rig: sim, sim-small, sim-light (simulators "
        "in-process)",
    )
    p.add_argument("--timeout", type=float, default=None, help="seconds a move or home may take")
    p.set_defaults(func=run)
    return p


@contextlib.contextmanager
def open_rig(rig_arg: str) -> Iterator:
    """The rig config; for a simulated rig the simulators run in-process on free ports meanwhile."""
    from devices.config import is_simulated, load_rig

    rig = load_rig(rig_arg)
    if not is_simulated(rig_arg):
        yield rig
        return
    from devices.sim.rig import simulated

    with simulated(rig) as rig:
        yield rig


def run(args, out) -> dict:
    if args.action == "move" and args.to is None:
        raise ConfigError("move: --to is required")
    if args.action != "move" and args.to is not None:
        raise ConfigError(f"{args.action}: --to only goes with move")
    # The drivers turn every pymodbus failure into one clear error; its own log is noise here.
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
    extra: dict = {}
    with open_rig(args.rig) as rig:
        axis = rig.build(args.role)
        if args.action == "reset" and not hasattr(axis, "reset_alarm"):  # before connecting
            raise ConfigError(
                f"reset: the {args.role}'s driver ({rig.roles[args.role].driver}) has no "
                "alarm reset; clear the fault on the device"
            )
        axis.connect()
        try:
            if args.action == "status":
                st = axis.status()
            elif args.action == "reset":
                st, cleared = reset_alarm(axis, args.role)
                extra["alarm_reset"] = cleared
            elif args.action == "home":
                st = _stopping(axis, args.role, out, lambda: axis.home(timeout=args.timeout))
            else:
                st = _stopping(
                    axis, args.role, out, lambda: axis.move_to(args.to, timeout=args.timeout)
                )
        finally:
            axis.close()
    result = {
        "role": args.role,
        "driver": rig.roles[args.role].driver,
        "units": axis.units,
        **asdict(st),
        **extra,
    }
    flags = [n for n in ("moving", "in_position", "homed", "alarm") if result[n]]
    if "alarm_reset" in extra:
        before = extra["alarm_reset"]
        out.say(
            f"{args.role}: " + ("no alarm was set" if before is None else f"alarm {before} reset")
        )
    out.say(f"{args.role}: {st.position:g} {axis.units}  ({', '.join(flags) or 'idle'})")
    if st.alarm:
        out.say(f"  alarm code {st.alarm_code}")
    return result


def _stopping(axis, role: str, out, action):
    """Run a move or homing; on any way out but its end (an error, Ctrl-C) stop the axis
    and say so on stderr before the error goes on."""
    try:
        return action()
    except BaseException as err:
        if not isinstance(err, SoftLimitError):  # refused before anything moved
            report = stop_axes({role: axis})
            lead = "\n" if isinstance(err, KeyboardInterrupt) else ""  # off the ^C
            print(f"{lead}brdflab: {stop_note(report)}", file=out.err)
        raise
