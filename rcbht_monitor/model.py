"""The model bundle: one classifier per checkpoint, the feature layout, the taxonomy profile,
library versions and a SHA-256 of the payload; saved with joblib, validated on load.

**Trust model.** Loading a joblib/pickle file runs code. Only load bundles you made or got from
a source you trust (the shipped default lives inside the installed package). The payload's
SHA-256 is recorded in the metadata and checked on load (it catches corruption, not an
attacker who rewrites both); the SHA-256 of the whole file is reported with every verdict so a
verdict can be traced to the exact bundle.
"""

from __future__ import annotations

import hashlib
import io
import json
import platform
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import joblib
import numpy as np
import sklearn

from . import __version__
from .anytime import FEATURES_VERSION, PrefixModel, prefix_table, prefix_tables
from .checkpoints import CHECKPOINTS, Checkpoint, trial_checkpoints
from .classifier import CheckpointClassifier
from .failure_class import FailurePatternModel, pattern_or_empty
from .features import FeatureSpec, summarise
from .taxonomy.config import TaxonomyConfig, load_config
from .trials import Trial

FORMAT = "rcbht.model/1"
DEFAULT_MODEL = "default_model.joblib"
MIN_PER_CLASS = 3
ALL_LAYERS = ("segments", "composites", "behaviors")
DEFAULT_SPECS: dict[str, FeatureSpec] = {  # chosen by the CV protocol (README, Evaluation)
    "approach": FeatureSpec(ALL_LAYERS, "state", "count", extras=True),
    "rotation": FeatureSpec(ALL_LAYERS, "per_state"),
    "insertion": FeatureSpec(ALL_LAYERS, "per_state"),
    "mating": FeatureSpec(ALL_LAYERS, "per_state"),
    "end": FeatureSpec(ALL_LAYERS, "per_state"),
}


class ModelBundleError(ValueError):
    """A bundle that cannot be used; the message says why and how to fix it."""


def taxonomy_fingerprint(cfg: TaxonomyConfig) -> str:
    """SHA-256 of every taxonomy constant and threshold of the profile."""
    prof = cfg.profile
    blob = {"axes": cfg.axes, "prim": cfg.prim, "mc": cfg.mc, "llb": cfg.llb,
            "profile": prof.name, "thresholds": prof.thresholds,
            "switch": prof.domain_switch.__dict__ if prof.domain_switch else None}
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=list).encode()).hexdigest()


def _names_sha(names: list[str]) -> str:
    return hashlib.sha256("\n".join(names).encode()).hexdigest()


def library_versions() -> dict[str, str]:
    return {"python": platform.python_version(), "numpy": np.__version__,
            "scikit-learn": sklearn.__version__, "joblib": joblib.__version__,
            "rcbht_monitor": __version__}


def label_of(trial: Trial) -> int:
    """1 for a failure, 0 for a success; an unknown outcome is an error."""
    if trial.outcome not in ("success", "failure"):
        raise ValueError(f"{trial.id}: unknown outcome; name the dataset *_SUCCESS*/*_ERROR* or "
                         "pass --outcome")
    return int(trial.outcome == "failure")


def checkpoint_summary(enc, pattern) -> dict[str, Any]:
    """Everything a bundle needs to decide at a checkpoint, as JSON types: the label-count
    summary plus the failure-pattern features (the online composer sends exactly this; its
    ``pattern`` None means: those of the trial run's previous summary)."""
    return {**summarise(enc),
            "pattern": None if pattern is None else [float(v) for v in pattern]}


def approach_samples(trial: Trial) -> tuple[np.ndarray, np.ndarray]:
    """The samples before the second state's first sample (all of them if it never comes)."""
    states = trial.reached_states()
    n = int(np.searchsorted(trial.t, states[1][1], side="left")) if len(states) > 1 \
        else len(trial.t)
    return trial.t[:n], trial.wrench[:n]


@dataclass
class EncodedTrial:
    """A trial with the encodings of all its checkpoints and its pattern features."""

    trial: Trial
    checkpoints: dict[str, Checkpoint]
    pattern: np.ndarray

    @classmethod
    def of(cls, trial: Trial, cfg: TaxonomyConfig) -> EncodedTrial:
        return cls(trial, {c.name: c for c in trial_checkpoints(trial, cfg)},
                   np.asarray(pattern_or_empty(*approach_samples(trial))))


