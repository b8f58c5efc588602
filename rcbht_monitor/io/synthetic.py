"""Synthetic trials for tests and demos that need no recorded data.

Two generators:

- :func:`piecewise_linear`: one axis made of straight pieces of given slopes (the shape the
  segmenter is built to find), optionally with gaussian noise;
- :func:`synthetic_trial`: a six-axis :class:`~rcbht_monitor.io.trials.Trial` at 200 Hz loosely
  shaped like a HIRO side-approach (forces of a few N up to ~20 N, moments ~0.1-2 N·m).

Both are deterministic for a given seed (a :class:`numpy.random.Generator`). The signals are
*plausible*, not a model of the robot: nothing here is calibrated against the real data.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from rcbht_monitor.io.trials import Trial

RATE = 200.0
KINDS = ("success", "failure")


# Default length (s) and controller state starts (s) of each kind.
_DURATION = {"success": 10.0, "failure": 4.5}
_STATES = {"success": (0.0, 3.8, 8.3, 9.0), "failure": (0.0,)}


def _times(t_end: float, rate: float) -> np.ndarray:
    """``k / rate`` for k = 0 .. round(t_end * rate) (exact grid, no accumulated steps)."""
    n = int(round(t_end * rate)) + 1
    return np.arange(n) / rate


def piecewise_linear(breaks: Sequence[float], slopes: Sequence[float], y0: float = 0.0,
                     rate: float = 200.0, noise: float = 0.0,
                     seed: int | None = 0) -> tuple[np.ndarray, np.ndarray]:
    """A continuous piecewise-linear signal on ``t = 0, 1/rate, ... , breaks[-1]``.

    Args:
        breaks: the *end* times of the pieces (strictly increasing, > 0): piece ``k`` spans
            ``[breaks[k-1], breaks[k]]`` (piece 0 starts at 0).
        slopes: their slopes (units per second), one per piece.
        y0: the signal's start value.
        rate: samples per second.
        noise: the standard deviation of gaussian noise added to every sample.
        seed: the noise's seed (``numpy.random.default_rng``; None: not reproducible).

    Returns:
        ``(t, y)``.
    """
    b = np.asarray(breaks, dtype=float).reshape(-1)
    s = np.asarray(slopes, dtype=float).reshape(-1)
    if len(b) == 0 or len(b) != len(s):
        raise ValueError(f"need one break (piece end) per slope, got {len(b)} breaks and "
                         f"{len(s)} slopes")
    if not (np.isfinite(b).all() and np.isfinite(s).all()):
        raise ValueError("breaks and slopes must be finite")
    if b[0] <= 0 or (np.diff(b) <= 0).any():
        raise ValueError(f"breaks must be strictly increasing and > 0, got {list(b)}")
    if not rate > 0:
        raise ValueError(f"rate must be > 0, got {rate}")
    if noise < 0:
        raise ValueError(f"noise must be >= 0, got {noise}")
    t = _times(float(b[-1]), rate)
    starts = np.concatenate([[0.0], b[:-1]])
    # value at the start of every piece, then y = y_start + slope * (t - start) per sample
    y_start = y0 + np.concatenate([[0.0], np.cumsum(s * (b - starts))[:-1]])
    k = np.minimum(np.searchsorted(b, t, side="left"), len(b) - 1)
    y = y_start[k] + s[k] * (t - starts[k])
    if noise > 0:
        y = y + np.random.default_rng(seed).normal(0.0, noise, len(t))
    return t, y


# Knots (time, value) of every axis, times in seconds of the default-length trial.
# Columns: Fx, Fy, Fz (N), Mx, My, Mz (N·m). The noise std per axis is in _NOISE.
_SUCCESS_KNOTS = {
    "Fx": [(0, 0.0), (0.3, 2.0), (3.8, 2.2), (3.9, -4.5), (4.2, -2.5), (8.3, -2.6), (8.7, 11.0),
           (9.0, 3.0), (9.2, 2.2), (10, 2.1)],
    "Fy": [(0, 0.0), (0.3, -0.09), (3.8, -0.10), (3.9, 1.6), (4.2, 0.8), (8.3, 0.5), (8.7, -0.2),
           (9.0, 1.5), (9.2, 0.6), (10, 0.6)],
    "Fz": [(0, 0.0), (0.3, -1.6), (3.8, -1.8), (3.9, 9.7), (4.2, 9.9), (8.3, 9.4), (8.7, 17.0),
           (9.0, 12.0), (9.2, 13.3), (10, 13.4)],
    "Mx": [(0, 0.0), (0.3, 0.001), (3.8, 0.0), (3.9, -0.12), (4.2, 0.02), (8.3, -0.03),
           (8.7, 0.08), (9.0, -0.2), (9.2, -0.05), (10, -0.05)],
    "My": [(0, 0.0), (0.3, -0.10), (3.8, -0.12), (3.9, 0.39), (4.2, 0.47), (8.3, 0.30),
           (8.7, 2.3), (9.0, 0.9), (9.2, 1.05), (10, 1.05)],
    "Mz": [(0, 0.0), (0.3, 0.004), (3.8, 0.002), (3.9, -0.004), (4.2, 0.013), (8.3, 0.08),
           (8.7, -0.03), (9.0, 0.13), (9.2, 0.06), (10, 0.06)],
}
_FAILURE_KNOTS = {
    "Fx": [(0, 0.0), (0.3, 2.0), (1.4, 2.1), (1.5, 8.5), (1.8, 6.0), (3.0, 5.2), (4.5, 5.0)],
    "Fy": [(0, 0.0), (0.3, -0.09), (1.4, -0.09), (1.5, -1.2), (1.8, -0.7), (4.5, -0.6)],
    "Fz": [(0, 0.0), (0.3, -1.6), (1.4, -1.7), (1.5, 12.0), (1.8, 10.0), (3.0, 9.0), (4.5, 9.2)],
    "Mx": [(0, 0.0), (0.3, 0.001), (1.4, 0.0), (1.5, 0.15), (1.8, 0.08), (4.5, 0.06)],
    "My": [(0, 0.0), (0.3, -0.10), (1.4, -0.11), (1.5, 0.6), (1.8, 0.45), (4.5, 0.5)],
    "Mz": [(0, 0.0), (0.3, 0.004), (1.4, 0.003), (1.5, -0.05), (1.8, -0.02), (4.5, -0.02)],
}
_NOISE = {"Fx": 0.02, "Fy": 0.01, "Fz": 0.02, "Mx": 0.002, "My": 0.002, "Mz": 0.001}
_AXES = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")


def _axis(knots: list[tuple[float, float]], t: np.ndarray, scale: float,
          rng: np.random.Generator) -> np.ndarray:
    """Interpolate knots (times stretched by ``scale``, values jittered by ±10 %)."""
    kt = np.array([k[0] for k in knots], dtype=float) * scale
    kv = np.array([k[1] for k in knots], dtype=float)
    kv = kv * rng.uniform(0.9, 1.1, len(kv))
    kv[0] = 0.0
    return np.interp(t, kt, kv)


def synthetic_trial(kind: str = "success", seed: int = 0, duration: float | None = None) -> Trial:
    """A six-axis synthetic trial at 200 Hz, loosely shaped like a HIRO side approach.

    ``kind="success"`` (~10 s): states approach 0, rotation ~3.8, insertion ~8.3, mating ~9.0 s;
    forces and moments ramp up during approach, jump when rotation starts, wobble during
    rotation, spike at insertion (Fx ~11 N, Fz ~17 N, My ~2.3 N·m) and go flat during mating.

    ``kind="failure"`` (~4.5 s): never leaves approach (``state_entries == [0.0]``); an early
    strong contact at ~1.5 s (Fx ~8.5 N, Fz ~12 N) then a strongly wobbling My moment.

    Knot values are jittered by ±10 %, the state times by ±50 ms (on the 5 ms sample grid),
    and gaussian noise is added to every axis.

    Args:
        kind: ``success`` or ``failure``.
        seed: the jitter's and the noise's seed (the same seed, the same trial).
        duration: stretch the whole profile (states included) to this length in s (None:
            the kind's own, as above).
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    base = _DURATION[kind]
    duration = base if duration is None else float(duration)
    if not (np.isfinite(duration) and duration >= 1.0 / RATE):
        raise ValueError(f"duration must be a finite number >= {1.0 / RATE} s, got {duration}")
    scale = duration / base
    rng = np.random.default_rng(seed)
    t = _times(duration, RATE)
    knots = _SUCCESS_KNOTS if kind == "success" else _FAILURE_KNOTS
    cols = [_axis(knots[ax], t, scale, rng) for ax in _AXES]
    wrench = np.column_stack(cols)

    states = [0.0]
    for s in _STATES[kind][1:]:
        v = (s + rng.uniform(-0.05, 0.05)) * scale
        states.append(round(round(v * RATE) / RATE, 3))

    # wobble: rotation (success) or after the contact (failure), random phase and frequency
    if kind == "success":
        lo, hi = states[1], states[2]
        amp = {"Fx": 0.8, "Fy": 0.4, "Fz": 0.4, "Mx": 0.06, "My": 0.05, "Mz": 0.05}
    else:
        lo, hi = 1.8 * scale, duration
        amp = {"Fx": 0.3, "Fy": 0.2, "Fz": 0.3, "Mx": 0.05, "My": 0.35, "Mz": 0.02}
    inside = (t >= lo) & (t <= hi)
    for a, ax in enumerate(_AXES):
        freq = rng.uniform(1.0, 3.0)
        phase = rng.uniform(0.0, 2 * np.pi)
        wobble = amp[ax] * np.sin(2 * np.pi * freq * (t - lo) + phase) * np.sin(
            np.pi * np.clip((t - lo) / max(hi - lo, 1e-9), 0.0, 1.0))
        wrench[:, a] += np.where(inside, wobble, 0.0)
        wrench[:, a] += rng.normal(0.0, _NOISE[ax], len(t))
    return Trial(name=f"synthetic-{kind}-{seed}", dataset="SYNTHETIC", path=None, t=t,
                 wrench=wrench, state_entries=states, outcome=kind)


def write_trial(trial: Trial, folder: str | Path) -> Path:
    """Write a trial as a folder the loader and the player read (R_Torques.dat, R_State.dat)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rows = np.column_stack([trial.t, trial.wrench])
    np.savetxt(folder / "R_Torques.dat", rows, fmt="%.9g", delimiter="\t")
    (folder / "R_State.dat").write_text("".join(f"{v:.9g}\n" for v in trial.state_entries))
    return folder


FORCE_NOISE, MOMENT_NOISE = 0.02, 0.002  # N, N·m: sensor noise added by :func:`at_rate`


def at_rate(trial: Trial, rate: float, seed: int = 0, force_noise: float = FORCE_NOISE,
            moment_noise: float = MOMENT_NOISE) -> Trial:
    """``trial`` as a sensor at ``rate`` Hz would have recorded it: the signal linearly
    interpolated onto ``t0 + k / rate`` (integer ns stamps), gaussian noise added. States
    start at the same times; the recording ends at the last sample or the first stamp after
    it. The name gets ``@<rate>Hz``.

    Args:
        trial: the trial.
        rate: the sensor's rate (Hz).
        seed: the noise's seed.
        force_noise, moment_noise: the noise's standard deviation on the forces (N) and the
            moments (N·m).
    """
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be a positive number of Hz, got {rate}")
    t0, t1 = float(trial.t[0]), float(trial.t[-1])
    n = int(np.ceil((t1 - t0) * rate - 1e-9)) + 1  # to the last sample or just beyond it
    ns = round(t0 * 1e9) + np.round(np.arange(n) * 1e9 / rate).astype(np.int64)
    t = ns / 1e9
    wrench = np.column_stack([np.interp(t, trial.t, trial.wrench[:, a]) for a in range(6)])
    sd = np.array([force_noise] * 3 + [moment_noise] * 3)
    wrench += np.random.default_rng(seed).normal(0.0, 1.0, wrench.shape) * sd
    return Trial(f"{trial.name}@{rate:g}Hz", trial.dataset, None, t, wrench,
                 list(trial.state_entries), trial.outcome, state_names=trial.state_names)


def noise_twin(trial: Trial, rate: float, seed: int = 0, force_noise: float = FORCE_NOISE,
               moment_noise: float = MOMENT_NOISE) -> Trial:
    """``trial`` at its own rate with the noise a ``rate`` Hz sensor's samples keep once
    averaged to that period (per-sample sd over ``sqrt(rate * period)``), and no other
    change: what :func:`at_rate` brought back to the period differs from it by the rate
    conversion alone, so comparing the two separates the rate's effect on verdicts from the
    noise's. The name gets ``~noise-of-<rate>Hz``.

    Args:
        trial: the trial (its period: the one it was brought to, else its median sample
            step).
        rate: the sensor's rate (Hz), at least the trial's own.
        seed: the noise's seed.
        force_noise, moment_noise: the sensor's per-sample noise sd (N, N·m).
    """
    period = trial.period or (float(np.median(np.diff(trial.t))) if len(trial.t) > 1
                              else 1.0 / RATE)
    if not (np.isfinite(rate) and rate * period >= 1 - 1e-9):
        raise ValueError(f"rate must be at least the trial's own {1 / period:g} Hz, got {rate}")
    scale = np.sqrt(rate * period)
    return with_noise(trial, force_noise / scale, moment_noise / scale,
                      np.random.default_rng(seed), f"{trial.name}~noise-of-{rate:g}Hz")


def with_noise(trial: Trial, force_sd: float, moment_sd: float, rng: np.random.Generator,
               name: str) -> Trial:
    """``trial`` named ``name``, with gaussian noise of ``force_sd`` (N) / ``moment_sd``
    (N·m) drawn from ``rng`` on every sample, and nothing else changed (no path, no
    warnings)."""
    sd = np.array([force_sd] * 3 + [moment_sd] * 3)
    wrench = trial.wrench + rng.normal(0.0, 1.0, trial.wrench.shape) * sd
    return replace(trial, name=name, path=None, wrench=wrench, warnings=[])


PRESS_FIT_TASK = "press_fit_demo"  # config/tasks/press_fit_demo.yaml
PRESS_FIT_SCALE = 10.0  # its forces and moments, relative to the HIRO-like trials


def press_fit_trial(kind: str = "success", seed: int = 0, rate: float = 1000.0) -> Trial:
    """A trial of the synthetic ``press_fit_demo`` task (config/tasks/press_fit_demo.yaml):
    :func:`synthetic_trial` ten times stronger, recorded at another rate (:func:`at_rate`,
    noise scaled alike), with the task's states: a success runs Reach, PressFit (the spike
    when the part seats) and Release; a failure jams in PressFit soon after the contact.

    Args:
        kind: ``success`` or ``failure``.
        seed: the trial's seed.
        rate: the sensor's rate (Hz).
    """
    base = synthetic_trial(kind, seed)
    scaled = Trial(base.name, base.dataset, None, base.t, base.wrench * PRESS_FIT_SCALE,
                   base.state_entries, kind)
    e = base.state_entries
    entries = [0.0, round(e[2] - 1.0, 3), e[3]] if kind == "success" else [0.0, 1.4]
    trial = at_rate(scaled, rate, seed=seed, force_noise=FORCE_NOISE * PRESS_FIT_SCALE,
                    moment_noise=MOMENT_NOISE * PRESS_FIT_SCALE)
    names = ("Reach", "PressFit", "Release")[:len(entries)]
    return Trial(f"press-fit-{kind}-{seed}", "PRESS_FIT_DEMO", None, trial.t, trial.wrench,
                 entries, kind, state_names=names)


def write_press_fit_demo(folder: str | Path, trials: int = 12, seed: int = 0) -> dict[str, Path]:
    """Write the ``press_fit_demo`` task as a new user would bring it: ``task.yaml``, two
    recording sessions as rosbag2 bags of back-to-back trials on the task's topics
    (``bags/session-1``: MCAP, a controller publishing its state latched; ``bags/session-2``:
    sqlite3, default QoS), and ``labels.csv``, the outcomes an operator noted.

    Args:
        folder: where to write (created; an empty one will do).
        trials: trials per session (half successes, in random order).
        seed: the trials' seed.

    Returns:
        The paths written, by name.

    Raises:
        FileExistsError: ``folder`` exists and is not empty.
    """
    import shutil

    from rcbht_monitor.io.bags import write_bag
    from rcbht_monitor.io.labels import write_labels
    from rcbht_monitor.io.playback import playback_of
    from rcbht_monitor.taxonomy.task import default_task_path, load_task

    out = Path(folder)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"{out} exists and is not empty; choose a new folder")
    (out / "bags").mkdir(parents=True, exist_ok=True)
    source = default_task_path().parent / f"{PRESS_FIT_TASK}.yaml"
    shutil.copyfile(source, out / "task.yaml")
    task = load_task(out / "task.yaml")
    rng = np.random.default_rng(seed)
    rows: list[tuple[str, str | None, str | None]] = []
    for s, (storage, latched) in enumerate((("mcap", True), ("sqlite3", False)), start=1):
        kinds = rng.permutation(["success", "failure"] * (trials // 2) + ["success"] * (trials % 2))
        runs = [press_fit_trial(str(kind), seed=1000 * s + k) for k, kind in enumerate(kinds)]
        name = f"session-{s}"
        write_bag(out / "bags" / name, [playback_of(r) for r in runs], storage=storage,
                  wrench_topic="/" + task.topics["wrench"], state_topic="/" + task.topics["state"],
                  end_state=task.end_states[0], latched_state=latched)
        rows += [(f"bags/{name}#{k + 1}", r.outcome, None) for k, r in enumerate(runs)]
    write_labels(out / "labels.csv", rows)
    return {"task": out / "task.yaml", "bags": out / "bags", "labels": out / "labels.csv"}
