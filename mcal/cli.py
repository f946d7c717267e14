"""The ``mcal`` command line.

This is the one place that turns :class:`~mcal.errors.McalError` into a one-line message and
exit status 1 (the traceback only with ``--debug``).
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import functools
import importlib
import os
import signal
import sys
import threading

from . import interrupts, runtime
from ._version import __version__
from .commands import common
from .errors import McalError
from .interrupts import Terminated


def _command(name: str):
    """The module of one command (:mod:`mcal.commands`), loaded when it is the one given."""
    return importlib.import_module(f"mcal.commands.{name}")


REPLACE_HELP = (
    "write into DIR even if it holds another command's results (they are removed); without "
    "it such a folder is refused before any work"
)
SCHEDULER_HELP = (
    "run on the Dask scheduler at ADDRESS (tcp://host:8786; implies compute.backend: dask; "
    "needs mcal[dask])"
)


def build_parser() -> argparse.ArgumentParser:
    """The ``mcal`` argument parser (all subcommands)."""
    p = argparse.ArgumentParser(
        prog="mcal",
        description="Uncertainty of accelerometer multi-position calibration on tilted turntables.",
    )
    p.add_argument("--version", action="version", version=f"mcal {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    p.add_argument(
        "-q", "--quiet", action="store_true", help="no progress bars (they show only on a terminal)"
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_run, _checks, _bench, _infer, _calibrate, _design, _history):
        add(sub)
    return p


def _run(sub) -> None:
    """The parser of ``mcal run``: a campaign."""
    r = sub.add_parser("run", help="run a campaign: summary.json, samples.parquet, report.pdf")
    r.add_argument("config", help="campaign YAML file")
    r.add_argument(
        "-o", "--output", metavar="DIR", help="output folder (default: output.dir, reports/NAME)"
    )
    r.add_argument("--replace", action="store_true", help=REPLACE_HELP)
    r.add_argument("--samples", type=int, metavar="N", help="override monte_carlo.samples")
    r.add_argument("--seed", type=int, metavar="S", help="override seed")
    r.add_argument("--no-report", action="store_true", help="do not build report.pdf")
    r.add_argument("--scheduler", metavar="ADDRESS", help=SCHEDULER_HELP)
    r.add_argument(
        "--no-samples",
        action="store_true",
        help="keep no per-sample table (output.samples: false; no samples.parquet)",
    )
    r.set_defaults(command="run")


def _checks(sub) -> None:
    """The parser of ``mcal validate``, ``mcal schemes`` and ``mcal reproduce``."""
    v = sub.add_parser("validate", help="check a config and print it resolved")
    v.add_argument("config")
    v.set_defaults(command="validate")

    s = sub.add_parser("schemes", help="list the named schemes with their positions")
    s.add_argument(
        "--terms",
        metavar="K2,K3,...",
        help="instead of the positions, what each scheme identifies of these IEEE 1293 terms "
        "(K2, K3, Koq, cross_coupling) and where each goes when left out of the fit",
    )
    s.set_defaults(command="schemes")

    rp = sub.add_parser("reproduce", help="reproduce the seed paper's Table 1")
    rp.add_argument("paper", choices=["xu2019"])
    rp.add_argument("-o", "--output", metavar="DIR", help="also write DIR/report.pdf")
    rp.add_argument("--replace", action="store_true", help=REPLACE_HELP)
    rp.set_defaults(command="reproduce")


def _bench(sub) -> None:
    """The parser of ``mcal bench``: the engine against a naive loop and the RNG bound."""
    b = sub.add_parser("bench", help="engine speed against a naive loop and the RNG bound")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.add_argument(
        "--full",
        action="store_true",
        help="the complete set behind docs/performance.md (2e6 samples, 5 repeats, a 6-unit "
        "fleet; a few minutes) instead of the quick pass (5e5, 3 repeats, 2 units, one unit "
        "attributed serially only)",
    )
    b.add_argument("--samples", type=int, help="engine calibrations (5e5; --full 2e6)")
    b.add_argument(
        "--naive-samples", type=int, help="naive-loop calibrations (5000; --full 20 000)"
    )
    b.add_argument("--no-inference", action="store_true", help="skip the inference entry")
    b.add_argument(
        "--scale",
        action="store_true",
        help="a tilt sweep and a fleet on the local backend and on a Dask LocalCluster of 1 "
        "and 2 workers (needs mcal[dask]): 4 values × 5e5 and 4 units; --full: 25 values × 1e6 "
        "and 40 units, best of 2",
    )
    b.set_defaults(command="bench")


def _infer(sub) -> None:
    """The parser of ``mcal infer``: attribution of tolerance failures."""
    inf = sub.add_parser("infer", help="attribute tolerance failures: turntable or unit")
    inf.add_argument("config", help="campaign YAML file (its inference section)")
    inf.add_argument(
        "--measured",
        metavar="FILE",
        help="CSV: unit, k0_x ... E_zy in the config's unit.form",
    )
    inf.add_argument(
        "--raw",
        metavar="FILE",
        help="CSV of per-position outputs: unit, position, out_x, out_y, out_z (alone: the "
        "coefficients are fitted; with --measured: they must agree)",
    )
    inf.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        help="output folder (default: output.attribution_dir, reports/NAME-attribution)",
    )
    inf.add_argument("--replace", action="store_true", help=REPLACE_HELP)
    inf.add_argument("--no-report", action="store_true", help="do not build acceptance PDFs")
    inf.add_argument(
        "--pool-by",
        metavar="COLUMNS",
        help="pool the units that share a turntable's levelling: one tilt per group with the "
        "same values of these columns of the measured or raw file (table,session; or table, "
        "or session), each unit with its own changes; 'none' fits each unit alone (default: "
        "inference.pool_by, 'auto': by the table and session columns the file has)",
    )
    inf.add_argument("--scheduler", metavar="ADDRESS", help=SCHEDULER_HELP)
    inf.set_defaults(command="infer")


def _calibrate(sub) -> None:
    """The parser of ``mcal calibrate``: units from the station's raw outputs."""
    cal = sub.add_parser(
        "calibrate",
        help="calibrate units from the station's raw outputs: coefficients with uncertainty, "
        "checks, decision, certificates",
    )
    cal.add_argument("config", help="campaign YAML file (scheme, noise, tolerances, decision, lab)")
    cal.add_argument(
        "--raw",
        metavar="FILE",
        required=True,
        help="CSV: unit, position, out_x, out_y, out_z [, n, std_x, std_y, std_z][, time], or a "
        "time series unit, position, t, out_x, out_y, out_z",
    )
    cal.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        help="output folder (default: output.calibration_dir, reports/NAME-calibration)",
    )
    cal.add_argument("--replace", action="store_true", help=REPLACE_HELP)
    cal.add_argument(
        "--lab",
        metavar="KEY=VALUE",
        action="append",
        help="a certificate item of the lab section (repeatable), e.g. --lab customer='ACME'",
    )
    cal.add_argument(
        "--no-attribution", action="store_true", help="do not attribute the failing units"
    )
    cal.add_argument(
        "--no-report", action="store_true", help="do not build the certificates and summary.pdf"
    )
    cal.add_argument("--scheduler", metavar="ADDRESS", help=SCHEDULER_HELP)
    cal.set_defaults(command="calibrate")


