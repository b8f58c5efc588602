"""``plot_trial``: the Fig. A.5 view renders to a readable, non-blank PNG."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from rcbht_monitor.io.trials import Trial, load_trial
from rcbht_monitor.taxonomy import encode
from rcbht_monitor.viz.trial import DPI, FIGSIZE, plot_trial

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DEV_TRIAL = ("SIM_HIRO_ONE_SA_ERROR_CHARAC", "XX+x0.0074")


def _check_png(path: Path) -> None:
    assert path.is_file()
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert path.stat().st_size > 50_000
    img = mpimg.imread(path)
    height, width = round(FIGSIZE[1] * DPI), round(FIGSIZE[0] * DPI)
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    assert abs(img.shape[0] - height) <= 2 and abs(img.shape[1] - width) <= 2
    assert float(img[..., :3].var()) > 0.0


def _synthetic(state_entries: list[float]) -> Trial:
    """5 s at 200 Hz of a piecewise-linear wrench (ramps, plateaus, a steep 'contact')."""
    t = np.arange(1000) * 0.005
    knots = np.array([0.0, 1.0, 2.0, 2.2, 2.4, 3.0, 3.5, 4.0, 5.0])
    base = np.array([0.0, 0.5, 0.5, 20.0, 5.0, 6.0, 2.0, 2.0, 2.0])
    scale = (1.0, 0.4, 2.0, 0.02, 0.05, 0.01)
    wrench = np.column_stack([s * np.interp(t, knots, np.roll(base, a) if a % 2 else base)
                              for a, s in enumerate(scale)])
    return Trial(name="synthetic", dataset="SYN", path=None, t=t, wrench=wrench,
                 state_entries=state_entries, outcome="success")


def test_plot_dev_trial(data_dir: Path, tmp_path: Path) -> None:
    folder = data_dir.joinpath(*DEV_TRIAL)
    if not folder.is_dir():
        pytest.skip(f"dev trial {folder} not found")
    out = plot_trial(load_trial(folder), tmp_path / "trial.png")
    assert out == tmp_path / "trial.png"
    _check_png(out)


def test_plot_synthetic_trial(tmp_path: Path) -> None:
    out = plot_trial(_synthetic([0.0, 2.0, 3.0, 4.0]), tmp_path / "sub" / "synthetic.png",
                     profile="online")
    assert out == tmp_path / "sub" / "synthetic.png"
    _check_png(out)


def test_plot_given_encoding_and_state_after_data(tmp_path: Path) -> None:
    """A prefix snapshot and a state starting after the data end still plot."""
    trial = _synthetic([0.0, 7.5])
    enc = encode(trial.t[:600], trial.wrench[:600], trial.states(), profile="online")
    _check_png(plot_trial(trial, tmp_path / "prefix.png", encoding=enc))


def test_plot_default_profile_is_online(tmp_path: Path, monkeypatch) -> None:
    import rcbht_monitor.viz.trial as plots

    used = []

    def spy(*args, **kw):
        enc = encode(*args, **kw)
        used.append(enc.profile)
        return enc

    monkeypatch.setattr(plots, "encode", spy)
    plot_trial(_synthetic([0.0, 2.0, 3.0, 4.0]), tmp_path / "default.png")
    assert used == ["online"]


class _Bundle:
    """Stands in for a model bundle: fixed verdicts, the attributes the figure names."""

    path, file_sha256, profile = "/m/fake.npz", "ab" * 32, "online"

    def __init__(self, verdicts: list[dict]) -> None:
        self.verdicts = verdicts

    def predict_trial(self, trial: Trial) -> list[dict]:
        return [{"trial": trial.id, "failure_class": None, **v} for v in self.verdicts]


FAKE = [{"checkpoint": "approach", "verdict": "success", "p_failure": 0.0123,
         "outcome": "success"},
        {"checkpoint": "rotation", "verdict": "failure", "p_failure": 0.75,
         "outcome": "uncertain"},
        {"checkpoint": "alarm", "verdict": "failure", "p_failure": 0.9, "t": 3.5,
         "outcome": "failure"},
        {"checkpoint": "insertion", "verdict": "failure", "p_failure": 0.8,
         "outcome": "failure"},
        {"checkpoint": "mating", "verdict": "failure", "p_failure": 0.95},  # no outcome: verdict
        {"checkpoint": "end", "verdict": "failure", "p_failure": 0.97, "outcome": "failure"}]


def _texts(fig) -> list[str]:
    return [t.get_text() for t in fig.findobj(lambda a: hasattr(a, "get_text"))]


def _alarm_lines(fig) -> list[float]:
    return [float(line.get_xdata()[0]) for ax in fig.axes for line in ax.get_lines()
            if line.get_linestyle() == "--"]


def test_banners_show_the_bundle_verdicts_not_hlb() -> None:
    from rcbht_monitor.viz.trial import trial_figure

    fig = trial_figure(_synthetic([0.0, 2.0, 3.0, 4.0]), bundle=_Bundle(FAKE))
    texts = _texts(fig)
    for banner in ("approach ✓ success p=0.012", "rotation ? uncertain p=0.750",
                   "insertion ✗ failure p=0.800", "mating ✗ failure p=0.950", "alarm 3.50 s"):
        assert banner in texts
    monitor = next(t for t in texts if t.startswith("monitor: fake.npz"))
    assert "end verdict failure (p_failure 0.970)" in monitor
    assert "anytime alarm at t = 3.50 s" in monitor
    assert not [t for t in texts if "pass" in t or "HLB" in t]
    assert _alarm_lines(fig) == [3.5] * 6  # one dashed line per axis panel


def test_legend_names_the_mc_and_llb_labels() -> None:
    from rcbht_monitor.viz.trial import trial_figure

    texts = _texts(trial_figure(_synthetic([0.0, 2.0, 3.0, 4.0])))
    mc = next(t for t in texts if t.startswith("MC labels:"))
    llb = next(t for t in texts if t.startswith("LLB labels:"))
    for pair in ("a adjustment", "i increase", "d decrease", "k constant",
                 "pc positive contact", "nc negative contact", "c contact"):
        assert pair in mc
    for pair in ("FX fixed", "CT contact", "PS push", "PL pull", "AL align", "SH shift",
                 "N noise"):
        assert pair in llb


def test_prefix_snapshot_shows_only_verdicts_inside_it() -> None:
    from rcbht_monitor.viz.trial import trial_figure

    trial = _synthetic([0.0, 2.0, 3.0, 4.0])
    enc = encode(trial.t[:500], trial.wrench[:500], trial.states(), profile="online")  # 2.5 s
    texts = _texts(trial_figure(trial, encoding=enc, bundle=_Bundle(FAKE)))
    assert "approach ✓ success p=0.012" in texts and "rotation" in texts
    assert not [t for t in texts if "✗" in t or "alarm 3.50" in t or "end verdict" in t]


def test_plot_dev_trial_with_shipped_bundle(data_dir: Path) -> None:
    from rcbht_monitor.learn.bundle import load_bundle
    from rcbht_monitor.viz.trial import trial_figure

    folder = data_dir / "SIM_HIRO_ONE_SA_SUCCESS" / "20160911-2207-SideApproach-S"
    trial = load_trial(folder)
    bundle = load_bundle(None)
    texts = _texts(trial_figure(trial, profile="reference", bundle=bundle))
    for v in bundle.predict_trial(trial):
        if v["checkpoint"] in ("approach", "rotation", "insertion", "mating"):
            mark = {"failure": "✗", "success": "✓", "uncertain": "?"}[v["outcome"]]
            assert f"{v['checkpoint']} {mark} {v['outcome']} p={v['p_failure']:.3f}" in texts


def test_cli_plot_uses_the_given_model(tmp_path: Path, capsys) -> None:
    from rcbht_monitor import cli
    from rcbht_monitor.io.synthetic import write_trial

    folder = write_trial(_synthetic([0.0, 2.0, 3.0, 4.0]), tmp_path / "SYN_SUCCESS" / "T")
    missing = tmp_path / "no_such_model"
    assert cli.main(["plot", str(folder), "-o", str(tmp_path / "t.png"),
                     "--model", str(missing)]) == 2
    assert f"model bundle not found: {missing}" in capsys.readouterr().err