def encode_trials(paths: Iterable[str | Path], cfg: TaxonomyConfig, outcome: str | None = None,
                  report: Callable[[Any], None] | None = None,
                  progress: bool = False) -> list[EncodedTrial]:
    """Load and encode every trial under ``paths`` (trials or dataset folders)."""
    from tqdm import tqdm

    from .trials import find_trials, load_trial

    folders = []
    for p in paths:
        found, skipped = find_trials(p)
        folders += found
        for w in skipped:
            (report or print)(w)
    out = []
    for folder in tqdm(folders, desc="encoding", unit="trial", disable=not progress):
        trial = load_trial(folder, outcome=outcome)
        for w in trial.warnings:
            if report:
                report(w)
        out.append(EncodedTrial.of(trial, cfg))
    return out


@dataclass
class ModelBundle:
    """Per-checkpoint classifiers plus everything needed to check they fit this code."""

    meta: dict[str, Any]
    models: dict[str, CheckpointClassifier]
    failure_model: FailurePatternModel | None = None
    anytime: PrefixModel | None = None  # the anytime (in-state) scorer and alarm policy
    file_sha256: str | None = None
    path: str | None = None
    _config: TaxonomyConfig | None = field(default=None, repr=False)
    _pattern_cache: dict[tuple, str] = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ properties
    @property
    def profile(self) -> str:
        return self.meta["taxonomy_profile"]

    @property
    def config(self) -> TaxonomyConfig:
        if self._config is None:
            self._config = load_config(self.profile)
        return self._config

    def spec(self, checkpoint: str) -> FeatureSpec:
        return FeatureSpec.from_dict(self.meta["checkpoints"][checkpoint]["spec"])

    def model_for(self, checkpoint: str) -> str:
        """The checkpoint whose classifier decides at ``checkpoint`` (itself or a fallback)."""
        info = self.meta["checkpoints"].get(checkpoint)
        if info is None:
            raise ModelBundleError(f"the bundle has no checkpoint {checkpoint!r}")
        return info.get("fallback") or checkpoint

    # ------------------------------------------------------------------ predict
    def predict_summary(self, checkpoint: str, summary: dict[str, Any]) -> dict[str, Any]:
        """Verdict for one checkpoint from its summary (see :func:`checkpoint_summary`)."""
        name = self.model_for(checkpoint)
        x = self.spec(name).from_summary(summary).reshape(1, -1)
        p = self.models[name].p_failure(x)
        failure = p >= 0.5
        pattern = None
        if failure and self.failure_model is not None and summary.get("pattern"):
            pattern = self.failure_pattern(summary["pattern"])
        return {"checkpoint": checkpoint, "verdict": "failure" if failure else "success",
                "p_failure": round(p, 6), "failure_class": pattern}

    def failure_pattern(self, features: list[float]) -> str:
        """The failure class of a trial's pattern features (the last few are remembered: a
        trial's checkpoints share them)."""
        key = tuple(features)
        if key not in self._pattern_cache:
            if len(self._pattern_cache) >= 8:
                self._pattern_cache.clear()
            self._pattern_cache[key] = self.failure_model.predict_features(np.asarray(key))
        return self._pattern_cache[key]

    def warm_up(self) -> None:
        """Run every classifier once on zeros, so the first verdict does not pay for
        scikit-learn's lazy set-up (several ms)."""
        for m in self.models.values():
            m.p_failure(np.zeros(m.model_.n_features_in_))
        if self.failure_model is not None:
            self.failure_model.predict_features(
                np.zeros(self.failure_model.classifier.n_features_in_))

    def predict_checkpoint(self, checkpoint: str, enc, pattern) -> dict[str, Any]:
        """Verdict for one checkpoint from its (prefix) encoding and the pattern features."""
        return self.predict_summary(checkpoint, checkpoint_summary(enc, pattern))

    def predict_trial(self, trial: Trial | EncodedTrial, anytime: bool = True
                      ) -> list[dict[str, Any]]:
        """One verdict per checkpoint reached, in time order (``end`` last); with
        ``anytime`` (and an anytime model in the bundle) the trial's alarm, if one fires, as a
        record of its own (``"checkpoint": "alarm"``, message time ``t``) placed by time."""
        et = trial if isinstance(trial, EncodedTrial) else EncodedTrial.of(trial, self.config)
        out = []
        for name, cp in et.checkpoints.items():
            v = {"trial": et.trial.id, **self.predict_checkpoint(name, cp.encoding, et.pattern)}
            out.append((float(et.trial.t[cp.n_samples - 1]), v))  # its last sample
        alarm = self.anytime_alarm(et.trial) if anytime else None
        if alarm is not None:  # where the monitor raises it: before the verdict of the state
            # holding its grid time, and before the trial-end pair (last state, end)
            final = len(out) - 2
            at = alarm["t"] + float(et.trial.t[0])
            k = next(j for j, (t, _) in enumerate(out) if t >= at or j >= final)
            out.insert(k, (alarm["t"], alarm))
        return [v for _, v in out]

    def anytime_alarm(self, trial: Trial) -> dict[str, Any] | None:
        """The anytime alarm of a whole trial as the online monitor raises it, or None."""
        if self.anytime is None:
            return None
        table = prefix_table(trial, self.config, self.anytime.eval_period, cache_dir=None)
        # row by row, as the online monitor scores them (a batch may round differently)
        p = [float(self.anytime.p_failure_rows(x)[0]) for x in table.X]
        j = self.anytime.policy.first_alarm(p)
        if j is None:
            return None
        return alarm_record(trial.id, float(table.times[j]) - table.t0, float(p[j]))

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> str:
        """Write the bundle; returns the file's SHA-256."""
        buf = io.BytesIO()
        joblib.dump({"models": self.models, "failure_model": self.failure_model,
                     "anytime": self.anytime}, buf)
        payload = buf.getvalue()
        meta = dict(self.meta, payload_sha256=hashlib.sha256(payload).hexdigest())
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        # metadata as canonical JSON: pickling a dict's strings depends on object identity,
        # which would make the file differ between identical trainings
        top = {"format": FORMAT, "meta_json": json.dumps(meta, sort_keys=True),
               "payload": payload}
        joblib.dump(top, path, compress=3)
        self.meta = meta
        self.file_sha256 = hashlib.sha256(path.read_bytes()).hexdigest()
        return self.file_sha256