def _design(sub) -> None:
    """The parser of ``mcal design``: the levelling spec and the scheme for target risks."""
    dz = sub.add_parser(
        "design", help="how level must the table be, and which scheme, for target risks"
    )
    dz.add_argument("config", help="campaign YAML file (unit, noise, tolerances, decision)")
    dz.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        help="output folder (default: output.design_dir, reports/NAME-design)",
    )
    dz.add_argument("--replace", action="store_true", help=REPLACE_HELP)
    dz.add_argument("--schemes", metavar="A,B,...", help="schemes to compare (default: all named)")
    dz.add_argument(
        "--specs", metavar="S1,S2,...", help="levelling specs [arcsec] (default: 0 and 0.5-7200)"
    )
    dz.add_argument(
        "--producer-risk", type=float, default=0.01, metavar="P", help="target R_P (0.01)"
    )
    dz.add_argument(
        "--consumer-risk", type=float, default=0.001, metavar="P", help="target R_C (0.001)"
    )
    dz.add_argument("--samples", type=int, default=100_000, metavar="N", help="per scheme and spec")
    dz.add_argument("--no-report", action="store_true", help="do not build design.pdf")
    dz.add_argument("--scheduler", metavar="ADDRESS", help=SCHEDULER_HELP)
    dz.set_defaults(command="design")


