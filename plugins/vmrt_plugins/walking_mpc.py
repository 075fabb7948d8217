"""walking_mpc: the Herdt 2010 walking MPC (automatic footsteps, a swappable QP solver) +
PlaCo whole-body IK.

Subscribes ``cmd/com_velocity`` (m.VelocityCommand, robot frame), ``joint_states``,
optionally ``ground_truth/torso_pose`` (enables the velocity feedback) and
``sim/events`` (a ``reset`` resets the gait); publishes ``joint_targets`` at ``rate_hz``.
No reference for ``timeout`` s: steps in place, then stands. See docs/locomotion.md.
"""

from __future__ import annotations

from pydantic import Field, field_validator

from vmrt.plugin import plugin
from vmrt_plugins.walking import INPUTS, OUTPUTS, WalkingParams, nao_controller, run_walking


class MpcWalkingParams(WalkingParams):
    """Parameters of ``walking_mpc``."""

    qp_backend: str = Field("piqp", description="QP solver of the MPC: 'piqp', 'qpsolvers:<solver>' "
                            "or a registered backend (`vmrt plugins` lists them)")

    @field_validator("qp_backend")
    @classmethod
    def _installed(cls, v: str) -> str:
        from vmrt.errors import VmrtError
        from vmrt.locomotion.qp import check_backend_name

        try:  # a typo is caught by `vmrt check`, not by a crash-looping node
            check_backend_name(v)
        except VmrtError as e:
            raise ValueError(str(e)) from None
        return v


def make_controller(params: MpcWalkingParams):
    """The Herdt MPC gait with ``params.qp_backend`` on the vmrt Nao."""
    from vmrt.locomotion.gait import GaitParams, MpcGait

    return nao_controller(MpcGait(GaitParams(dt=1.0 / params.rate_hz), backend=params.qp_backend), params)


@plugin(name="walking_mpc", inputs=INPUTS, outputs=OUTPUTS, params=MpcWalkingParams)
def run(node, params: MpcWalkingParams) -> None:
    """Velocity reference -> footsteps (MPC over a QP) -> joint targets (PlaCo IK)."""
    run_walking(node, params, make_controller(params))
