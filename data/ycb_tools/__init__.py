"""ycb_tools: the YCB-Video data layer (registry, reader, writer, checks, training samples)."""

from ycb_tools import registry
from ycb_tools.errors import YCBFormatError

__all__ = ["YCBFormatError", "registry"]
