"""``brdflab scan``: measure a plan into a session folder on a rig, with progress and ETA.

The work is :func:`app.scan_runner.open_scan` (shared with the GUI); this module drives the
generator and talks to the terminal. Ctrl-C pauses: the generator is closed (the session is
marked ``paused``; the journal keeps every finished arm angle), the rig stops, and the
command says how to go on; the exit status is then 130. A device error (a move that times
out, a lost link, a drive alarm) ends the scan the same way: the rig is sent stop, the
command says so and how to resume, and the error is the last line (exit status 2). Any other
error mid-scan also stops the rig and says so.
"""

from __future__ import annotations

import math
import shlex
import time
from pathlib import Path

from core.acquisition.scan import Binned, Moved
from core.errors import ConfigError
from core.grid import parse_grid
from core.progress import Progress
from core.reconstruction.reconstruct import CORPUS_METHODS
from devices.config import SIMULATED_RIGS, is_simulated
from devices.errors import DeviceError

from ..rig_link import stop_note
from ..scan_estimate import MIN_SAMPLES
from ..scan_runner import AUTO_EXPOSURES, LADDER, open_scan
from .cmd_reconstruct import default_method


def register(sub):
    p = sub.add_parser(
        "scan",
        help="measure a plan into a session folder on a rig",
        description="Calibrate the rig (sphere, arm zero and tilt, white reference; or reuse "
        "--calibration), plan the arm angles for a sampling plan, then move, bracket, merge "
        "and bin one arm angle at a time into a session folder. "
        "Ctrl-C pauses; --resume goes on from the session's journal.",
    )
    add_rig_argument(p)
    p.add_argument(
        "--plan", help="plan name or .npz path; 'dense' is built in (not needed with --resume)"
    )
    p.add_argument("--session", required=True, metavar="DIR", help="session folder")
    p.add_argument(
        "--material",
        metavar="F",
        help="simulated camera's sample: MERL .binary "
        "or an analytic spec such as 'ggx(roughness=0.2,fresnel=gold)'",
    )
    p.add_argument("--resume", action="store_true", help="go on with an unfinished session")
    p.add_argument("--plans", metavar="DIR", help="plan folder")
    p.add_argument("--grid", help="grid of the built-in dense plan, e.g. 16x16x32")
    p.add_argument(
        "--min-samples",
        type=int,
        default=MIN_SAMPLES,
        help=f"samples per bin to plan for ({MIN_SAMPLES})",
    )
    p.add_argument(
        "--min-gain",
        type=int,
        default=1,
        metavar="N",
        help="stop planning arm angles once the next one adds fewer than N needed "
        "bin-samples (saves time on sparse plans, leaves a few bins short; default 1: none)",
    )
    p.add_argument(
        "--exposures",
        metavar="auto|ladder|T1,T2,...",
        help="the bracket: 'ladder' (the rig's; the default of a new session), 'auto' (meter "
        "every arm angle) or exposure times in seconds; a resumed session keeps its own",
    )
    p.add_argument(
        "--calibration",
        metavar="CAL.json|SESSION",
        help="reuse this rig calibration (brdflab calibrate --out, or another session of the "
        "same rig) instead of calibrating before the scan",
    )
    add_instant_argument(p)
    p.set_defaults(func=run)
    return p


def add_rig_argument(p) -> None:
    """``--rig`` as ``scan`` and ``calibrate`` take it."""
    p.add_argument(
        "--rig",
        default="sim",
        help="rig file, or a shipped simulated rig: sim, sim-small, sim-light (simulators "
        "in-process)",
    )


def add_instant_argument(p) -> None:
    """``--instant``: the simulators on a fake clock (see :func:`instant_clock`)."""
    p.add_argument(
        "--instant",
        action="store_true",
        help="simulated rig: motion takes no wall time (simulators on a fake clock)",
    )


def instant_clock(args):
    """A :class:`devices.clock.FakeClock` with ``--instant``, else None (the real clock).

    Only a simulated rig (``--rig sim``, ``sim-small``) may have it: its simulators run
    in-process on the same fake clock.
    Real drives (or ``brdflab sim`` servers) move in wall time, so drivers on a fake clock
    would time out a move after a second; that is refused here.
    """
    if not args.instant:
        return None
    if not is_simulated(args.rig):
        raise ConfigError(
            f"--instant is for the simulated rigs (--rig {', '.join(SIMULATED_RIGS)}) only: "
            f"rig {args.rig} moves in real time, and its drivers would time out; "
            "leave --instant out"
        )
    from devices.clock import FakeClock

    return FakeClock()


def resume_command(args) -> str:
    """The command line that goes on with this scan."""
    parts = ["brdflab", "scan", "--rig", str(args.rig), "--session", str(args.session)]
    if args.plans:
        parts += ["--plans", str(args.plans)]
    if args.instant:
        parts.append("--instant")
    return shlex.join([*parts, "--resume"])


