"""gt_twin: digital twin of a GE PG9171E single-shaft heavy-duty gas turbine.

The numba on-disk cache is keyed on the model sources (see :mod:`gt_twin.model`).
"""

__version__ = "0.3.0"
