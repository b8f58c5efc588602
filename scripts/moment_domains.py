"""How often the reference rule scales each moment axis by 1/10, per dataset.

Used to choose the fixed moment thresholds of the `online` profile (docs/taxonomy.md, "Profiles"):
    .venv/bin/python scripts/moment_domains.py ../shared/data/hiro_snap
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from rcbht_monitor.io.trials import iter_trials
from rcbht_monitor.taxonomy.config import load_config
from rcbht_monitor.taxonomy.encoder import trial_domains


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("paths", nargs="+", help="dataset folders (or a folder of datasets)")
    args = ap.parse_args()
    cfg = load_config("reference")
    switch = cfg.profile.domain_switch
    axes = [cfg.axes.index(a) for a in switch.axes]
    scaled: dict[str, list[np.ndarray]] = defaultdict(list)
    for trial in iter_trials(args.paths, report=lambda w: None):
        scaled[trial.dataset].append(trial_domains(trial.wrench, switch)[axes] < switch.below)
    print(f"share of trials whose moment thresholds the reference rule divides by 10 "
          f"(domain < {switch.below}):")
    print(f"{'dataset':<32}{'trials':>7}" + "".join(f"{a:>8}" for a in switch.axes))
    total = []
    for ds, rows in sorted(scaled.items()):
        frac = np.mean(rows, axis=0)
        total += rows
        print(f"{ds:<32}{len(rows):>7}" + "".join(f"{100 * f:>7.0f}%" for f in frac))
    frac = np.mean(total, axis=0)
    print(f"{'all':<32}{len(total):>7}" + "".join(f"{100 * f:>7.0f}%" for f in frac))


if __name__ == "__main__":
    main()
