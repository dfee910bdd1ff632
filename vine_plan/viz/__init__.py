"""Figures (matplotlib, imported lazily with an actionable message when missing), one module
per figure kind: :mod:`.plans` (grasp, task and delivery plans, one layout), :mod:`.runs`
(run logs), :mod:`.maps` (finger and grasp maps); :mod:`.common` and :mod:`.robot2d` are
what they share."""

from vine_plan.viz.common import FIGURE_FORMATS, check_figure_path, save_figure
from vine_plan.viz.maps import maps_figure
from vine_plan.viz.plans import delivery_figure, grasp_figure, plan_figure
from vine_plan.viz.runs import run_figure

__all__ = [
    "FIGURE_FORMATS",
    "check_figure_path",
    "delivery_figure",
    "grasp_figure",
    "maps_figure",
    "plan_figure",
    "run_figure",
    "save_figure",
]
