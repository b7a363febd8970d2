"""`uavjam figures --out DIR`: run (or resume) the figure sweep, draw Figures 2-10 with a CSV
beside each, and optionally write the report.

    uavjam figures --out docs/figures --report docs/RESULTS.md --workers 2
    uavjam figures --out /tmp/figs --config small --no-run   # draw from existing results
    uavjam figures --only fleet --out docs/figures --report docs/RESULTS.md --workers 2

`--only GROUP` runs and draws only that group's points and figures, and with `--report`
rewrites only that group's own section of an existing report (report.SECTIONS).
"""
from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from .. import figures, report, sweep
from ..outpath import check_output_dir, check_output_file
from .sweep import DEFAULT_OUT_ROOT, add_run_arguments, only_groups, run_from_args


def _command_line(args: argparse.Namespace) -> str:
    parts = ["uavjam", "figures", "--config", str(args.config), "--out", str(args.out)]
    if args.report:
        parts += ["--report", str(args.report)]
    if args.sweep_out:
        parts += ["--sweep-out", str(args.sweep_out)]
    if args.workers is not None:
        parts += ["--workers", str(args.workers)]
    if args.scheduler:
        parts += ["--scheduler", args.scheduler]
    if args.only:
        parts += ["--only", args.only]
    return " ".join(shlex.quote(p) for p in parts)


def _main(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    out = check_output_dir(args.out, "--out")
    if args.report is not None:
        check_output_file(args.report, "--report")
    failed = 0
    spec = sweep.load_sweep(args.config)
    only = only_groups(spec, args.only)
    if args.report is not None and only is not None:
        report.check_sections(only)
    if args.run:
        res = run_from_args(args)
        sweep_dir = res.out
        failed = len(res.failed)
    else:
        sweep_dir = (Path(args.sweep_out) if args.sweep_out is not None
                     else DEFAULT_OUT_ROOT / spec.name)
    t1 = time.perf_counter()
    done, skipped = figures.draw_all(sweep_dir, out, only)
    if only is not None:  # the other figures are not this run's: neither drawn nor "skipped"
        skipped = []
    for f in done:
        sys.stderr.write(f"  {f.png}  ({f.rows} data rows in {f.csv.name})\n")
    if skipped:
        sys.stderr.write(f"not drawn (no data for them in {sweep_dir}): {', '.join(skipped)}\n")
    if args.report and only is not None:
        report.update_sections(sweep_dir, done, args.report, only)
        sys.stderr.write(f"report {args.report}: the sections of {', '.join(only)} rewritten\n")
    elif args.report:
        claims = report.write_report(sweep_dir, done, args.report, command=_command_line(args),
                                     figures_wall_s=0.0, total_wall_s=0.0, skipped=skipped)
        # Second pass only to put the measured wall times in the text (numbers unchanged).
        t3 = time.perf_counter()
        report.write_report(sweep_dir, done, args.report, command=_command_line(args),
                            figures_wall_s=t3 - t1, total_wall_s=t3 - t0, skipped=skipped)
        verdicts = {}
        for c in claims:
            verdicts[c.verdict] = verdicts.get(c.verdict, 0) + 1
        sys.stderr.write(f"report {args.report}: "
                         + ", ".join(f"{n} {v}" for v, n in verdicts.items())
                         + "\n")
    if failed:
        sys.stderr.write(f"warning: {failed} sweep points failed (listed in the report and in "
                         f"{sweep_dir / 'rows.csv'}); the figures leave them out\n")
    sys.stderr.write(f"figures: {len(done)} drawn in {out} ({time.perf_counter() - t0:.1f} s in "
                     "all)\n")
    return 0


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", help="directory for the PNG and "
                        "CSV files")
    parser.add_argument("--report", metavar="FILE.md", default=None,
                        help="also write the results report (e.g. docs/RESULTS.md)")
    parser.add_argument("--config", default="paper",
                        help="sweep YAML file or a name in config/sweeps/ (default: paper)")
    parser.add_argument("--no-run", dest="run", action="store_false",
                        help="do not run the sweep: draw from the results already in --sweep-out")
    add_run_arguments(parser)
    parser.set_defaults(func=_main)