def alarm_record(trial: str, t: float, p: float) -> dict[str, Any]:
    """An anytime alarm in the ``rcbht predict`` schema (``t``: message time of the alarm,
    seconds from the trial's first sample)."""
    return {"trial": trial, "checkpoint": "alarm", "verdict": "failure",
            "p_failure": round(p, 6), "failure_class": None, "t": round(t, 9)}


def default_model_path() -> Path:
    """The bundle shipped inside the package."""
    return Path(str(resources.files("rcbht_monitor") / "data" / DEFAULT_MODEL))


def load_bundle(path: str | Path | None = None) -> ModelBundle:
    """Load and validate a bundle (``None``: the shipped default). Refuses a bundle that does
    not fit this code, with a message that says which check failed and how to fix it."""
    path = Path(path) if path else default_model_path()
    if not path.is_file():
        raise ModelBundleError(f"model bundle not found: {path} (train one with `rcbht train "
                               "DATASET... -o MODEL`, or leave the model unset for the default)")
    raw = path.read_bytes()
    try:
        top = joblib.load(io.BytesIO(raw))
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means a broken file
        why = f"{type(exc).__name__}: {exc}"
        raise ModelBundleError(f"model bundle {path} is truncated or corrupt ({why}); retrain "
                               "or re-download it") from None
    if not isinstance(top, dict) or top.get("format") != FORMAT:
        found = top.get("format") if isinstance(top, dict) else type(top).__name__
        raise ModelBundleError(f"{path} is not an rcbht model bundle of format {FORMAT} "
                               f"(found {found!r}); train one with `rcbht train`")
    try:
        meta, payload = json.loads(top["meta_json"]), top["payload"]
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelBundleError(f"model bundle {path} has no readable metadata ({exc}); "
                               "retrain it with `rcbht train`") from None
    if hashlib.sha256(payload).hexdigest() != meta.get("payload_sha256"):
        raise ModelBundleError(f"model bundle {path} is corrupt: payload SHA-256 does not match "
                               "its metadata; retrain or re-download it")
    _check_compatible(meta, path)
    inner = joblib.load(io.BytesIO(payload))
    return ModelBundle(meta, inner["models"], inner["failure_model"], inner.get("anytime"),
                       hashlib.sha256(raw).hexdigest(), str(path))


def _check_compatible(meta: dict[str, Any], path: Path) -> None:
    libs = meta.get("libraries", {})
    mine = library_versions()
    for lib in ("scikit-learn", "numpy"):
        theirs, ours = libs.get(lib, "?"), mine[lib]
        if theirs.split(".")[:2] != ours.split(".")[:2]:
            raise ModelBundleError(
                f"model bundle {path} was trained with {lib} {theirs}, this is {ours}: pickled "
                f"models are not portable across versions; retrain it with `rcbht train` here "
                f"or install {lib}=={theirs}")
    profile = meta.get("taxonomy_profile")
    try:
        cfg = load_config(profile)
    except ValueError as exc:
        raise ModelBundleError(f"model bundle {path}: {exc}") from None
    if meta.get("taxonomy_sha256") != taxonomy_fingerprint(cfg):
        raise ModelBundleError(
            f"model bundle {path} was trained with other taxonomy constants for profile "
            f"{profile!r} than config/taxonomy.yaml holds now; retrain it with `rcbht train`")
    anytime = meta.get("anytime")
    if anytime and anytime.get("features") != FEATURES_VERSION:
        raise ModelBundleError(
            f"model bundle {path}: its anytime model uses features {anytime.get('features')!r}, "
            f"this version computes {FEATURES_VERSION!r}; retrain it with `rcbht train`")
    for name, info in meta.get("checkpoints", {}).items():
        spec = FeatureSpec.from_dict(info["spec"])
        if info.get("feature_names_sha256") != _names_sha(spec.names(cfg.axes)):
            raise ModelBundleError(
                f"model bundle {path}: the feature layout of checkpoint {name!r} differs from "
                "this version's; retrain it with `rcbht train`")


