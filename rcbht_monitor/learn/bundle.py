"""The model bundle: one classifier per checkpoint with its decision thresholds and novelty
reference (:mod:`~rcbht_monitor.learn.uncertainty`: outcome success, failure or uncertain),
the failure-pattern model and the anytime model as plain arrays, plus the feature layout, the
taxonomy profile, versions and SHA-256s. A checkpoint may decide success-only instead
(:mod:`~rcbht_monitor.learn.success_only`: no classifier, its successes' rows and thresholds;
format :data:`FORMAT_SUCCESS_ONLY`); every verdict says which kind of decision made it.

A bundle file is a zip of ``meta.json`` and one ``.npy`` array per fitted field (numpy's own
format, read with ``allow_pickle=False``): loading runs no code, and scoring needs numpy alone
(:mod:`rcbht_monitor.learn.scoring`); scikit-learn is needed only to train
(:mod:`rcbht_monitor.learn.training`). ``meta.json`` holds the schema version (``format``), every
scorer's parameters (``scorers``), a SHA-256 of the arrays (``payload_sha256``, checked on
load: it catches corruption) and what the bundle was trained on; the SHA-256 of the whole file
is reported with every verdict, so a verdict can be traced to the exact bundle. Loading
refuses a bundle that does not fit this code and says which field differs.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from rcbht_monitor.features.checkpoints import (
    EncodedTrial,
    checkpoint_summary,
)
from rcbht_monitor.features.counts import FeatureSpec
from rcbht_monitor.features.prefix import FEATURES_VERSION, prefix_table
from rcbht_monitor.io.trials import Trial
from rcbht_monitor.learn.scoring import Arrays, ForestScorer, PrefixScorer, SvmScorer
from rcbht_monitor.learn.success_only import SuccessOnlyDecision
from rcbht_monitor.learn.uncertainty import DecisionScorer
from rcbht_monitor.taxonomy.config import TaxonomyConfig, load_config
from rcbht_monitor.taxonomy.task import Task, TaskError, load_task, task_from_identity

FORMAT = "rcbht.model/5"  # the formats and what each added: _read
# a bundle with success-only checkpoints; supervised bundles keep FORMAT (and their bytes)
FORMAT_SUCCESS_ONLY = FORMAT + "+success-only"
FORMATS = (FORMAT, FORMAT_SUCCESS_ONLY)
# what a refused format lacks, and what this version reads instead (its refusal's words)
_REFUSED = {
    "rcbht.model/2": ("which has no field 'decision' (the uncertain outcome's thresholds and "
                      "novelty reference)", ""),
    "rcbht.model/3": ("whose field 'scorers.anytime.policy' is the ungated k-of-threshold "
                      "alarm policy", " (a contact-gated policy with 'threshold_first_state', "
                      "'threshold_later' and 'k')"),
    "rcbht.model/4": ("which has no field 'scorers.anytime.novelty' (the anytime alarm's "
                      "novelty gate and its reference rows)", ""),
}
SUPERVISED, SUCCESS_ONLY, ANYTIME = "supervised", "success-only", "anytime"  # 'decision'
DEFAULT_MODEL = "default_model.npz"
META = "meta.json"
MAX_BYTES = 256 * 2**20  # a bundle larger than this once unpacked is refused
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # fixed member times: the same bundle, the same bytes


class ModelBundleError(ValueError):
    """A bundle that cannot be used; the message says why and how to fix it."""


def taxonomy_fingerprint(cfg: TaxonomyConfig) -> str:
    """SHA-256 of every taxonomy constant and threshold of the profile."""
    prof = cfg.profile
    blob = {"axes": cfg.axes, "prim": cfg.prim, "mc": cfg.mc, "llb": cfg.llb,
            "profile": prof.name, "thresholds": prof.thresholds,
            "switch": prof.domain_switch.__dict__ if prof.domain_switch else None}
    if prof.ss_cutoff is not None:  # only then: the fingerprints of other profiles unchanged
        blob["ss_cutoff"] = prof.ss_cutoff
    if prof.noise_floor is not None:
        blob["noise_floor"] = prof.noise_floor
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=list).encode()).hexdigest()


def feature_names_sha(names: list[str]) -> str:
    """SHA-256 of a feature layout (the names, in order)."""
    return hashlib.sha256("\n".join(names).encode()).hexdigest()


@dataclass
class ModelBundle:
    """Per-checkpoint classifiers, the pattern and anytime models, and everything needed to
    check they fit this code."""

    meta: dict[str, Any]
    models: dict[str, SvmScorer]
    failure_model: ForestScorer | None = None
    anytime: PrefixScorer | None = None  # the anytime (in-state) scorer and alarm policy
    decisions: dict[str, DecisionScorer] = field(default_factory=dict)  # per classifier
    success_only: dict[str, SuccessOnlyDecision] = field(default_factory=dict)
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
            self._config = load_config(self.profile, bundle_task(self.meta))
        return self._config

    @property
    def task(self) -> Task:
        """The task the bundle was trained for."""
        return self.config.task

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
        """Verdict for one checkpoint.

        Args:
            checkpoint: the checkpoint's name.
            summary: its summary (:func:`checkpoint_summary`).

        Returns:
            ``verdict`` the classifier's side (``p_failure >= 0.5``), ``outcome`` the
            decision (success, failure or uncertain: :mod:`~rcbht_monitor.learn.uncertainty`),
            its ``novelty`` and ``uncertain_reason`` (None unless uncertain), and
            ``decision``, which kind of decision made it: ``supervised`` (the checkpoint's
            classifier) or ``success-only`` (:mod:`~rcbht_monitor.learn.success_only`:
            "unlike every success"; its ``p_failure`` is a score, 0.5 where its uncertain
            band starts).
        """
        name = self.model_for(checkpoint)
        x = self.spec(name).from_summary(summary)
        if name in self.success_only:
            p, outcome, reason, novelty = self.success_only[name].decide(x)
            kind = SUCCESS_ONLY
        else:
            p = round(self.models[name].p_failure(x), 6)
            outcome, reason, novelty = self.decisions[name].decide(p, x)
            kind = SUPERVISED
        failure = p >= 0.5
        pattern = None
        if failure and self.failure_model is not None and summary.get("pattern"):
            pattern = self.failure_pattern(summary["pattern"])
        return {"checkpoint": checkpoint, "verdict": "failure" if failure else "success",
                "p_failure": p, "failure_class": pattern, "outcome": outcome,
                "novelty": novelty, "uncertain_reason": reason, "decision": kind}

    def failure_pattern(self, features: list[float]) -> str:
        """The failure class of a trial's pattern features (the last few are remembered: a
        trial's checkpoints share them)."""
        key = tuple(features)
        if key not in self._pattern_cache:
            if len(self._pattern_cache) >= 8:
                self._pattern_cache.clear()
            self._pattern_cache[key] = self.failure_model.predict(np.asarray(key))
        return self._pattern_cache[key]

    def warm_up(self) -> None:
        """Run every scorer once on zeros, so the first verdict pays no first-call costs."""
        for name, m in self.models.items():
            m.p_failure(np.zeros(m.n_features))
            self.decisions[name].decide(0.0, np.zeros(m.n_features))
        for d in self.success_only.values():
            d.decide(np.zeros(d.n_features))
        if self.failure_model is not None:
            self.failure_model.predict(np.zeros(self.failure_model.n_features))
        if self.anytime is not None:
            self.anytime.p_failure_rows(np.zeros(self.anytime.model.n_features))

    def predict_checkpoint(self, checkpoint: str, enc, pattern) -> dict[str, Any]:
        """Verdict for one checkpoint from its (prefix) encoding and the pattern features."""
        return self.predict_summary(checkpoint, checkpoint_summary(enc, pattern))

    def predict_trial(self, trial: Trial | EncodedTrial, anytime: bool = True
                      ) -> list[dict[str, Any]]:
        """One verdict per checkpoint reached, in time order (``end`` last).

        Args:
            trial: the trial (encoded with the bundle's taxonomy when it is a :class:`Trial`).
            anytime: with an anytime model in the bundle, also the trial's alarm, if one
                fires, as a record of its own (``"checkpoint": "alarm"``, message time ``t``)
                placed by time.
        """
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
        policy = self.anytime.policy
        j = policy.first_alarm_table(table, p)
        if j is None:
            return None
        gate = policy.novelty_gate
        novelty = gate.score(table.X[j]) if gate is not None else None
        return alarm_record(trial.id, float(table.times[j]) - table.t0, float(p[j]), novelty)

    # ------------------------------------------------------------------ persistence
    def parts(self) -> tuple[dict[str, Any], Arrays]:
        """Every scorer's parameters (by array prefix) and arrays."""
        params: dict[str, Any] = {}
        arrays: Arrays = {}
        named: list[tuple[str, Any]] = [(f"checkpoint/{k}", m) for k, m in self.models.items()]
        named += [(f"decision/{k}", d) for k, d in self.decisions.items()]
        named += [(f"success-only/{k}", d) for k, d in self.success_only.items()]
        named += [("pattern", self.failure_model), ("anytime", self.anytime)]
        for prefix, scorer in named:
            if scorer is not None:
                params[prefix], a = scorer.parts(prefix)
                arrays.update(a)
        return params, arrays

    def save(self, path: str | Path) -> str:
        """Write the bundle; returns the file's SHA-256."""
        params, arrays = self.parts()
        blobs = {f"{k}.npy": _npy(v) for k, v in sorted(arrays.items())}
        meta = dict(self.meta, format=FORMAT_SUCCESS_ONLY if self.success_only else FORMAT,
                    scorers=params,
                    payload_sha256=_payload_sha(blobs))
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(path, "w") as zf:
            for name, data in [(META, json.dumps(meta, indent=1, sort_keys=True).encode()),
                               *blobs.items()]:
                info = zipfile.ZipInfo(name, _ZIP_TIME)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, data)
        self.meta = meta
        self.file_sha256 = hashlib.sha256(path.read_bytes()).hexdigest()
        return self.file_sha256


