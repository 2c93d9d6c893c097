"""Tuning: classical rules and the experiments behind them (:mod:`jaxctrl.tuning.rules`)."""

from jaxctrl.tuning import rules as _rules
from jaxctrl.tuning.rules import *  # noqa: F403 - the public names are rules.__all__

__all__ = list(_rules.__all__)
