"""The ``mcal`` command line.

This is the one place that turns :class:`~mcal.errors.McalError` into a one-line message and
exit status 1 (the traceback only with ``--debug``).
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import os
import signal
import sys
import threading
import time
from typing import Any

from . import interrupts, runtime
from ._version import __version__
from .errors import McalError
from .interrupts import Terminated

#: ``--quiet``: no progress bars (set once per invocation by :func:`main`).
QUIET = False


class Progress:
    """A progress bar (tqdm) on stderr, shown only on a terminal, only after ``delay``
    seconds and never with ``--quiet``; called as ``progress(done, total)`` by the engine,
    the calibration, the attribution, the design study and the report builders.
    """

    def __init__(self, label: str, delay: float = 1.0, stream=None, unit: str = "it"):
        self.label = label
        self.delay = delay
        self.started = time.monotonic()  # the delay counts from here, not from a first report
        self.stream = stream or sys.stderr
        self.unit = unit
        self.bar: Any = None  # a tqdm bar once the total is known

    def __call__(self, done: int, total: int) -> None:
        """Report that ``done`` of ``total`` items are finished (and stop here if an
        interrupt was swallowed somewhere: :mod:`mcal.interrupts`).
        """
        interrupts.check()
        if QUIET:
            return
        from tqdm import tqdm

        if self.bar is None:
            # The first report may come late (two workers finishing together): the bar shows
            # once ``delay`` seconds have passed since the command began, not since then.
            waited = time.monotonic() - self.started
            # disable=None: off when the stream is not a terminal (logs, pipes, CI).
            self.bar = tqdm(
                total=total,
                desc=self.label,
                delay=max(0.0, self.delay - waited),
                file=self.stream,
                disable=None,
                unit=self.unit,
                unit_scale=self.unit == "calibrations",
            )
        self.bar.update(done - self.bar.n)
        if done >= total:
            self.bar.close()


def _say(text: str) -> None:
    """A one-line note on stderr (leftovers of an interrupted run removed, …)."""
    print(f"mcal: {text}", file=sys.stderr)


def _claim(path, command: str, args):
    """Claim an output folder for ``command`` (:mod:`mcal.io.folder`) before any work."""
    from .io.folder import claim

    return claim(path, command, replace=getattr(args, "replace", False), say=_say)


def _cmd_run(args) -> int:
    from .config import load_config
    from .io.results import write_results
    from .workflow import run

    campaign = load_config(args.config).with_overrides(
        samples=args.samples,
        seed=args.seed,
        output_dir=args.output,
        keep_samples=False if args.no_samples else None,
    )
    with _claim(campaign.folder("run"), "run", args) as folder:
        progress = Progress(f"mcal run {campaign.name}", unit="calibrations")
        result = run(campaign, progress=progress, scheduler=args.scheduler, staging=folder.staging)
        extra = None
        if not args.no_report:
            from .report import campaign_report_writer

            extra = campaign_report_writer(result)
        outputs = write_results(result, folder, extra=extra)
    _print_run(result, outputs)
    return 0


def _print_run(result, paths) -> None:
    s = result.summary
    print(
        f"{s['name']}: {s['samples']:,} calibrations"
        + (f" × {len(s['results'])} sweep values" if s["sweep"] else "")
        + f", seed {s['seed']}, {s['run_info']['elapsed_s']:.2f} s"
    )
    for entry in s["results"]:
        pa = entry["pass_all"]
        head = f"  tilt {entry['sweep_value']:g}: " if entry["sweep_value"] is not None else "  "
        checked = any(c["checked"] for c in entry["coefficients"].values())
        if not checked:
            lim = " (no tolerances set)"
        else:
            lim = f" (limited by {pa['limiting']})" if pa["limiting"] else ""
        print(f"{head}pass rate {pa['rate']:.4f} ± {pa['se']:.4f}{lim}")
    _print_outputs(paths)


def _print_outputs(outputs) -> None:
    """What a run wrote, removed (its previous run's files) and left alone (not mcal's)."""
    print("wrote:")
    for p in outputs.written:
        print(f"  {p}")
    if outputs.removed:
        print("removed (files of the folder's previous run that this run does not write):")
        for p in outputs.removed:
            print(f"  {p}")
    if outputs.foreign:
        print("left alone (in the folder but not written by mcal):")
        for p in outputs.foreign:
            print(f"  {p}")


def _cmd_validate(args) -> int:
    from .config import load_config

    campaign = load_config(args.config)
    sys.stdout.write(campaign.resolved_yaml())
    print(
        f"# {args.config}: valid; scheme {campaign.scheme.name} with "
        f"{campaign.scheme.n_positions} positions; config SHA-256 {campaign.sha256}"
    )
    return 0


def _cmd_schemes(args) -> int:
    import numpy as np

    from .physics.schemes import SCHEMES, build_scheme

    for name, info in SCHEMES.items():
        s = build_scheme(name)
        print(f"{name}: {s.n_positions} positions — {info.description}")
        for k, (code, u) in enumerate(zip(s.codes, s.U, strict=True), 1):
            f = " ".join(f"{int(v):+d}" if v else " 0" for v in np.round(u))
            print(f"  {k:2d}  {code}  u = [{f}] g")
    return 0


def _cmd_reproduce(args) -> int:
    from .paper.reproduce import reproduce_table1
    from .paper.xu2019 import format_comparison

    with contextlib.ExitStack() as stack:
        folder = (
            stack.enter_context(_claim(args.output, "reproduce", args)) if args.output else None
        )
        rep = reproduce_table1()
        print(format_comparison(rep))
        if folder is not None:
            from .report import write_reproduction_report

            path = write_reproduction_report(rep, folder)
            print(f"wrote:\n  {path}")
    return 0


def _cmd_bench(args) -> int:
    from .bench import FULL, QUICK, format_bench, run_bench

    if args.scale:
        import json

        from .bench import SCALE_FULL, SCALE_QUICK, bench_scale

        result = bench_scale(**(SCALE_FULL if args.full else SCALE_QUICK))
        print(json.dumps(result, indent=None if args.json else 2))
        return 0
    preset = FULL if args.full else QUICK
    settings: dict[str, Any] = dict(preset)
    if args.samples:
        settings["samples"] = args.samples
    if args.naive_samples:
        settings["naive_samples"] = args.naive_samples
    res = run_bench(
        **settings,
        inference=not args.no_inference,
        progress=Progress("mcal bench", unit="stages"),
    )
    if args.json:
        import json

        print(json.dumps(res))
    else:
        print(format_bench(res))
    return 0


def _cmd_infer(args) -> int:
    from .config import load_config
    from .io.verdicts import write_inference
    from .workflow import infer

    campaign = load_config(args.config)
    if args.measured is None and args.raw is None:
        raise McalError("mcal infer needs --measured FILE, --raw FILE or both")
    with _claim(args.output or campaign.folder("infer"), "infer", args) as folder:
        result = infer(
            campaign,
            args.measured,
            args.raw,
            progress=Progress(f"mcal infer {campaign.name}", unit="units"),
            scheduler=args.scheduler,
            staging=folder.staging,
        )
        pdfs = None
        if not args.no_report:
            from .parallel import pmap
            from .report.acceptance import acceptance_pdf_task

            source = ", ".join(str(x) for x in (args.measured, args.raw) if x)
            head = result.file.model_copy(update={"units": {}})  # a report needs only its unit
            tasks = [(u, head, source) for u in result.units]
            data = pmap(
                acceptance_pdf_task,
                tasks,
                result.problem.sampler.workers,
                Progress("acceptance reports", unit="PDFs"),
            )
            pdfs = {u.verdict.serial: d for u, d in zip(result.units, data, strict=True)}
        outputs = write_inference(result, folder, pdfs)
    source = args.measured or args.raw
    print(
        f"{campaign.name}: {len(result.units)} unit(s) from {source}, "
        f"{result.file.run_info['elapsed_s']:.1f} s"
    )
    from .analysis.wording import pct

    for v in result.verdicts:
        changed = f"; changed: {', '.join(v.changed)}" if v.changed else ""
        failed = f"; failed: {', '.join(v.failed)}" if v.failed else ""
        if v.withheld:
            numbers = f"probabilities withheld: {v.withheld}"
        else:
            numbers = (
                f"P(table beyond spec) = {pct(v.p_tilt_beyond_spec)}, "
                f"P(out of tolerance) = {pct((v.p_out_of_tolerance or {}).get('any'))}"
            )
        print(f"  {v.serial}: {v.verdict}  ({numbers}{changed}{failed})")
    _print_outputs(outputs)
    return 0


def _lab_options(items: list[str] | None) -> dict:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise McalError(f"--lab {item!r}: expected key=value (e.g. --lab customer='ACME')")
        out[key.strip()] = value.strip()
    return out


def _cmd_calibrate(args) -> int:
    from .config import load_config
    from .io.calibration import write_calibration
    from .workflow import calibrate

    campaign = load_config(args.config)
    lab = _lab_options(args.lab)
    with _claim(args.output or campaign.folder("calibrate"), "calibrate", args) as folder:
        result = calibrate(
            campaign,
            args.raw,
            lab=lab,
            attribution=False if args.no_attribution else None,
            progress=Progress(f"mcal calibrate {campaign.name} (attribution)", unit="units"),
            scheduler=args.scheduler,
            fit_progress=Progress(f"mcal calibrate {campaign.name} (fit)", unit="units"),
            staging=folder.staging,
        )
        certificates = summary = None
        if not args.no_report:
            from .parallel import pmap, resolve_workers
            from .report.certificate import certificate_pdf_task, summary_pdf

            config_yaml = campaign.resolved_yaml()
            tasks = [
                (u, result.file, config_yaml, result.stations[u.serial].lines) for u in result.units
            ]
            data = pmap(
                certificate_pdf_task,
                tasks,
                resolve_workers(campaign.spec.compute.workers),
                Progress("certificates", unit="PDFs"),
            )
            certificates = {u.serial: d for u, d in zip(result.units, data, strict=True)}
            summary = summary_pdf(result)
        outputs = write_calibration(result, folder, certificates, summary)
    units = result.units
    ok = sum(u.decision.conforms for u in units)
    print(
        f"{campaign.name}: {len(units)} unit(s) from {args.raw}: {ok} meet the specification, "
        f"{len(units) - ok} do not or are conditional; {result.file.run_info['elapsed_s']:.1f} s"
    )
    for u in units:
        if u.decision.conforms and not any(c.severity == "warning" for c in u.checks):
            continue
        verdict = f"; attribution: {u.verdict.verdict}" if u.verdict else ""
        failed = f" ({', '.join(u.decision.failed)})" if u.decision.failed else ""
        print(f"  {u.serial}: {u.decision.statement}{failed}{verdict}")
        for c in u.checks:
            if c.severity == "warning":
                print(f"    warning: {c.message}")
    _print_outputs(outputs)
    return 0


def _cmd_design(args) -> int:
    import json

    from .analysis.design import DEFAULT_SPECS, design
    from .config import load_config
    from .io.atomic import atomic_outputs
    from .parallel import resolve_workers
    from .physics.schemes import SCHEMES

    campaign = load_config(args.config)
    names = [s.strip() for s in args.schemes.split(",")] if args.schemes else list(SCHEMES)
    if not args.schemes and not isinstance(campaign.spec.scheme, str):
        names.append("config")
    unknown = [n for n in names if n not in SCHEMES and n != "config"]
    if unknown:
        raise McalError(
            f"--schemes: unknown scheme {unknown[0]!r}; named schemes are {', '.join(SCHEMES)}"
            " (or 'config' for the config's own list of positions)"
        )
    for flag, v in (
        ("--producer-risk", args.producer_risk),
        ("--consumer-risk", args.consumer_risk),
    ):
        if not 0.0 < v < 1.0:
            raise McalError(f"{flag} = {v:g}: a risk target must be in (0, 1)")
    specs = DEFAULT_SPECS
    if args.specs:
        try:
            specs = tuple(float(x) for x in args.specs.split(","))
        except ValueError:
            raise McalError(
                f"--specs = {args.specs!r}: expected numbers in arcsec, comma separated"
            ) from None
        if any(x < 0 or x != x for x in specs):
            raise McalError(f"--specs = {args.specs!r}: a levelling spec must be >= 0 arcsec")
    with _claim(args.output or campaign.folder("design"), "design", args) as folder:
        t0 = time.perf_counter()
        from .compute import from_spec

        with from_spec(campaign.spec.compute, args.scheduler, folder.staging) as ex:
            result = design(
                campaign,
                names,
                specs,
                args.samples,
                args.producer_risk,
                args.consumer_risk,
                resolve_workers(campaign.spec.inference.workers),
                executor=ex if ex.backend == "dask" else None,
                progress=Progress(f"mcal design {campaign.name}", unit="schemes"),
            )
        result["name"] = campaign.name
        result["config_sha256"] = campaign.sha256
        result["elapsed_s"] = round(time.perf_counter() - t0, 3)
        pdf = None
        if not args.no_report:
            from .report.design import render_design
            from .report.pdf import pdf_bytes

            pdf = pdf_bytes(render_design(result, campaign.name, campaign.sha256))
        run_id = {"command": "design", "name": campaign.name, "config_sha256": campaign.sha256}
        with atomic_outputs(folder, run_id) as temp:
            temp("design.json").write_text(json.dumps(result, indent=2, allow_nan=False) + "\n")
            if pdf is not None:
                temp("design.pdf").write_bytes(pdf)
    print(
        f"{campaign.name}: design over {len(names)} scheme(s) × {len(specs)} levelling specs × "
        f"{args.samples:,} calibrations, {result['elapsed_s']:.1f} s"
    )
    for n, v in result["schemes"].items():
        m = v["max_spec_arcsec"]
        print(
            f"  {n}: "
            + (
                "no spec is level enough (even a level table exceeds a target: noise and "
                "unit spread)"
                if m is None
                else f"levelling spec up to ±{m:g}″"
            )
        )
    print(f"  recommended: {result['recommended'] or 'none'}")
    _print_outputs(temp)
    return 0


def _cmd_report(args) -> int:
    from .io.results import read_results
    from .report import rebuild_campaign_report

    read_results(args.dir)  # a folder without saved results: one line before the claim
    with _claim(args.dir, "report", args) as folder:
        path = rebuild_campaign_report(folder)
    print(f"wrote:\n  {path}")
    return 0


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
    r.set_defaults(func=_cmd_run)

    v = sub.add_parser("validate", help="check a config and print it resolved")
    v.add_argument("config")
    v.set_defaults(func=_cmd_validate)

    s = sub.add_parser("schemes", help="list the named schemes with their positions")
    s.set_defaults(func=_cmd_schemes)

    rp = sub.add_parser("reproduce", help="reproduce the seed paper's Table 1")
    rp.add_argument("paper", choices=["xu2019"])
    rp.add_argument("-o", "--output", metavar="DIR", help="also write DIR/report.pdf")
    rp.add_argument("--replace", action="store_true", help=REPLACE_HELP)
    rp.set_defaults(func=_cmd_reproduce)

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
    b.set_defaults(func=_cmd_bench)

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
    inf.add_argument("--scheduler", metavar="ADDRESS", help=SCHEDULER_HELP)
    inf.set_defaults(func=_cmd_infer)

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
    cal.set_defaults(func=_cmd_calibrate)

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
    dz.set_defaults(func=_cmd_design)

    rep = sub.add_parser("report", help="rebuild DIR/report.pdf from saved results")
    rep.add_argument("dir")
    rep.set_defaults(func=_cmd_report)
    return p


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
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)


def _interrupted(e: BaseException, status: int, what: str) -> int:
    notes = getattr(e, "__notes__", None) or ["no output was written"]
    print(f"mcal: {what}; {notes[-1]}", file=sys.stderr)
    return status


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status: 0, 1 on a :class:`McalError` (one line,
    the traceback only with ``--debug``), 130 on Ctrl-C (SIGINT), 143 on SIGTERM.
    """
    global QUIET
    parser = build_parser()
    args = parser.parse_args(argv)
    QUIET = args.quiet
    interrupts.clear()
    with _signal_handlers():
        try:
            # the environment is read here and nowhere else (mcal.runtime)
            with runtime.from_environment(os.environ), runtime.owning():
                status = args.func(args)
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
