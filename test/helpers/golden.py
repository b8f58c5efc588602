"""Compare an encoding with the original tool's reference files (the golden oracle)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rcbht_monitor.io.reference_format import HLB_FILE, LAYER_FILES, read_blocks, read_hlb
from rcbht_monitor.taxonomy.encoder import Encoding

# keys compared exactly (labels, times) and numerically (values), per layer
_EXACT = {
    "segments": ("Grad Label", "Start", "Finish"),
    "composites": ("Label", "Label 1", "Label 2", "t1Start", "t1End", "t2Start", "t2End",
                   "tAvgIndex"),
    "behaviors": ("CompLabel", "t1Start", "t1End", "t2Start", "t2End", "tAvgIndex"),
}
_VALUES = {
    "segments": ("Average", "Max Val", "Min Val", "Gradient"),
    "composites": ("Average Val", "RMS Val", "Amplitude Val"),
    "behaviors": ("averageVal1", "averageVal2", "AVG_MAG_VAL", "rmsVal1", "rmsVal2",
                  "AVG_RMS_Val", "amplitudeVal1", "amplitudeVal2", "AVG_AMP_VAL"),
}
TIME_KEYS = {"Start", "Finish", "t1Start", "t1End", "t2Start", "t2End", "tAvgIndex"}


@dataclass
class LayerMatch:
    """Block-by-block agreement of one layer file."""

    blocks: int = 0
    expected: int = 0
    matched: int = 0
    first_mismatch: str | None = None

    @property
    def exact(self) -> bool:
        return self.blocks == self.expected == self.matched


@dataclass
class TrialMatch:
    layers: dict[str, dict[str, LayerMatch]] = field(default_factory=dict)
    hlb_ok: bool = False
    hlb: tuple[list[int], list[int]] = ([], [])

    @property
    def exact(self) -> bool:
        return self.hlb_ok and all(m.exact for ax in self.layers.values() for m in ax.values())


def _block_diff(ours: dict[str, str], ref: dict[str, str], layer: str, tol: float) -> str | None:
    for key in _EXACT[layer]:
        a, b = ours.get(key), ref.get(key)
        if key in TIME_KEYS:
            if abs(float(a) - float(b)) > 1e-9:
                return f"{key}: ours {a} ref {b}"
        elif a != b:
            return f"{key}: ours {a} ref {b}"
    for key in _VALUES[layer]:
        if abs(float(ours[key]) - float(ref[key])) > tol:
            return f"{key}: ours {ours[key]} ref {ref[key]}"
    return None


def compare(enc: Encoding, ref_dir: str | Path, written_dir: str | Path,
            tol: float = 1.5e-5) -> TrialMatch:
    """Compare the reference files we wrote (``written_dir``) with the original's."""
    ref_dir, written_dir = Path(ref_dir), Path(written_dir)
    out = TrialMatch()
    for layer, (folder, pattern) in LAYER_FILES.items():
        for ax in enc.axes:
            ours = read_blocks(written_dir / folder / pattern.format(ax=ax))
            ref = read_blocks(ref_dir / folder / pattern.format(ax=ax))
            m = LayerMatch(len(ours), len(ref))
            for k, (a, b) in enumerate(zip(ours, ref)):
                diff = _block_diff(a, b, layer, tol)
                if diff is None:
                    m.matched += 1
                elif m.first_mismatch is None:
                    m.first_mismatch = f"block {k + 1}: {diff}"
            out.layers.setdefault(layer, {})[ax] = m
    ours_h = read_hlb(written_dir / HLB_FILE[0] / HLB_FILE[1])
    ref_h = read_hlb(ref_dir / HLB_FILE[0] / HLB_FILE[1])
    out.hlb, out.hlb_ok = (ours_h, ref_h), ours_h == ref_h
    return out