def _npy(a: np.ndarray) -> bytes:
    """An array as ``.npy`` bytes, little-endian, no object dtype."""
    a = np.asarray(a)
    a = a.astype(a.dtype.newbyteorder("<")) if a.dtype.byteorder == ">" else a
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def _payload_sha(blobs: Mapping[str, bytes]) -> str:
    h = hashlib.sha256()
    for name in sorted(blobs):
        h.update(name.encode() + b"\0" + hashlib.sha256(blobs[name]).digest())
    return h.hexdigest()


def alarm_record(trial: str, t: float, p: float, novelty: float | None = None
                 ) -> dict[str, Any]:
    """An anytime alarm in the ``rcbht predict`` schema.

    Args:
        trial: the trial's id.
        t: message time of the alarm, s from the trial's first sample.
        p: its ``p_failure``.
        novelty: its prefix's novelty, from the gate (None: no gate).
    """
    return {"trial": trial, "checkpoint": "alarm", "verdict": "failure",
            "p_failure": round(p, 6), "failure_class": None, "outcome": "failure",
            "novelty": novelty, "uncertain_reason": None, "decision": ANYTIME,
            "t": round(t, 9)}


def default_model_path() -> Path:
    """The bundle shipped inside the package."""
    return Path(str(resources.files("rcbht_monitor") / "data" / DEFAULT_MODEL))


