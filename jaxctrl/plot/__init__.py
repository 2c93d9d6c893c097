"""Figures, one module per family; matplotlib (Agg) is imported only when a figure is drawn.

- :mod:`~jaxctrl.plot.response`: :func:`step_response`, :func:`response_comparison`;
- :mod:`~jaxctrl.plot.tuning`: :func:`tuning_curves` of a tuning run;
- :mod:`~jaxctrl.plot.sweep`: :func:`stability_map` of a sweep dataset;
- :mod:`~jaxctrl.plot.analysis`: :func:`root_locus`, :func:`bode`, :func:`nyquist`,
  :func:`phase_portrait`, :func:`task_portrait`, :func:`spring_gallery`,
  :func:`pendulum_gallery` of the linear analysis.

Every figure function takes ``path``: given, the PNG is written there and the path returned;
otherwise the figure is returned. The quantities drawn are computed by :mod:`jaxctrl.analysis`,
:mod:`jaxctrl.sweeps` and the rollouts; these modules choose frames, levels and labels.
"""

from jaxctrl.plot.analysis import (
    bode,
    nyquist,
    pendulum_gallery,
    phase_portrait,
    root_locus,
    spring_gallery,
    task_portrait,
)
from jaxctrl.plot.response import response_comparison, step_response
from jaxctrl.plot.sweep import stability_map
from jaxctrl.plot.tuning import tuning_curves

__all__ = [
    "bode",
    "nyquist",
    "pendulum_gallery",
    "phase_portrait",
    "response_comparison",
    "root_locus",
    "spring_gallery",
    "stability_map",
    "step_response",
    "task_portrait",
    "tuning_curves",
]