def _history(sub) -> None:
    """The parser of ``mcal report`` and ``mcal history``."""
    rep = sub.add_parser("report", help="rebuild DIR/report.pdf from saved results")
    rep.add_argument("dir")
    rep.set_defaults(command="report")

    hi = sub.add_parser(
        "history", help="the calibration history database: import result folders, export, list"
    )
    hi.add_argument(
        "action",
        choices=["import", "export", "list", "status", "intervals", "drift"],
        help="import: append every calibrate/infer result folder under PATH (a run already "
        "stored is skipped); export: write every coefficient row as parquet (-o); list: runs "
        "and records per turntable and session; status: each turntable's tilt per session on "
        "control charts (individuals and EWMA) with their alarms; intervals: each unit "
        "family's recommended calibration interval (NCSLI RP-1 S2); drift: each coefficient's "
        "significant change between a unit's consecutive calibrations",
    )
    hi.add_argument(
        "--spec",
        type=float,
        metavar="ARCSEC",
        help="status: the turntables' levelling spec; an EWMA beyond half of it is an alarm",
    )
    hi.add_argument(
        "--baseline",
        type=int,
        default=20,
        metavar="N",
        help="status: the sessions that set each chart's centre line and σ (default the first "
        "20, ISO 7870-2's 20-25 subgroups; fewer give provisional limits)",
    )
    hi.add_argument(
        "--reference",
        metavar="SERIALS",
        help="status: reference units (comma-separated) whose coefficients are charted over "
        "their calibrations too",
    )
    hi.add_argument("path", nargs="?", default="reports", help="import: the folder to search")
    hi.add_argument(
        "--db",
        metavar="URL",
        help="the history's SQLAlchemy URL (default sqlite:///reports/history.db; a "
        "config's history.url is where mcal calibrate and mcal infer append)",
    )
    hi.add_argument(
        "--target", type=float, default=0.9, help="intervals: the reliability target (0.9)"
    )
    hi.add_argument("--p", type=float, default=0.01, help="drift: the p-value reported below")
    hi.add_argument(
        "--report",
        metavar="DIR",
        help="status: also write each turntable's charts and alarms as DIR/turntable_<id>.pdf",
    )
    hi.add_argument("-o", "--output", default="history.parquet", help="export: the file")
    hi.add_argument(
        "--table", metavar="ID", help="list, export, status: only this turntable's records"
    )
    hi.add_argument("--session", metavar="S", help="list, export: only this session's records")
    hi.set_defaults(command="history")


def _sentence(text: str) -> str:
    return (text[:1].upper() + text[1:] + ".") if text else ""


def cli_reference() -> str:
    """The command-line reference as Markdown, from the parser itself (the docs render it)."""
    with contextlib.ExitStack() as stack:
        old = os.environ.get("COLUMNS")
        os.environ["COLUMNS"] = "96"  # argparse wraps to the terminal; fix it for the docs
        stack.callback(
            lambda: os.environ.pop("COLUMNS") if old is None else os.environ.update(COLUMNS=old)
        )
        parser = build_parser()
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        help_of = {a.dest: a.help for a in sub._choices_actions}
        out = ["```text", parser.format_help().rstrip(), "```", ""]
        for name, p in sub.choices.items():
            out += [f"## `mcal {name}`", "", _sentence(help_of.get(name) or ""), ""]
            out += ["```text", p.format_help().rstrip(), "```", ""]
    return "\n".join(out)


def _on_sigterm(signum, frame) -> None:
    interrupts.record(signum)
    raise Terminated()


def _on_sigint(signum, frame) -> None:
    interrupts.record(signum)
    raise KeyboardInterrupt()