def bundle_task(meta: dict[str, Any]) -> Task:
    """The task recorded in a bundle's metadata (none recorded: the default task)."""
    if "task" not in meta:
        return load_task()
    if not isinstance(meta["task"], dict):
        raise TaskError("field 'task' must be the task's record (name, states, ...)")
    return task_from_identity(meta["task"])


def load_bundle(path: str | Path | None = None, task: str | Path | Task | None = None
                ) -> ModelBundle:
    """Load and validate a bundle.

    Args:
        path: the bundle file (None: the shipped default).
        task: check that the bundle was trained for this task (None: no check).

    Raises:
        ModelBundleError: a bundle that is missing, corrupt, of another format, of another
            task, or does not fit this code; the message names the check or field and how
            to fix it.
    """
    path = Path(path) if path else default_model_path()
    if not path.is_file():
        what = "is a folder, not a" if path.is_dir() else "not found:"
        raise ModelBundleError(f"model bundle {what} {path} (train one with `rcbht train "
                               "DATASET... -o MODEL.npz`, or leave the model unset for the "
                               "default)")
    raw = path.read_bytes()
    meta, arrays = _read(path, raw)
    _check_compatible(meta, arrays, path)
    if task is not None:
        _check_task(meta, load_task(task), path)
    try:
        bundle = _scorers(meta, arrays)
    except ValueError as exc:
        raise ModelBundleError(f"model bundle {path}: {exc}; retrain it with `rcbht train`"
                               ) from None
    bundle.file_sha256, bundle.path = hashlib.sha256(raw).hexdigest(), str(path)
    return bundle


