"""The original tool's text output format: write it, and read it back for comparisons."""

from __future__ import annotations

from pathlib import Path

from rcbht_monitor.taxonomy.behaviors import Behavior, mc_code_name
from rcbht_monitor.taxonomy.composites import MotionComposite
from rcbht_monitor.taxonomy.encoder import Encoding
from rcbht_monitor.taxonomy.primitives import Primitive

LAYER_FILES = {
    "segments": ("Segments", "Segement_{ax}.txt"),
    "composites": ("Composites", "Composites_{ax}.txt"),
    "behaviors": ("llBehaviors", "llBehaviors_{ax}.txt"),
}
HLB_FILE = ("hlBehaviors", "hlBehaviors.txt")


def _f(x: float) -> str:
    return f"{x:.5f}"


def _block(width: int, rows: list[tuple[str, object]]) -> str:
    """One block of ``label : value`` lines, labels padded to ``width``, and a blank line."""
    return "".join(f"{label:<{width}}: {value}\n" for label, value in rows) + "\n"


def segment_block(i: int, p: Primitive) -> str:
    return _block(10, [("Iteration", i), ("Average", _f(p.avg)), ("Max Val", _f(p.max)),
                       ("Min Val", _f(p.min)), ("Start", _f(p.t_start)),
                       ("Finish", _f(p.t_end)), ("Gradient", _f(p.gradient)),
                       ("Grad Label", f"{p.label}  ")])


def composite_block(i: int, m: MotionComposite) -> str:
    return _block(14, [("Iteration", i), ("Label", m.label), ("Average Val", _f(m.avg)),
                       ("RMS Val", _f(m.max)), ("Amplitude Val", _f(m.amp)),
                       ("Label 1", m.label1), ("Label 2", m.label2),
                       *_times(m)])


def behavior_block(i: int, b: Behavior) -> str:
    return _block(14, [("Iteration", i), ("CompLabel", b.label),
                       ("averageVal1", _f(b.avg1)), ("averageVal2", _f(b.avg2)),
                       ("AVG_MAG_VAL", _f(b.avg)), ("rmsVal1", _f(b.max1)),
                       ("rmsVal2", _f(b.max2)), ("AVG_RMS_Val", _f(b.max)),
                       ("amplitudeVal1", _f(b.amp1)), ("amplitudeVal2", _f(b.amp2)),
                       ("AVG_AMP_VAL", _f(b.amp)), ("Label 1", mc_code_name(b.mc1)),
                       ("Label 2", mc_code_name(b.mc2)), *_times(b)])


def _times(x: MotionComposite | Behavior) -> list[tuple[str, str]]:
    return [("t1Start", _f(x.t1_start)), ("t1End", _f(x.t1_end)),
            ("t2Start", _f(x.t2_start)), ("t2End", _f(x.t2_end)), ("tAvgIndex", _f(x.t_avg))]


def write_reference(enc: Encoding, out: str | Path) -> list[Path]:
    """Write the four layer folders of the original tool under ``out``; returns the files."""
    out = Path(out)
    written = []
    writers = {"segments": segment_block, "composites": composite_block,
               "behaviors": behavior_block}
    for layer, (folder, pattern) in LAYER_FILES.items():
        (out / folder).mkdir(parents=True, exist_ok=True)
        for ax, lay in enc.axes.items():
            rows = getattr(lay, layer)
            path = out / folder / pattern.format(ax=ax)
            path.write_text("".join(writers[layer](i + 1, r) for i, r in enumerate(rows)))
            written.append(path)
    (out / HLB_FILE[0]).mkdir(parents=True, exist_ok=True)
    hlb = out / HLB_FILE[0] / HLB_FILE[1]
    hlb.write_text("".join(f"{v}\t" for v in enc.hlb))
    written.append(hlb)
    return written


def read_blocks(path: str | Path) -> list[dict[str, str]]:
    """Read a layer file: one dict per block, ``key : value`` split on the first colon."""
    blocks: list[dict[str, str]] = []
    current: dict[str, str] = {}
    for line in Path(path).read_text().splitlines():
        if not line.strip():
            if current:
                blocks.append(current)
                current = {}
            continue
        key, _, value = line.partition(":")
        current[key.strip()] = value.strip()
    if current:
        blocks.append(current)
    return blocks


def read_hlb(path: str | Path) -> list[int]:
    """Read ``hlBehaviors.txt``: tab-separated integers."""
    return [int(v) for v in Path(path).read_text().split()]