# ---------------------------------------------------------------------------- training

def _xy(encoded: list[EncodedTrial], checkpoint: str, spec: FeatureSpec
        ) -> tuple[np.ndarray, np.ndarray]:
    rows = [(spec.vector(e.checkpoints[checkpoint].encoding), label_of(e.trial))
            for e in encoded if checkpoint in e.checkpoints]
    if not rows:
        return np.empty((0, 0)), np.empty(0, int)
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


def _fingerprint(encoded: list[EncodedTrial]) -> str:
    h = hashlib.sha256()
    for e in encoded:
        h.update(e.trial.id.encode())
        h.update(np.ascontiguousarray(e.trial.wrench).tobytes())
    return h.hexdigest()


def train_bundle(encoded: list[EncodedTrial], cfg: TaxonomyConfig, seed: int = 0,
                 specs: dict[str, FeatureSpec] | None = None, search: bool = True,
                 failure_classes: bool = True, anytime: bool = True,
                 anytime_cache: str | Path | None = None,
                 progress: Callable[[Iterable], Iterable] = lambda it: it) -> ModelBundle:
    """Train one classifier per checkpoint (``end`` is required; a checkpoint with fewer than
    ``MIN_PER_CLASS`` trials of a class falls back to the ``end`` classifier)."""
    specs = specs or DEFAULT_SPECS
    models: dict[str, CheckpointClassifier] = {}
    info: dict[str, dict[str, Any]] = {}
    for name in progress(CHECKPOINTS):
        spec = specs[name]
        X, y = _xy(encoded, name, spec)
        counts = {"success": int((y == 0).sum()), "failure": int((y == 1).sum())}
        entry = {"spec": spec.to_dict(), "trained_on": counts,
                 "feature_names_sha256": _names_sha(spec.names(cfg.axes)), "fallback": None}
        if min(counts.values()) >= MIN_PER_CLASS or (name == "end" and min(counts.values())):
            clf = CheckpointClassifier(seed, search).fit(X, y)
            models[name] = clf
            entry["params"] = {k: v for k, v in clf.params_.items()}
        elif name == "end":
            raise ValueError(f"training needs successes and failures; got {counts}")
        else:
            entry["fallback"] = "end"
        info[name] = entry
    for entry in info.values():  # a fallback uses the end checkpoint's spec
        if entry["fallback"]:
            entry["spec"] = info["end"]["spec"]
            entry["feature_names_sha256"] = info["end"]["feature_names_sha256"]
    failure_model = FailurePatternModel.train(encoded, seed) if failure_classes else None
    prefix_model = _train_anytime(encoded, cfg, seed, anytime_cache) if anytime else None
    meta = {
        "format": FORMAT,
        "taxonomy_profile": cfg.profile.name,
        "taxonomy_sha256": taxonomy_fingerprint(cfg),
        "axes": list(cfg.axes),
        "checkpoints": info,
        "failure_classes": failure_model.summary() if failure_model else None,
        "anytime": prefix_model.summary() if prefix_model else None,
        "libraries": library_versions(),
        "training": {"trials": len(encoded),
                     "datasets": dict(sorted(Counter(e.trial.dataset for e in encoded).items())),
                     "outcomes": dict(sorted(Counter(e.trial.outcome for e in encoded).items())),
                     "seed": seed, "data_sha256": _fingerprint(encoded)},
    }
    return ModelBundle(meta, models, failure_model, prefix_model, _config=cfg)


def _train_anytime(encoded: list[EncodedTrial], cfg: TaxonomyConfig, seed: int,
                   cache: str | Path | None) -> PrefixModel:
    """The anytime scorer on the prefixes of every training trial (policy by inner CV)."""
    tables = prefix_tables([e.trial for e in encoded], cfg.profile.name, cache_dir=cache)
    return PrefixModel(seed=seed, profile=cfg.profile.name).fit(tables)
