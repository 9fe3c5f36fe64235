"""Articulated parts (doors, drawers) from time-series surface correspondence in depth images."""

from headrig.modelers.articulated.modeler import ArticulatedModeler

__all__ = ["ArticulatedModeler"]
