"""The reference profile reproduces the original tool's output files on every golden trial."""

from __future__ import annotations

import pytest

from rcbht_monitor.io.reference_format import write_reference
from rcbht_monitor.io.trials import load_trial
from rcbht_monitor.taxonomy import encode

from conftest import golden_trials
from helpers.golden import compare

TRIALS = golden_trials() or ["<no reference outputs>"]


@pytest.mark.parametrize("trial_id", TRIALS)
def test_reference_files_reproduced(trial_id, data_dir, golden_dir, tmp_path):
    trial = load_trial(data_dir / trial_id)
    enc = encode(trial.t, trial.wrench, trial.states(), profile="reference")
    write_reference(enc, tmp_path)
    match = compare(enc, golden_dir / trial_id, tmp_path)
    problems = [f"{layer} {ax}: {m.blocks} blocks vs {m.expected}, {m.matched} match; "
                f"{m.first_mismatch}"
                for layer, axes in match.layers.items() for ax, m in axes.items() if not m.exact]
    assert not problems, "\n".join(problems)
    assert match.hlb[0] == match.hlb[1]


def test_golden_covers_all_19_trials(golden_dir):
    assert len(golden_trials()) == 19
