"""What ``hubopt plan`` makes of a model, in one call: the plan, the planner's prediction, the verifier's
judgement and the summary's figures (:func:`plan_and_verify`), for the command line, batches and notebooks."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..geometry.surface import Surface
from ..verify.simulate import DepthMap
from .config import Config
from .plan import Planned, plan_hub, simulate_plan
from .summary import summary
from .verification import Verified, verify_planned


@dataclass(frozen=True)
class Outcome:
    """A plan with its prediction (``depth_map``), its verification and ``figures`` (``summary.json``)."""

    planned: Planned = field(repr=False)
    depth_map: DepthMap = field(repr=False)
    verified: Verified = field(repr=False)
    figures: dict[str, Any] = field(repr=False)


def plan_and_verify(model: str | Path | None = None, config: Config = Config(), *, surface: Surface | None = None,
                    scale: float = 1.0, axis="auto", progress: bool = False, model_to_wheel=None,
                    prior=None) -> Outcome:
    """:func:`~hubopt.pipeline.plan.plan_hub`, then the planner's prediction, the verification and the summary;
    the arguments are those of ``plan_hub``."""
    planned = plan_hub(model, config, surface=surface, scale=scale, axis=axis, progress=progress,
                       model_to_wheel=model_to_wheel, prior=prior)
    depth_map = simulate_plan(planned, progress=progress)
    verified = verify_planned(planned, depth_map, progress=progress)
    return Outcome(planned, depth_map, verified, summary(planned, depth_map, verified))
