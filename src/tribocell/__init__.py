"""tribocell: computational homogenization of soft-interface friction.

Unit system (see :mod:`tribocell.units`): µm, MPa, µs; forces per unit depth in N/m.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
