"""Dev trials picked for tests."""

from __future__ import annotations

import numpy as np

from rcbht_monitor.io.trials import Trial, find_trials, load_trial


def pick(data_dir, dataset: str, n: int) -> list[Trial]:
    """``n`` trials of a dev dataset, spread evenly over its sorted folders."""
    folders, _ = find_trials(data_dir / dataset)
    idx = np.linspace(0, len(folders) - 1, n).round().astype(int)
    return [load_trial(folders[i]) for i in sorted(set(idx))]
