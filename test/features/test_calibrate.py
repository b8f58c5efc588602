"""rcbht calibrate end to end: the fixed point on synthetic trials at two force scales, sensor
noise at other rates and per-axis scales, the check against the given thresholds, the input
checks, the written task file and histogram, and training with the file."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rcbht_monitor import cli
from rcbht_monitor.evaluation.calibration_check import (
    GIVEN,
    PROPOSAL,
    CheckError,
    Row,
    best,
    check,
    factor_of,
    labelled,
    sign_test,
    table,
    verdict,
)
from rcbht_monitor.features.calibration import calibrate_trials, rescaled, success_trials
from rcbht_monitor.io.synthetic import at_rate, synthetic_trial, write_trial
from rcbht_monitor.learn.augment import NoiseAugment
from rcbht_monitor.taxonomy import load_config, load_task
from rcbht_monitor.taxonomy.calibration import HIRO_LADDER, CalibrationError
from rcbht_monitor.taxonomy.config import AXES

from conftest import NOISY_TASK

DEMO_TASK = Path(__file__).resolve().parents[2] / "config" / "tasks" / "press_fit_demo.yaml"


def _successes(n: int = 6, factor: float = 1.0):
    return [replace(synthetic_trial("success", seed), wrench=factor * synthetic_trial(
        "success", seed).wrench) for seed in range(n)]


@pytest.fixture(scope="module")
def at_one():
    return calibrate_trials(_successes(), load_config())


def test_a_ten_times_larger_task_gets_ten_times_the_thresholds(at_one):
    one, _ = at_one
    ten, _ = calibrate_trials(_successes(factor=10.0), load_config())
    assert one.converged and ten.converged
    for ax in AXES:
        np.testing.assert_allclose(ten.thresholds[ax], 10 * np.asarray(one.thresholds[ax]),
                                   rtol=0.03)
        assert ten.ss_cutoff[ax] == pytest.approx(100 * one.ss_cutoff[ax], rel=0.06)
    assert ten.contact_force == pytest.approx(10 * one.contact_force, rel=1e-6)


def test_the_fixed_point_is_consistent(at_one):
    """Each axis's cut-off is the taxonomy's times its threshold factor squared."""
    one, measures = at_one
    assert len(measures) == 6 and 1 <= one.iterations <= 8
    for ax, f in one.factors(HIRO_LADDER).items():
        assert one.ss_cutoff[ax] == pytest.approx(1e-4 * f * f, rel=0.021)


def test_inputs_without_successes_or_of_another_task_are_refused():
    cfg = load_config()
    with pytest.raises(CalibrationError, match="needs success trials.*2 failure"):
        success_trials([synthetic_trial("failure", s) for s in range(2)], cfg)
    ok = _successes(1)
    assert success_trials(ok, cfg) == ok


def _write(root: Path, kinds: dict[str, int]) -> Path:
    for kind, n in kinds.items():
        for seed in range(n):
            name = "SYN_SUCCESS" if kind == "success" else "SYN_ERROR"
            write_trial(synthetic_trial(kind, seed), root / name / f"{kind}-{seed}")
    return root


@pytest.mark.slow  # the check trains per fold and candidate
def test_cli_writes_a_task_file_and_histogram_that_train_accepts(tmp_path, capsys):
    data = _write(tmp_path / "data", {"success": 6, "failure": 6})
    out = tmp_path / "cal.yaml"
    assert cli.main(["calibrate", str(data), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "6 success trials (SYN_SUCCESS: 6)" in printed and "contact_force" in printed
    png = out.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    task = load_task(out)
    assert task.default_profile == "calibrated" and task.name == "hiro_snap"
    assert set(load_config(None, task).profile.ss_cutoff) == set(AXES)
    assert "rule 'scale'" in out.read_text()

    assert cli.main(["calibrate", str(data), "-o", str(out)]) == 2  # no overwrite
    assert "exists; give another name or --force" in capsys.readouterr().err
    assert cli.main(["calibrate", str(data), "-o", str(out), "--force", "--rule", "scale",
                     "--no-check"]) == 0
    assert "not checked (--no-check)" in out.read_text()

    model = tmp_path / "m.npz"
    assert cli.main(["train", str(data), "--task", str(out), "-o", str(model), "--no-search",
                     "--no-anytime", "--quiet"]) == 0
    from rcbht_monitor.learn.bundle import load_bundle

    bundle = load_bundle(model, out)
    assert bundle.profile == "calibrated"
    assert cli.main(["predict", str(data), "--task", str(out), "--model", str(model)]) == 0


def test_cli_starts_from_the_profile_given_and_keeps_its_floor(tmp_path, capsys):
    data = _write(tmp_path / "data", {"success": 6})
    out = tmp_path / "cal.yaml"
    assert cli.main(["calibrate", str(data), "-o", str(out), "--no-check", "--profile",
                     "reference"]) == 0
    assert "their ratio to profile 'reference' of hiro_snap.yaml" in capsys.readouterr().out
    assert load_config(None, out).profile.noise_floor is None
    noisy = tmp_path / "noisy.yaml"
    assert cli.main(["calibrate", str(data), "-o", str(noisy), "--no-check", "--task",
                     str(NOISY_TASK)]) == 0
    assert "noise_floor (the sensor's, kept as given) Fx 0.03" in capsys.readouterr().out
    floor = load_config(None, NOISY_TASK).profile.noise_floor
    assert load_config(None, noisy).profile.noise_floor == floor


def test_cli_errors(tmp_path, capsys):
    data = _write(tmp_path / "data", {"failure": 2})
    assert cli.main(["calibrate", str(data), "-o", str(tmp_path / "a.yaml")]) == 2
    assert "needs success trials; the trials given are 2 failure" in capsys.readouterr().err
    other = _write(tmp_path / "other", {"success": 1})
    assert cli.main(["calibrate", str(other), "-o", str(tmp_path / "a.yaml"), "--task",
                     str(DEMO_TASK)]) == 2  # HIRO-like folders: four states, the task three
    assert "trials of another task?" in capsys.readouterr().err
    assert not (tmp_path / "a.yaml").exists()


SCALES = np.array([4.0, 0.3, 7.0, 0.15, 6.0, 0.5])  # per axis: forces and moments apart


def _sensor(trials, rate: float, scales: np.ndarray = SCALES):
    """As a ``rate`` Hz sensor with noise records them (at_rate), each axis then scaled."""
    return [replace(z, wrench=z.wrench * scales)
            for k, t in enumerate(trials) for z in [at_rate(t, rate, seed=k)]]


@pytest.mark.parametrize("rate", [1000.0, 500.0])
def test_sensor_noise_does_not_pull_the_thresholds(at_one, rate):
    """A copy at a faster noisy sensor, each axis scaled by its own factor, gets the
    scaled thresholds back (the time shares are not diluted by noise segments)."""
    one, _ = at_one
    noisy, _ = calibrate_trials(_sensor(_successes(), rate), load_config())
    for ax, s in zip(AXES, SCALES):
        np.testing.assert_allclose(noisy.thresholds[ax], s * np.asarray(one.thresholds[ax]),
                                   rtol=0.15)


def _row(name: str, false_alarms: int, missed: int, uncertain: int, n: int = 40) -> Row:
    """``n`` successes and ``n`` failures; the first trials of each class wrong, the first
    ``uncertain`` trials with one uncertain verdict of two (so rows differ on nested
    trials)."""
    errors = [k < false_alarms for k in range(n)] + [k < missed for k in range(n)]
    unc = [int(k < uncertain) for k in range(2 * n)]
    return Row(name, n, false_alarms, n, n - missed, uncertain / (4 * n), tuple(errors),
               tuple(unc))


def test_the_recommendation_needs_a_difference_the_sign_test_sees():
    worse = [_row(GIVEN, 1, 0, 4), _row(PROPOSAL, 12, 0, 30), _row("proposal x2", 0, 0, 5)]
    assert best(worse).name == "proposal x2"
    said = verdict(worse)
    assert said[0].startswith("the proposal is NOT better than the given thresholds: it is "
                              "worse, more wrong trials (11 differ")
    assert said[1].startswith("recommended: proposal x2 (better than the proposal")
    better = [_row(GIVEN, 3, 8, 20), _row(PROPOSAL, 0, 0, 20)]
    assert verdict(better)[0].startswith("the proposal is better than the given thresholds: "
                                         "fewer wrong trials")
    assert best(better).name == PROPOSAL
    close = [_row(GIVEN, 0, 0, 10), _row(PROPOSAL, 1, 0, 12), _row("proposal x0.5", 0, 0, 9)]
    said = verdict(close)  # one trial and a few verdicts: the check cannot tell
    assert "the check cannot tell them apart" in said[0]
    assert said[1] == "recommended: proposal (no candidate is better than it)"
    fewer_uncertain = [_row(GIVEN, 0, 0, 40), _row(PROPOSAL, 0, 0, 2)]
    assert "fewer uncertain verdicts" in verdict(fewer_uncertain)[0]


def test_the_sign_test_needs_paired_items():
    assert sign_test([True] * 10, [False] * 10)[0] == -1
    assert sign_test([False] * 10, [True] * 10)[:2] == (1, 10)
    with pytest.raises(ValueError, match="not paired: 2 and 3"):
        sign_test([True, False], [True, False, True])


@pytest.mark.slow  # the check trains per fold and candidate
def test_the_check_scores_every_candidate_on_the_same_trials():
    """Trials 10x HIRO's forces: the given thresholds, the proposal and a scaling of it, each
    scored out of fold on all 12 trials, paired trial by trial."""
    cfg = load_config()
    trials = [replace(t, wrench=10 * t.wrench) for kind in ("success", "failure")
              for t in (synthetic_trial(kind, s) for s in range(6))]
    cal, _ = calibrate_trials([t for t in trials if t.outcome == "success"], cfg)
    rows = check(trials, cfg, cal, folds=3, scalings=(0.01,))
    assert [r.name for r in rows] == [GIVEN, PROPOSAL, "proposal x0.01"]
    assert [factor_of(r.name) for r in rows] == [None, 1.0, 0.01]
    with pytest.raises(ValueError, match="not a calibration candidate"):
        factor_of("thresholds x2")
    noisy = check(trials, cfg, cal, folds=3, scalings=(),  # as rcbht train --augment-noise 1
                  augment=NoiseAugment(1, rates=()))
    assert [(r.successes, r.failures, len(r.errors)) for r in noisy] == [(6, 6, 12)] * 2
    assert all((r.successes, r.failures) == (6, 6) for r in rows)
    # 12 trials: no difference the sign test sees, so the proposal
    assert best(rows).name == PROPOSAL
    lines = table(rows, 3, "profile 'online'")
    assert "false alarms" in lines[1] and lines[-1].startswith(f"recommended: {best(rows).name}")
    assert all(len(r.errors) == 12 and len(r.uncertain) == 12 for r in rows)


def test_the_check_needs_both_classes():
    with pytest.raises(CheckError, match="6 success.*0 failure.*--no-check"):
        labelled(_successes())


@pytest.mark.slow  # the check trains per fold and candidate
def test_cli_prints_and_writes_the_check(tmp_path, capsys):
    data = _write(tmp_path / "data", {"success": 6, "failure": 6})
    out = tmp_path / "cal.yaml"
    assert cli.main(["calibrate", str(data), "-o", str(out), "--folds", "2"]) == 0
    printed = capsys.readouterr().out
    assert "check: 2-fold stratified CV by trial on 6 successes and 6 failures" in printed
    assert "recommended: " in printed and "balanced acc" in printed
    text = out.read_text()
    assert "# check: 2-fold" in text and "# recommended: " in text
    assert load_task(out).default_profile == "calibrated"
    only = _write(tmp_path / "only", {"success": 6})
    assert cli.main(["calibrate", str(only), "-o", str(tmp_path / "b.yaml")]) == 0
    assert "not checked: cannot check the proposal" in capsys.readouterr().out
    assert cli.main(["calibrate", str(data), "-o", str(tmp_path / "c.yaml"), "--folds",
                     "1"]) == 2
    assert "--folds must be 2 or more" in capsys.readouterr().err


def test_a_rescaled_proposal_has_its_own_shares(at_one):
    one, measures = at_one
    two = rescaled(one, measures, 2.0, AXES)
    for ax in AXES:
        np.testing.assert_allclose(two.thresholds[ax], 2 * np.asarray(one.thresholds[ax]))
        assert two.ss_cutoff[ax] == pytest.approx(4 * one.ss_cutoff[ax])
        assert all(b <= a for a, b in zip(one.shares[ax], two.shares[ax]))
        assert two.shares[ax][3] < one.shares[ax][3]
