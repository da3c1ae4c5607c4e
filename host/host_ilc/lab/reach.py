"""Reachability before trial 1: the predicted floor of a trajectory on the nominal plant, and the refusal of
one that is clearly out of reach (:mod:`host_ilc.learning.best_input` does the solving)."""

from __future__ import annotations

import numpy as np

from host_ilc.errors import HostILCError
from host_ilc.learning.best_input import OUT_OF_REACH_PERCENT, BestInput, best_input
from host_ilc.robot.params import DEAParams
from host_ilc.robot.playback import Playback


class OutOfReachError(HostILCError, ValueError):
    """A trajectory whose predicted floor is so high that learning it is pointless (``--force`` plays it anyway)."""


def playback_for(config, params: DEAParams) -> Playback:
    """The device's playback for a robot configuration (None: the defaults), capped at the plant's Vmax."""
    return Playback.default(params.v_max) if config is None else Playback.of(config, params.v_max)


def predict_floor(params: DEAParams, y_d: np.ndarray, playback: Playback) -> BestInput:
    """The best table for ``y_d`` (cm at the knots) on ``params``: its MAER is the floor there."""
    return best_input(params, np.asarray(y_d, dtype=float), playback)


def check_reach(result: BestInput, trajectory: str, plant: str, force: bool) -> None:
    """Refuse a trajectory whose floor exceeds :data:`OUT_OF_REACH_PERCENT` unless ``force``."""
    if force or not (result.maer > OUT_OF_REACH_PERCENT):
        return
    worst = max(result.stretches, key=lambda s: s.max_error_cm, default=None)
    why = "" if worst is None else f" (worst {worst.start_s:.2f}–{worst.end_s:.2f} s: {worst.words})"
    raise OutOfReachError(
        f"trajectory {trajectory} is out of reach of plant {plant}: the best any table can do is "
        f"{result.maer:.1f} % MAER{why}. Lower its amplitude or slow it down (host-ilc plan shows where), or "
        "play it anyway with --force"
    )
