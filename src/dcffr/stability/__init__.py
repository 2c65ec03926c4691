"""Small-signal stability of the data-center frequency loop (``dcffr stability``):
``linear`` builds the loop's blocks from a scenario, ``analysis`` finds eigenvalues, margins,
the delay margin and the largest stable gain vs delay, ``outputs`` writes the files."""

from .analysis import StabilityResult, analyse, result_document
from .linear import LoopModel, loop_model

__all__ = ["LoopModel", "StabilityResult", "analyse", "loop_model", "result_document"]
