"""Concrete techniques, one per module: random walks and tabulated discrete techniques."""

from misseries.techniques.random_walk import RandomWalk
from misseries.techniques.tabulated import TabulatedTechnique

__all__ = ["RandomWalk", "TabulatedTechnique"]
