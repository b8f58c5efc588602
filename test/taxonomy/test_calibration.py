"""The calibration rule: thresholds from slopes whose distribution is known, equivariance
under a force scale, the ladder rule, the errors, and the task-file copy read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rcbht_monitor.io.synthetic import piecewise_linear
from rcbht_monitor.taxonomy import calibration as cal
from rcbht_monitor.taxonomy import load_config, load_task
from rcbht_monitor.taxonomy.config import AXES
from rcbht_monitor.taxonomy.task import TaskError

L = 12.0  # |slope| = exp(U(-4, L - 4)): the 1 - c quantile is exp(L (1 - c) - 4)


def _slopes(n: int = 200_000, seed: int = 0, factor: float = 1.0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {ax: factor * np.exp(rng.uniform(-4, L - 4, n)) * rng.choice([-1, 1], n)
            for ax in AXES}


def test_shares_rule_puts_each_threshold_at_its_known_quantile():
    got = cal.calibrate(_slopes(), "shares")
    for ax in AXES:
        want = np.exp(L * (1 - np.asarray(cal.HIRO_SHARES[ax])) - 4)
        np.testing.assert_allclose(got.thresholds[ax], want, rtol=0.05)
        np.testing.assert_allclose(got.shares[ax], cal.HIRO_SHARES[ax], rtol=0.02, atol=2e-4)
        assert got.segments[ax] == 200_000


def test_thresholds_scale_with_the_slopes():
    one = cal.calibrate(_slopes(20_000, seed=3))
    for factor in (10.0, 0.1):
        other = cal.calibrate(_slopes(20_000, seed=3, factor=factor))
        for ax in AXES:
            np.testing.assert_allclose(other.thresholds[ax],
                                       factor * np.asarray(one.thresholds[ax]), rtol=1e-9)


def test_scale_rule_keeps_the_ladder_proportions():
    got = cal.calibrate(_slopes(20_000), "scale")
    for ratio in got.ratios(cal.HIRO_LADDER).values():
        np.testing.assert_allclose(ratio, ratio[0], rtol=1e-12)
    shares = cal.calibrate(_slopes(20_000), "shares")
    for ax in AXES:  # the factor: the geometric mean of the shares rule's upper three ratios
        g = np.exp(np.mean(np.log(shares.ratios(cal.HIRO_LADDER)[ax][:cal.SCALE_FROM])))
        assert got.factors()[ax] == pytest.approx(g, rel=1e-12)


def test_reference_shares_reproduce_their_thresholds():
    """Shares measured with a threshold set give that set back."""
    slopes = _slopes(50_000, seed=1)
    ref = {ax: (30.0, 9.0, 2.0, 0.05) for ax in AXES}
    shares = {ax: tuple(cal.exceedance(slopes[ax], ref[ax])) for ax in AXES}
    got = cal.calibrate(slopes, "shares", shares=shares)
    for ax in AXES:
        np.testing.assert_allclose(got.thresholds[ax], ref[ax], rtol=0.01)


def test_refuses_too_few_constant_or_unknown():
    with pytest.raises(cal.CalibrationError, match="Fx: 10 segments"):
        cal.calibrate({"Fx": np.ones(10)})
    with pytest.raises(cal.CalibrationError, match="Mz: the slopes give thresholds"):
        cal.calibrate({"Mz": np.zeros(500)})
    with pytest.raises(ValueError, match="unknown calibration rule"):
        cal.calibrate(_slopes(100), "median")
    with pytest.raises(ValueError, match="no reference shares"):
        cal.calibrate({"Tx": np.ones(500)})
    with pytest.raises(cal.CalibrationError, match="never leave"):
        cal.contact_force([0.0, 0.0])


def test_contact_force_is_hiro_share_of_the_median_peak():
    assert cal.contact_force([10.0, 30.0, 20.0]) == pytest.approx(cal.HIRO_CONTACT_SHARE * 20)


def test_cutoffs_scale_with_the_square_of_the_factor():
    got = cal.calibrate(_slopes(20_000), "scale")
    cut = cal.cutoffs(got, 1e-4)
    for ax, f in got.factors().items():
        assert cut[ax] == pytest.approx(1e-4 * f * f, rel=1e-12)


def _trial(factor: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    slopes = [3.0, -20.0, 0.0, 60.0, -1.5, 8.0] * 4
    t, y = piecewise_linear(np.cumsum(np.full(len(slopes), 0.4)), slopes, noise=0.01,
                            seed=seed)
    w = np.column_stack([y, 0.5 * y, -y, 0.1 * y, -0.05 * y, 0.2 * y]) * factor
    return t, w


def test_raw_slopes_scale_with_the_signal_when_the_cutoff_does():
    """A signal ``a`` times larger, segmented with ``a**2`` times the cut-off, gives the same
    segments with ``a`` times the slopes (with the same cut-off it does not)."""
    cfg = load_config()
    t, w = _trial(1.0)
    one = cal.trial_slopes(t, w, cfg)
    assert min(len(v) for v in one.values()) > 20
    plain = cal.trial_slopes(t, 10 * w, cfg)
    assert any(len(plain[ax]) != len(one[ax]) for ax in AXES)
    for factor in (10.0, 0.1):
        cut = {ax: 1e-4 * factor ** 2 for ax in AXES}
        prof = cfg.profile.__class__(cfg.profile.name, cfg.profile.thresholds, None, "", cut)
        scaled_cfg = cfg.__class__(prof, cfg.axes, cfg.prim, cfg.mc, cfg.llb, cfg.task)
        tw = _trial(factor)
        other = cal.trial_slopes(tw[0], tw[1], scaled_cfg)
        for ax in AXES:
            np.testing.assert_allclose(other[ax], factor * one[ax], rtol=1e-6, atol=1e-9)


def _calibration(**kw) -> cal.Calibration:
    thr = {ax: (71.234, 45.0, 22.5, 0.98765) if ax[0] == "F" else (7.1, 4.5, 2.2, 0.099)
           for ax in AXES}
    return cal.Calibration("shares", thr, dict.fromkeys(AXES, 1000),
                           dict.fromkeys(AXES, (0.03, 0.06, 0.1, 0.6)), **kw)


def test_calibrated_copy_round_trips(tmp_path):
    src = load_task()
    c = _calibration(contact_force=20.5, ss_cutoff=dict.fromkeys(AXES, 0.0123), iterations=3)
    path = tmp_path / "cal.yaml"
    path.write_text(cal.calibrated_task_text(src, c, "hiro_snap.yaml", "12 success trials"))
    text = path.read_text()
    assert "Calibrated copy of hiro_snap.yaml" in text and "12 success trials" in text
    task = load_task(path)
    assert task.default_profile == cal.PROFILE
    assert (task.name, task.states, task.end_states, task.sample_period, task.topics) == \
        (src.name, src.states, src.end_states, src.sample_period, src.topics)
    assert task.contact_force == pytest.approx(20.5)
    assert {k: v for k, v in task.profiles.items() if k != cal.PROFILE} == src.profiles
    cfg = load_config(None, task)
    assert cfg.profile.name == cal.PROFILE
    for ax in AXES:
        np.testing.assert_allclose(cfg.profile.thresholds[ax], c.thresholds[ax], rtol=1e-3)
        assert cfg.profile.ss_cutoff[ax] == pytest.approx(0.0123)
    online = load_config("online").profile.thresholds
    assert load_config("online", task).profile.thresholds == online


def test_number_is_always_a_yaml_float():
    import yaml

    for v in (7e-05, 1.0, 70.0, 123456.0, 0.1, 2.5e-7):
        text = cal.number(v)
        assert isinstance(yaml.safe_load(text), float), text
        assert yaml.safe_load(text) == pytest.approx(v, rel=1e-3)


def test_task_contact_force_and_cutoff_are_checked(tmp_path):
    src = Path(load_task().path).read_text(encoding="utf-8")
    for bad in ("contact_force: -1\n", "contact_force: true\n"):
        path = tmp_path / "bad.yaml"
        path.write_text(src + bad)
        with pytest.raises(TaskError, match="contact_force"):
            load_task(path)
    online = "      Mz: [7, 4.6, 2.3, 0.1]\n"
    assert src.endswith(online + "\ndefault_profile: online\n")
    for cut, error in (("{Fx: -1}", "positive"), ("{Tx: 1.0}", "unknown axes")):
        path = tmp_path / f"cut{len(cut)}.yaml"
        path.write_text(src.replace(online, online + f"    ss_cutoff: {cut}\n"))
        with pytest.raises(ValueError, match=error):
            load_config(None, path)


def test_a_cutoff_changes_the_fingerprint_only_when_given(tmp_path):
    from rcbht_monitor.learn.bundle import taxonomy_fingerprint

    src = Path(load_task().path).read_text(encoding="utf-8")
    online = "      Mz: [7, 4.6, 2.3, 0.1]\n"
    path = tmp_path / "cut.yaml"
    path.write_text(src.replace(online, online + "    ss_cutoff: {Fx: 0.01}\n"))
    cfg = load_config(None, path)
    assert cfg.profile.ss_cutoff == {"Fx": 0.01}
    assert taxonomy_fingerprint(cfg) != taxonomy_fingerprint(load_config())


def test_the_default_task_keeps_its_identity():
    """contact_force is not part of the task identity: the shipped bundle's task matches."""
    from rcbht_monitor.learn.bundle import load_bundle

    bundle = load_bundle()
    assert bundle.task.sha256 == load_task().sha256
    assert "contact_force" not in load_task().identity()


def test_a_task_file_written_again_is_read_again(tmp_path):
    """load_task caches by path, size and time: a file rewritten in the same process (e.g.
    rcbht calibrate --force, then a command reading it) is read again."""
    src = Path(load_task().path).read_text(encoding="utf-8")
    path = tmp_path / "task.yaml"
    path.write_text(src)
    assert load_task(path).name == "hiro_snap"
    path.write_text(src.replace("name: hiro_snap", "name: hiro_snap_again"))
    assert load_task(path).name == "hiro_snap_again"
    assert load_config(None, path).task.name == "hiro_snap_again"
