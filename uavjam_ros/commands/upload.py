"""`uavjam upload PLAN.json --url udpout:127.0.0.1:14550`: upload the mission with the MAVLink 2
mission protocol, read it back and compare item by item. Exit status 0 only when the
read-back matches, 1 when the transfer failed (the partial mission is cleared unless
--keep-partial), 2 for bad input (including a URL that reaches no autopilot).

A fleet plan (`uavjam.plan/2`) takes `--connect ID=URL` once per vehicle (the syntax of
`uavjam fly`) and uploads each vehicle's mission to its autopilot, one after the other; exit
status 0 only when every read-back matches."""
from __future__ import annotations

import argparse
import json
import sys

from ..errors import LinkError, NoAutopilot, SigningError, TransferError, UsageError
from ..mavlink.cliargs import add_mission_args, describe, load_fleet_missions
from ..mavlink.fleet import parse_connects
from ..mavlink.mission_protocol import UploadReport, upload_and_verify
from ..mavlink.transport import Signing, Timeouts, parse_url


def register(parser: argparse.ArgumentParser) -> None:
    add_mission_args(parser)
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--url", help="udpout:HOST:PORT, udpin:HOST:PORT or tcp:HOST:PORT")
    where.add_argument("--connect", action="append", metavar="ID=URL",
                       help="a fleet plan: each vehicle's autopilot, once per vehicle id")
    sig = parser.add_mutually_exclusive_group()
    sig.add_argument("--signing-key-file", metavar="FILE",
                     help="MAVLink 2 signing: 32-byte key (raw or 64 hex digits); unsigned "
                          "packets are refused")
    sig.add_argument("--signing-passphrase", metavar="TEXT",
                     help="MAVLink 2 signing with key = sha256(passphrase)")
    parser.add_argument("--keep-partial", action="store_true",
                        help="do not clear the vehicle's mission after a failed upload")
    parser.add_argument("--timeout-s", type=float, default=1.5,
                        help="mission protocol response timeout (default 1.5 s, the "
                             "specification's)")
    parser.add_argument("--retries", type=int, default=5, help="retries per step (default 5)")
    parser.add_argument("--heartbeat-timeout-s", type=float, default=5.0,
                        help="how long to wait for the autopilot's first heartbeat (default 5 s)")
    parser.add_argument("--target-system", type=int,
                        help="autopilot system id (default: first heard)")
    parser.add_argument("--target-component", type=int, help="autopilot component id")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        timeouts = Timeouts(response_s=args.timeout_s, retries=args.retries,
                            heartbeat_s=args.heartbeat_timeout_s)
        urls = parse_connects(args.connect) if args.connect else {"": args.url}
        for url in urls.values():
            parse_url(url)  # bad URL: fail before reading anything else
        signing = None
        if args.signing_key_file:
            signing = Signing.from_key_file(args.signing_key_file)
        elif args.signing_passphrase is not None:
            signing = Signing.from_passphrase(args.signing_passphrase)
    except (LinkError, SigningError) as e:
        raise UsageError(str(e)) from None
    plan, missions = load_fleet_missions(args)
    ids = plan.scenario.vehicle_ids
    if plan.k > 1 or "" not in urls:
        return run_fleet(args, ids, missions, urls, signing, timeouts)
    rep = upload_one(args, urls[""], missions[0][1], signing, timeouts)
    mission = missions[0][1]
    if args.json:
        print(json.dumps({**rep.to_dict(), "mission": mission.report()}))
    elif rep.success:
        print(describe(mission))
        print(f"{rep.message} at {rep.url} in {rep.duration_s:.3f} s "
              f"(upload {rep.upload_s:.3f} s, read-back {rep.verify_s:.3f} s)")
    if not rep.success:
        sys.stderr.write(f"uavjam upload: {rep.message}\n")
        return 1
    return 0


def upload_one(args: argparse.Namespace, url: str, mission, signing, timeouts) -> UploadReport:
    try:
        return upload_and_verify(
            url, mission.items, autopilot=mission.options.autopilot, signing=signing,
            timeouts=timeouts, clear_on_failure=not args.keep_partial,
            target_system=args.target_system, target_component=args.target_component)
    except NoAutopilot as e:  # a URL that reaches nobody: exit status 2, as it always was
        raise UsageError(str(e)) from None
    except TransferError as e:  # before any upload began (e.g. signing refused)
        return UploadReport(url, False, str(e), len(mission.items), 0.0, error_kind=e.kind)


def run_fleet(args: argparse.Namespace, ids, missions, urls, signing, timeouts) -> int:
    """Each vehicle's mission to its own autopilot (--connect ID=URL for every id)."""
    if "" in urls or sorted(urls) != sorted(ids):
        raise UsageError(f"connect: the plan's vehicles are {', '.join(ids)}: give "
                         "--connect ID=URL for each")
    if args.target_system is not None:
        raise UsageError("target-system: one per autopilot is taken from its heartbeat in a "
                         "fleet upload")
    reports = {vid: upload_one(args, urls[vid], m, signing, timeouts)
               for vid, (_, m) in zip(ids, missions)}
    if args.json:
        print(json.dumps({"vehicles": [{"id": vid, **r.to_dict(), "mission": m.report()}
                                       for (vid, r), (_, m) in zip(reports.items(), missions)]}))
    for (vid, r), (_, m) in zip(reports.items(), missions):
        if r.success and not args.json:
            print(f"{vid}: {describe(m)}")
            print(f"{vid}: {r.message} at {r.url} in {r.duration_s:.3f} s")
        elif not r.success:
            sys.stderr.write(f"uavjam upload: {vid}: {r.message}\n")
    return 0 if all(r.success for r in reports.values()) else 1
