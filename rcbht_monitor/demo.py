"""The README's main job (until the node graph lands): encode a SIM failure and a SIM success
trial and print the high-level verdict of each state."""

from __future__ import annotations

import argparse
from pathlib import Path

from .taxonomy import encode
from .trials import load_trial

DEMO_TRIALS = ("SIM_HIRO_ONE_SA_ERROR_CHARAC/XX+x0.0074",
               "SIM_HIRO_ONE_SA_SUCCESS/20160911-2207-SideApproach-S")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--shared", default="../shared", help="folder holding data/hiro_snap")
    args = ap.parse_args(argv)
    data = Path(args.shared) / "data" / "hiro_snap"
    if not data.is_dir():
        print(f"dev data not found at {data}: nothing to replay")
        return 0
    for tid in DEMO_TRIALS:
        trial = load_trial(data / tid)
        enc = encode(trial.t, trial.wrench, trial.states(), profile="reference")
        print(f"{trial.id} ({trial.outcome}):")
        for (name, t0, t1), ok in zip(enc.intervals(), enc.hlb):
            print(f"  {name:<10} {t0:7.3f}-{t1:7.3f} s  HLB {'pass' if ok else 'fail'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
