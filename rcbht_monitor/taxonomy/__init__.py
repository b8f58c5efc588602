"""The Relative-Change-Based Hierarchical Taxonomy: pure Python + numpy, no ROS, no I/O."""

from .behaviors import Behavior
from .composites import MotionComposite
from .config import TaxonomyConfig, load_config
from .encoder import Encoder, Encoding, encode
from .primitives import Primitive

__all__ = ["Behavior", "Encoder", "Encoding", "MotionComposite", "Primitive", "TaxonomyConfig",
           "encode", "load_config"]
