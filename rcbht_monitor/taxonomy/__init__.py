"""The Relative-Change-Based Hierarchical Taxonomy: pure Python + numpy, no ROS, no I/O
(its rule layers compiled by mypyc where the install could: see :mod:`.compiled`)."""

from pathlib import Path

from .compiled import select

COMPILED = select(__name__, Path(__file__).parent)  # True: the mypyc-compiled layers run

from .behaviors import Behavior  # noqa: E402
from .composites import MotionComposite  # noqa: E402
from .config import TaxonomyConfig, load_config  # noqa: E402
from .encoder import Encoder, Encoding, encode  # noqa: E402
from .primitives import Primitive  # noqa: E402
from .task import Task, TaskError, load_task  # noqa: E402

__all__ = ["COMPILED", "Behavior", "Encoder", "Encoding", "MotionComposite", "Primitive",
           "Task", "TaskError", "TaxonomyConfig", "encode", "load_config", "load_task"]