def run(args, out) -> dict:
    clock = instant_clock(args)

    def log(line: str) -> None:
        # Setup steps go to stderr: with --json, stdout holds the summary only.
        print(line, file=out.err)

    started = time.monotonic()
    step_started: dict[str, float] = {}

    def progress(what: str, done: int, total: int) -> None:
        out.progress(done, total, what, started=step_started.setdefault(what, time.monotonic()))

    try:
        run_ = _open(args, clock, log, progress)
    except KeyboardInterrupt:
        # During setup (the white reference): a session folder may exist; say how to go on.
        if (Path(args.session) / "session.json").is_file():
            _say_paused(args, out, "before the first arm angle")
        elif not args.resume:
            print(
                "\nbrdflab: scan stopped while setting up (calibrating or planning), before "
                "the session was created; nothing was measured: run the same command again",
                file=out.err,
            )
        raise
    with run_:
        s = run_.session
        total = run_.total
        what = "scan" if not run_.done_before else f"scan (resumed after {run_.done_before})"
        if run_.schedule is not None:
            est = run_.schedule.summary()
            out.say(
                f"session {s.folder}: plan {s.plan.name}, {total} arm angles, "
                f"{est['covered']:,} of {est['plan_bins']:,} bins covered, "
                f"estimated {est['estimated_s']:.0f} s"
                + (f"; {est['short']:,} bins short of --min-samples" if est.get("short") else "")
            )
        else:
            out.say(f"session {s.folder}: resuming, {run_.done_before} of {total} angles done")
        measured_here = 0
        angle = None
        run_started = time.monotonic()
        try:
            for ev in run_:
                if isinstance(ev, Moved):
                    angle = ev.actual_deg
                elif isinstance(ev, Binned):
                    measured_here += 1
                elif isinstance(ev, Progress):
                    # The ETA counts this run's angles only: the skipped ones took no time.
                    out.progress(
                        ev.done - run_.done_before,
                        ev.total - run_.done_before,
                        what if angle is None else f"{what} (arm {angle:.1f}°)",
                        started=run_started,
                    )
        except BaseException as err:
            run_.close()  # before the message: the session is "paused" on disk when it shows
            print(file=out.err)  # off the progress line
            say_stopped(out, run_.stopped)
            if isinstance(err, KeyboardInterrupt | DeviceError):  # resuming goes on from here
                why = "" if isinstance(err, KeyboardInterrupt) else "by a device failure "
                when = f"{why}after {len(s.finished())} of {total} arm angles"
                _say_paused(args, out, when, newline=False)
            raise
    summary = run_.summary()
    summary["measured_here"] = measured_here
    summary["seconds"] = round(time.monotonic() - started, 2)
    out.say(
        f"scan {summary['state']}: {summary['done']} of {summary['angles']} arm angles, "
        f"{summary.get('measured_bins', 0):,} bins measured "
        f"({summary.get('plan_bins_measured', 0):,} of the plan's {summary.get('plan_bins', 0):,}) "
        f"in {summary['seconds']:.1f} s"
    )
    method = default_method(s.plan)  # what reconstruct does without --method
    corpus = " --corpus DIR" if method in CORPUS_METHODS else ""
    out.say(
        f"  reconstruct: brdflab reconstruct {shlex.quote(str(s.folder))}{corpus} --out F.binary"
        f"  ({method}, the plan's method)"
    )
    return summary


def _open(args, clock, log, progress):
    return open_scan(
        args.rig,
        args.plan,
        args.session,
        material=args.material,
        resume=args.resume,
        plans_folder=args.plans,
        grid=parse_grid(args.grid) if args.grid else None,
        min_samples=args.min_samples,
        min_gain=args.min_gain,
        exposures=parse_exposures(args.exposures),
        calibration=args.calibration,
        clock=clock,
        log=log,
        progress=progress,
    )


def parse_exposures(text: str | None) -> list[float] | str | None:
    """``--exposures``: None when not given, ``"auto"``, ``"ladder"``, or the listed seconds."""
    if text is None:
        return None
    value = text.strip().lower()
    if value in (AUTO_EXPOSURES, LADDER):
        return value
    try:
        times = [float(t) for t in value.split(",") if t.strip()]
    except ValueError:
        raise ConfigError(
            f"--exposures: expected auto, ladder or seconds such as 0.001,0.01,0.1; got {text!r}"
        ) from None
    if not times or not all(math.isfinite(t) and t > 0 for t in times):
        raise ConfigError(f"--exposures: exposure times must be positive seconds, got {text!r}")
    return times


def say_stopped(out, report) -> None:
    """Say on stderr what stopping the rig did (:func:`app.rig_link.stop_note`)."""
    note = stop_note(report or {})
    if note:
        print(f"brdflab: {note}", file=out.err)


def _say_paused(args, out, when: str, *, newline: bool = True) -> None:
    lead = "\n" if newline else ""
    print(
        f"{lead}brdflab: scan paused {when}; resume with:\n  {resume_command(args)}", file=out.err
    )
    out.err.flush()
