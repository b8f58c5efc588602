"""``rcbht``: encode, plot and benchmark trials (more subcommands join as they are built)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .taxonomy.config import PROFILES

VERBOSE = False


def _warn(w) -> None:
    if getattr(w, "severity", "warning") != "info" or VERBOSE:
        print(f"{getattr(w, 'severity', 'warning')}: {w}", file=sys.stderr)


def _load(path: str, outcome: str | None = None):
    from .trials import load_trial

    trial = load_trial(path, outcome=outcome)
    for w in trial.warnings:
        _warn(w)
    return trial


def cmd_encode(args: argparse.Namespace) -> int:
    from .reference_format import write_reference
    from .serialize import encoding_dict
    from .taxonomy import encode

    trial = _load(args.trial)
    enc = encode(trial.t, trial.wrench, trial.states(), profile=args.profile)
    out = Path(args.out)
    if args.format == "reference":
        files = write_reference(enc, out)
        print(f"{trial.id}: wrote {len(files)} files under {out}")
    else:
        out.mkdir(parents=True, exist_ok=True)
        path = out / "encoding.json"
        path.write_text(json.dumps(encoding_dict(enc, trial.id), indent=1))
        print(f"{trial.id}: wrote {path}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from .plots import plot_trial

    trial = _load(args.trial)
    path = plot_trial(trial, args.output, profile=args.profile)
    print(f"{trial.id}: wrote {path}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench

    result = run_bench(args.datasets, profile=args.profile, limit=args.limit,
                       repeat=args.repeat, progress=not args.quiet)
    print(json.dumps(result, indent=1))
    return 0 if result["online_equals_offline"] else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rcbht",
        description="RCBHT force/torque taxonomy and failure monitor for snap assemblies.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-v", "--verbose", action="store_true",
                   help="also print informational notes about the input files")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def profile_arg(sp, default="online"):
        sp.add_argument("--profile", choices=PROFILES, default=default,
                        help="gradient-threshold profile: 'reference' reproduces the original "
                             "(moment scale chosen from the whole trial), 'online' is causal "
                             f"(default: {default})")

    e = sub.add_parser("encode", help="encode a trial folder into the taxonomy layers",
                       description="Encode a trial folder (R_Torques.dat + R_State.dat) into "
                       "primitives, motion composites, low- and high-level behaviours.")
    e.add_argument("trial", help="trial folder")
    e.add_argument("--format", choices=("reference", "json"), default="reference",
                   help="'reference': the original tool's Segments/Composites/llBehaviors/"
                        "hlBehaviors text files (diff them against it); 'json': one "
                        "encoding.json, schema rcbht.encoding/1 (docs/json_schema.md)")
    e.add_argument("--out", required=True, help="output folder (created)")
    profile_arg(e, "reference")
    e.set_defaults(func=cmd_encode)

    pl = sub.add_parser("plot", help="draw the layers of a trial (thesis Fig. A.5 view)",
                        description="One panel per axis: signal, primitive line fits, MC labels "
                        "above, LLB labels below, state bands and the HLB result per state.")
    pl.add_argument("trial", help="trial folder")
    pl.add_argument("-o", "--output", required=True, help="PNG file to write")
    profile_arg(pl, "reference")
    pl.set_defaults(func=cmd_plot)

    b = sub.add_parser("bench", help="benchmark offline and streaming encoding, check they agree",
                       description="Encode every trial offline (whole-trial blocks) and again "
                       "sample by sample through the streaming encoder; print JSON with "
                       "samples/s offline, µs per 6-axis sample online (median, p99), the "
                       "trial count and whether online == offline held on every trial.")
    b.add_argument("datasets", nargs="+", help="dataset or trial folders")
    profile_arg(b)
    b.add_argument("--limit", type=int, default=None, help="at most this many trials")
    b.add_argument("--repeat", type=int, default=3,
                   help="offline timing repetitions (best of; default 3)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    global VERBOSE
    args = build_parser().parse_args(argv)
    VERBOSE = args.verbose
    try:
        return args.func(args)
    except (FileNotFoundError, ValueError) as exc:
        print(f"rcbht {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
