"""Parameters shared by the plugins that work on a visual memory (localization, planning,
servoing, mission): declared once here, their defaults taken from the algorithm's own
parameter classes (:class:`vmrt.memory.costs.CostParams`), so a value is never written twice.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, field_validator

from vmrt.memory.costs import CostParams

_COST = CostParams()


class MemoryParams(BaseModel):
    """The memory a node works on (a folder written by ``vmrt memory build``)."""

    model_config = ConfigDict(extra="forbid")

    memory: str = Field(..., min_length=1, description="visual memory folder (`vmrt memory build`)")


class PlannerParams(BaseModel):
    """getShortestPath: the planner and the weights of eq. (1)."""

    model_config = ConfigDict(extra="forbid")

    planner: str = Field("dijkstra", description="path planner (`vmrt plugins` lists the installed ones)")
    alpha: float = Field(_COST.alpha, ge=0, le=1e6, description="eq. (1): weight of the visual term")
    beta: float = Field(_COST.beta, ge=0, le=1e6, description="eq. (1): weight of the rotation term")

    @field_validator("planner")
    @classmethod
    def _installed(cls, v: str) -> str:
        from vmrt.errors import VmrtError
        from vmrt.memory.planning import check_planner_name

        try:  # a typo is caught by `vmrt check`, not when the first plan is asked for
            check_planner_name(v)
        except VmrtError as e:
            raise ValueError(str(e)) from None
        return v

    def cost(self) -> CostParams:
        return CostParams(alpha=self.alpha, beta=self.beta)
