"""walking_placo: PlaCo's walk pattern generator (footstep planner + LIPM) + whole-body IK.

The alternative to ``walking_mpc`` with the same ports: subscribes ``cmd/com_velocity``,
``joint_states``, optionally ``ground_truth/torso_pose`` and ``sim/events``; publishes
``joint_targets``. PlaCo plans with its own solver (no ``qp_backend``); the plan's length
and replanning period are its parameters (the other settings are the ones measured to
walk this model: vmrt.locomotion.placo_gait).
"""

from __future__ import annotations

from pydantic import Field

from vmrt.plugin import plugin
from vmrt_plugins.walking import INPUTS, OUTPUTS, WalkingParams, nao_controller, run_walking


class PlacoWalkingParams(WalkingParams):
    """Parameters of ``walking_placo``."""

    n_steps: int = Field(4, ge=2, le=8, description="steps in PlaCo's repetitive plan (12 overruns a 10 ms tick)")
    replan_period: float = Field(0.1, gt=0, le=1.0, description="s between replans (when PlaCo allows one)")


def make_controller(params: PlacoWalkingParams):
    """PlaCo's walk on the vmrt Nao."""
    from vmrt.locomotion.placo_gait import PlacoGait, PlacoGaitParams
    from vmrt_sim.model import NAO_URDF

    gait = PlacoGait(str(NAO_URDF), PlacoGaitParams(dt=1.0 / params.rate_hz, n_steps=params.n_steps,
                                                    replan_period=params.replan_period))
    return nao_controller(gait, params)


@plugin(name="walking_placo", inputs=INPUTS, outputs=OUTPUTS, params=PlacoWalkingParams)
def run(node, params: PlacoWalkingParams) -> None:
    """Velocity reference -> PlaCo footsteps and CoM -> joint targets (PlaCo IK)."""
    run_walking(node, params, make_controller(params))
