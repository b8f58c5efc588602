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


def segment_block(i: int, p: Primitive) -> str:
    return (f"Iteration : {i}\nAverage   : {_f(p.avg)}\nMax Val   : {_f(p.max)}\n"
            f"Min Val   : {_f(p.min)}\nStart     : {_f(p.t_start)}\nFinish    : {_f(p.t_end)}\n"
            f"Gradient  : {_f(p.gradient)}\nGrad Label: {p.label}  \n\n")


def composite_block(i: int, m: MotionComposite) -> str:
    return (f"Iteration     : {i}\nLabel         : {m.label}\nAverage Val   : {_f(m.avg)}\n"
            f"RMS Val       : {_f(m.max)}\nAmplitude Val : {_f(m.amp)}\n"
            f"Label 1       : {m.label1}\nLabel 2       : {m.label2}\n"
            f"t1Start       : {_f(m.t1_start)}\nt1End         : {_f(m.t1_end)}\n"
            f"t2Start       : {_f(m.t2_start)}\nt2End         : {_f(m.t2_end)}\n"
            f"tAvgIndex     : {_f(m.t_avg)}\n\n")


def behavior_block(i: int, b: Behavior) -> str:
    return (f"Iteration     : {i}\nCompLabel     : {b.label}\n"
            f"averageVal1   : {_f(b.avg1)}\naverageVal2   : {_f(b.avg2)}\n"
            f"AVG_MAG_VAL   : {_f(b.avg)}\nrmsVal1       : {_f(b.max1)}\n"
            f"rmsVal2       : {_f(b.max2)}\nAVG_RMS_Val   : {_f(b.max)}\n"
            f"amplitudeVal1 : {_f(b.amp1)}\namplitudeVal2 : {_f(b.amp2)}\n"
            f"AVG_AMP_VAL   : {_f(b.amp)}\nLabel 1       : {mc_code_name(b.mc1)}\n"
            f"Label 2       : {mc_code_name(b.mc2)}\nt1Start       : {_f(b.t1_start)}\n"
            f"t1End         : {_f(b.t1_end)}\nt2Start       : {_f(b.t2_start)}\n"
            f"t2End         : {_f(b.t2_end)}\ntAvgIndex     : {_f(b.t_avg)}\n\n")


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