def _quiet_recorded_interrupt(unraisable, fallback=None) -> None:
    """``sys.unraisablehook`` for a command's run: an interrupt that our handlers raised
    inside a weakref callback or a finaliser (Ctrl-C during an import) is not printed as
    "Exception ignored in …": it is recorded, and :func:`mcal.interrupts.check` raises it
    again where the command reports it in one line. Anything else goes to ``fallback``
    (the previous hook).

    Parameters
    ----------
    unraisable : object
        What Python passes to the hook (``exc_value``, ``object``, …).
    fallback : callable, optional
        The hook to delegate to (default :func:`sys.__unraisablehook__`).
    """
    swallowed = isinstance(unraisable.exc_value, KeyboardInterrupt | Terminated)
    if swallowed and interrupts.pending() is not None:
        return
    (fallback or sys.__unraisablehook__)(unraisable)


@contextlib.contextmanager
def _signal_handlers():
    """SIGTERM raises :class:`Terminated` and SIGINT :class:`KeyboardInterrupt` in the main
    thread for the command's run, and both are recorded (:mod:`mcal.interrupts`); the
    previous handlers are restored after. A SIGINT that the parent set to be ignored (a
    background job of a script) stays ignored.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old_term = signal.signal(signal.SIGTERM, _on_sigterm)
    old_int = signal.getsignal(signal.SIGINT)
    if old_int is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, _on_sigint)
    old_hook = sys.unraisablehook
    sys.unraisablehook = functools.partial(_quiet_recorded_interrupt, fallback=old_hook)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
        sys.unraisablehook = old_hook


def _interrupted(e: BaseException, status: int, what: str) -> int:
    notes = getattr(e, "__notes__", None) or ["no output was written"]
    print(f"mcal: {what}; {notes[-1]}", file=sys.stderr)
    return status


def main(argv: list[str] | None = None) -> int:
    """Run the command line.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0; 1 on a :class:`~mcal.errors.McalError` (one line, the traceback
        only with ``--debug``); 130 on Ctrl-C (SIGINT); 143 on SIGTERM.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    common.QUIET = args.quiet
    interrupts.clear()
    with _signal_handlers():
        try:
            # the environment is read here and nowhere else (mcal.runtime)
            with runtime.from_environment(os.environ), runtime.owning():
                status = _command(args.command).main(args)
            late = interrupts.pending()  # a signal that arrived where Python swallowed it
            if late is not None:
                print("mcal: interrupted after the command had finished", file=sys.stderr)
                return 128 + late
            return status
        except McalError as e:
            if args.debug:
                raise
            print(f"mcal: error: {e}", file=sys.stderr)
            return 1
        except BrokenPipeError:  # e.g. `mcal schemes | head`
            sys.stderr.close()
            return 0
        except KeyboardInterrupt as e:
            return _interrupted(e, 130, "interrupted")
        except Terminated as e:
            return _interrupted(e, 143, "terminated (SIGTERM)")
        except Exception as e:
            # What an interrupt turned into inside a library (a C extension's import fails
            # with "initialization failed", a Dask call times out): still the interrupt.
            signum = interrupts.pending()
            if signum is None or args.debug:
                raise
            if signum == signal.SIGTERM:
                return _interrupted(e, 143, "terminated (SIGTERM)")
            return _interrupted(e, 130, "interrupted")
        finally:
            interrupts.clear()


def entry() -> None:
    """The console script ``mcal`` and ``python -m mcal``: :func:`main`, then exit with its
    status. After an interrupt the status is forced to 130 / 143 once the exit handlers have
    run (registered first, :func:`_exit_with` runs last of them): the interpreter's own
    shutdown would turn a KeyboardInterrupt that once passed through a library's ``PyRun_*``
    code into death by SIGINT — a status of -2 to a Python parent, seen about once in 40
    interrupts.
    """
    outcome: dict[str, int] = {}
    atexit.register(_exit_with, outcome)
    status = main()
    if status in (130, 143):
        outcome["status"] = status
    sys.exit(status)


def _exit_with(outcome: dict[str, int]) -> None:
    if "status" in outcome:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(outcome["status"])


if __name__ == "__main__":
    entry()
