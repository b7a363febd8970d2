"""`uavjam sweep CONFIG`: run (or resume) a grid of scenarios and objectives.

    uavjam sweep config/sweeps/paper.yaml                  # process pool, all cores
    uavjam sweep small --workers 1 --out out/sweeps/small  # serially
    uavjam sweep paper --scheduler tcp://127.0.0.1:8786    # on a Dask cluster

Each point writes `OUT/plans/<key>.plan.json` and a row of `OUT/rows.csv`; results are
cached per point, so a rerun computes only what is missing or whose inputs changed.
"""
from __future__ import annotations

import argparse
import dataclasses
import re
import sys
from pathlib import Path

from .. import sweep
from ..errors import UsageError
from ..outpath import claimed, writing

DEFAULT_OUT_ROOT = Path("out") / "sweeps"
_SCHED = re.compile(r"^(tcp|tls|inproc|ucx)://[^\s/:]+(:\d{1,5})?/?$")


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by `uavjam sweep` and `uavjam figures` (which runs the sweep first)."""
    parser.add_argument("--sweep-out", "--results", dest="sweep_out", metavar="DIR", default=None,
                        help=f"sweep results directory (default {DEFAULT_OUT_ROOT}/<name>)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="processes of the local pool (1 = serial in this process; "
                             "default: every core)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="run on this Dask distributed scheduler instead of a local pool")
    parser.add_argument("--recompute", action="store_true",
                        help="ignore the cache and compute every point again")
    parser.add_argument("--no-progress", dest="progress", action="store_false",
                        help="no progress bar on stderr")
    parser.add_argument("--only", default=None, metavar="GROUP[,GROUP]",
                        help="only these groups of the sweep file: their points are run (the "
                             "cache holds the others; rows.csv then has only these groups)")


def only_groups(spec, only: str | None) -> list[str] | None:
    """The group names of --only (each one of the sweep's), or None for every group."""
    if only is None:
        return None
    names = [n.strip() for n in only.split(",") if n.strip()]
    known = [g.name for g in spec.groups]
    for n in names:
        if n not in known:
            raise UsageError(f"--only: {n!r} is not a group of sweep {spec.name} (groups: "
                             f"{', '.join(known)})")
    if not names:
        raise UsageError("--only: give one or more group names, separated by commas")
    return names


def restrict(spec, only: str | None):
    """The sweep with only the groups of --only (the spec itself without it)."""
    names = only_groups(spec, only)
    if names is None:
        return spec
    return dataclasses.replace(spec, groups=tuple(g for g in spec.groups if g.name in names))


def check_run_arguments(args: argparse.Namespace) -> None:
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers: must be >= 1, got {args.workers}")
    if args.scheduler is not None:
        if not _SCHED.match(args.scheduler):
            raise UsageError("--scheduler: must look like tcp://HOST:PORT, got "
                             f"{args.scheduler!r}")
        if args.workers is not None:
            raise UsageError("--workers and --scheduler exclude each other (the cluster has its "
                             "workers)")


def run_from_args(args: argparse.Namespace):
    check_run_arguments(args)
    spec = restrict(sweep.load_sweep(args.config), args.only)
    if args.sweep_out is None:  # the default place is ours to create, every level of it
        DEFAULT_OUT_ROOT.mkdir(parents=True, exist_ok=True)
    with claimed(args.sweep_out if args.sweep_out is not None
                 else DEFAULT_OUT_ROOT / spec.name, "--sweep-out") as out:
        res = _run_sweep(sweep, spec, out, args)
    n_inf = sum(1 for r in res.rows if r["status"] == "infeasible")
    _log(f"sweep {spec.name}: {len(res.computed)} computed, {len(res.cached)} from cache, "
        f"{len(res.failed)} failed, {n_inf} infeasible by their inputs; "
        f"{res.wall_s:.1f} s wall ({res.backend}); rows in {out / 'rows.csv'}")
    return res


def _log(msg: str) -> None:
    sys.stderr.write(msg + "\n")


def _run_sweep(sweep, spec, out: Path, args: argparse.Namespace):
    try:
        return sweep.run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                               progress=args.progress, recompute=args.recompute, log=_log)
    except OSError as e:
        if args.scheduler is not None:
            raise UsageError(f"--scheduler: cannot reach {args.scheduler}: {e}") from None
        with writing(out, "--sweep-out"):  # a write that failed (disk full, folder removed)
            raise


def _main(args: argparse.Namespace) -> int:
    res = run_from_args(args)
    return 1 if res.failed else 0


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="sweep YAML file, or a name in config/sweeps/ (paper, "
                        "small)")
    add_run_arguments(parser)
    parser.add_argument("--out", dest="sweep_out", metavar="DIR", default=argparse.SUPPRESS,
                        help="same as --sweep-out")
    parser.set_defaults(func=_main)