def _read(path: Path, raw: bytes) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The metadata and arrays of a bundle file, their integrity checked.

    The bundle formats (``meta.json`` ``format``), what each added, and whether this version
    reads it; a refused one is named with what it lacks (``_REFUSED``):

    ==============================  ==================================================  ====
    format                          added                                               read
    ==============================  ==================================================  ====
    ``rcbht.model/1``               the first bundle, a pickle                          no
    ``rcbht.model/2``               plain arrays: a zip of ``meta.json`` and ``.npy``   no
    ``rcbht.model/3``               ``decision``: the uncertain outcome's thresholds    no
                                    and novelty reference
    ``rcbht.model/4``               ``scorers.anytime.policy`` the contact-gated,       no
                                    per-state policy (``threshold_first_state``,
                                    ``threshold_later``, ``k``)
    ``rcbht.model/5``               ``scorers.anytime.novelty``: the anytime alarm's    yes
                                    novelty gate and its reference rows
    ``rcbht.model/5+success-only``  success-only checkpoints                            yes
                                    (``success-only/<checkpoint>``); a reader of
                                    ``rcbht.model/5`` alone refuses it, naming it
    ==============================  ==================================================  ====

    Raises:
        ModelBundleError: a pickle, a refused or unknown format, a file that is no zip of
            ``meta.json`` and plain arrays, one that unpacks to more than ``MAX_BYTES``, or
            arrays whose SHA-256 differs from the metadata's.
    """
    if raw[:1] == b"\x80" or raw[:2] in (b"x\x9c", b"x\x01", b"x\xda"):
        raise ModelBundleError(f"{path} is a pickled bundle of an older rcbht_monitor (format "
                               f"rcbht.model/1); this version reads {FORMAT} (plain arrays, "
                               "no pickle): retrain it with `rcbht train`")
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as zf:
            infos = zf.infolist()
            if sum(i.file_size for i in infos) > MAX_BYTES:
                raise ModelBundleError(f"model bundle {path} unpacks to more than "
                                       f"{MAX_BYTES >> 20} MiB; refused")
            blobs = {i.filename: zf.read(i) for i in infos}
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, ValueError) as exc:
        if isinstance(exc, ModelBundleError):
            raise
        why = f"{type(exc).__name__}: {exc}"
        raise ModelBundleError(f"model bundle {path} is truncated or corrupt ({why}); retrain "
                               "or re-download it") from None
    try:
        meta = json.loads(blobs.pop(META))
    except (KeyError, ValueError) as exc:
        raise ModelBundleError(f"{path} is not an rcbht model bundle: no readable {META} "
                               f"({type(exc).__name__}); train one with `rcbht train`") from None
    if isinstance(meta, dict) and meta.get("format") in _REFUSED:
        lacks, instead = _REFUSED[meta["format"]]
        raise ModelBundleError(f"model bundle {path} is of format {meta['format']}, {lacks}; "
                               f"this version reads {FORMAT}{instead}: retrain it with "
                               "`rcbht train`")
    if not isinstance(meta, dict) or meta.get("format") not in FORMATS:
        found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise ModelBundleError(f"{path} is not an rcbht model bundle of format {FORMAT} "
                               f"or {FORMAT_SUCCESS_ONLY} (found {found!r}); train one with "
                               "`rcbht train`")
    if _payload_sha(blobs) != meta.get("payload_sha256"):
        raise ModelBundleError(f"model bundle {path} is corrupt: payload SHA-256 does not match "
                               "its metadata; retrain or re-download it")
    arrays = {}
    for name, data in blobs.items():
        if not name.endswith(".npy"):
            raise ModelBundleError(f"model bundle {path}: unexpected member {name!r}")
        try:
            arrays[name[:-4]] = np.load(io.BytesIO(data), allow_pickle=False)
        except ValueError as exc:
            raise ModelBundleError(f"model bundle {path}: field {name[:-4]!r} is not a plain "
                                   f"array ({exc})") from None
    return meta, arrays


def _check_task(meta: dict[str, Any], task: Task, path: Path) -> None:
    mine = bundle_task(meta)
    diffs = task.differences(mine.identity())
    if diffs:
        raise ModelBundleError(f"model bundle {path} was trained for task {mine.name!r}, which "
                               f"differs from task {task.name!r} ({task.path}) in "
                               + "; ".join(diffs) + ": train a bundle for this task with "
                               "`rcbht train --task TASK`")


def _check_compatible(meta: dict[str, Any], arrays: Mapping[str, np.ndarray],
                      path: Path) -> None:
    profile = meta.get("taxonomy_profile")
    try:
        cfg = load_config(profile, bundle_task(meta))
    except (ValueError, TypeError, KeyError, TaskError) as exc:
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
    checkpoints = meta.get("checkpoints")
    if not isinstance(checkpoints, dict) or "end" not in checkpoints:
        raise ModelBundleError(f"model bundle {path}: field 'checkpoints' must map each "
                               "checkpoint (at least 'end') to its classifier")
    for name, info in checkpoints.items():
        try:
            names = FeatureSpec.from_dict(info["spec"]).names(cfg.axes, cfg.states)
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelBundleError(f"model bundle {path}: checkpoint {name!r} has no valid "
                                   f"feature spec ({exc!r}); retrain it") from None
        if info.get("feature_names_sha256") != feature_names_sha(names):
            raise ModelBundleError(
                f"model bundle {path}: the feature layout of checkpoint {name!r} differs from "
                "this version's; retrain it with `rcbht train`")
        mean = arrays.get(f"checkpoint/{info.get('fallback') or name}/scaler/mean")
        if mean is not None and mean.shape != (len(names),):
            raise ModelBundleError(
                f"model bundle {path}: field 'checkpoint/{name}/scaler/mean' has shape "
                f"{mean.shape}, checkpoint {name!r} has {len(names)} features; retrain it")


def _scorers(meta: dict[str, Any], arrays: Mapping[str, np.ndarray]) -> ModelBundle:
    """The bundle's scorers built from its arrays (``ValueError`` naming a bad field)."""
    params = meta.get("scorers")
    if not isinstance(params, dict):
        raise ValueError("field 'scorers' is missing")
    models, decisions, success_only = {}, {}, {}
    for name, info in meta["checkpoints"].items():
        if info.get("fallback"):
            if info["fallback"] not in meta["checkpoints"]:
                raise ValueError(f"checkpoint {name!r} falls back to an unknown checkpoint")
            continue
        if info.get("decision", SUPERVISED) == SUCCESS_ONLY:
            if meta.get("format") != FORMAT_SUCCESS_ONLY:
                raise ValueError(f"checkpoint {name!r} is success-only in a bundle of format "
                                 f"{meta.get('format')!r} ({FORMAT_SUCCESS_ONLY} expected)")
            prefix = f"success-only/{name}"
            n = len(FeatureSpec.from_dict(info["spec"]).names(*_layout(meta)))
            success_only[name] = SuccessOnlyDecision.from_parts(params.get(prefix), arrays,
                                                                prefix, n)
            continue
        prefix = f"checkpoint/{name}"
        models[name] = SvmScorer.from_parts(params.get(prefix, {}), arrays, prefix)
        decisions[name] = DecisionScorer.from_parts(params.get(f"decision/{name}"), arrays,
                                                    f"decision/{name}", models[name].n_features)
    pattern = ForestScorer.from_parts(params["pattern"], arrays, "pattern") \
        if "pattern" in params else None
    anytime = PrefixScorer.from_parts(params["anytime"], arrays, "anytime") \
        if "anytime" in params else None
    return ModelBundle(meta, models, pattern, anytime, decisions=decisions,
                       success_only=success_only)


def _layout(meta: dict[str, Any]) -> tuple[list[str], list[str]]:
    """The axes and states of a bundle's task (what its feature names are made of)."""
    cfg = load_config(meta.get("taxonomy_profile"), bundle_task(meta))
    return list(cfg.axes), list(cfg.states)
