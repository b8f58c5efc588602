"""``plot_trial``: the Fig. A.5 view renders to a readable, non-blank PNG."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from rcbht_monitor.plots import DPI, FIGSIZE, plot_trial
from rcbht_monitor.taxonomy import encode
from rcbht_monitor.trials import Trial, load_trial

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
    import rcbht_monitor.plots as plots

    used = []

    def spy(*args, **kw):
        enc = encode(*args, **kw)
        used.append(enc.profile)
        return enc

    monkeypatch.setattr(plots, "encode", spy)
    plot_trial(_synthetic([0.0, 2.0, 3.0, 4.0]), tmp_path / "default.png")
    assert used == ["online"]
