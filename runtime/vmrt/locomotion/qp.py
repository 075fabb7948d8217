"""A small swappable QP backend.

Problem (dense)::

    minimize    1/2 x^T P x + q^T x
    subject to  A_eq x = b_eq
                h_l <= G x <= h_u      (entries may be +-inf)

``make_backend("piqp")`` uses piqp's native dense API (0.7: ``h_l <= Gx <= h_u``);
``make_backend("qpsolvers:<name>")`` any solver of qpsolvers (quadprog, daqp, osqp, ...).

Backends are a registry, not an ``if`` chain: :func:`register_qp_backend` adds a name
(a third-party package does it through the ``vmrt_qp_backends`` hook, see
:mod:`vmrt.hookspecs`), :func:`register_qp_family` a ``prefix:<solver>`` family whose
members it lists itself (qpsolvers' installed solvers).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from vmrt.errors import VmrtError


class QPBackend(Protocol):
    """Solves one dense QP; raises VmrtError when the solver fails."""

    name: str

    def solve(
        self,
        P: np.ndarray,
        q: np.ndarray,
        A_eq: np.ndarray | None,
        b_eq: np.ndarray | None,
        G: np.ndarray | None,
        h_l: np.ndarray | None,
        h_u: np.ndarray | None,
    ) -> np.ndarray: ...


class PiqpBackend:
    """piqp dense solver (default)."""

    name = "piqp"

    def __init__(self) -> None:
        import piqp

        self._piqp = piqp

    def solve(self, P, q, A_eq, b_eq, G, h_l, h_u):
        piqp = self._piqp
        n = P.shape[0]
        solver = piqp.DenseSolver()
        solver.settings.verbose = False
        solver.settings.compute_timings = False
        A = A_eq if A_eq is not None else np.zeros((0, n))
        b = b_eq if b_eq is not None else np.zeros(0)
        Gm = G if G is not None else np.zeros((0, n))
        lo = h_l if h_l is not None else np.full(Gm.shape[0], -np.inf)
        hi = h_u if h_u is not None else np.full(Gm.shape[0], np.inf)
        solver.setup(P, q, A, b, Gm, lo, hi)
        status = solver.solve()
        if status != piqp.PIQP_SOLVED:
            raise VmrtError(f"qp backend piqp: solver failed with status {status}")
        return np.array(solver.result.x)


class QpsolversBackend:
    """Any solver of qpsolvers (two-sided inequalities are split into ``G x <= h``)."""

    def __init__(self, solver: str) -> None:
        import qpsolvers

        if solver not in qpsolvers.available_solvers:
            raise VmrtError(
                f"qp backend 'qpsolvers:{solver}': not installed "
                f"(available: {', '.join(available_backends())})"
            )
        self._qps = qpsolvers
        self.solver = solver
        self.name = f"qpsolvers:{solver}"

    def solve(self, P, q, A_eq, b_eq, G, h_l, h_u):
        rows, rhs = [], []
        if G is not None and G.shape[0]:
            up = np.isfinite(h_u)
            lo = np.isfinite(h_l)
            rows += [G[up], -G[lo]]
            rhs += [h_u[up], -h_l[lo]]
        Gi = np.vstack(rows) if rows else None
        hi = np.concatenate(rhs) if rhs else None
        kwargs = {}
        if self.solver == "osqp":
            kwargs = {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 10000, "polish": False, "verbose": False}
        x = self._qps.solve_qp(
            P, q, G=Gi, h=hi, A=A_eq, b=b_eq, solver=self.solver, **kwargs
        )
        if x is None:
            raise VmrtError(f"qp backend {self.name}: no solution")
        return np.asarray(x)


#: name -> factory of a backend
QP_BACKENDS: dict[str, Callable[[], QPBackend]] = {PiqpBackend.name: PiqpBackend}
DEFAULT_BACKEND = PiqpBackend.name  # the walking MPC's solver unless configured
#: family prefix -> (factory of the member named after the colon, lister of the members installed)
QP_FAMILIES: dict[str, tuple[Callable[[str], QPBackend], Callable[[], list[str]]]] = {}


def _qpsolvers_installed() -> list[str]:
    import qpsolvers

    return list(qpsolvers.available_solvers)


QP_FAMILIES["qpsolvers"] = (QpsolversBackend, _qpsolvers_installed)


def register_qp_backend(name: str, factory: Callable[[], QPBackend]) -> None:
    """Make ``make_backend(name)`` return ``factory()`` (a name registered twice: the last wins)."""
    if ":" in name:
        raise VmrtError(f"qp backend name {name!r}: ':' is reserved for families (register_qp_family)")
    QP_BACKENDS[name] = factory


def register_qp_family(prefix: str, factory: Callable[[str], QPBackend], installed: Callable[[], list[str]]) -> None:
    """Make ``make_backend(f"{prefix}:{member}")`` return ``factory(member)`` for the members
    ``installed()`` lists."""
    QP_FAMILIES[prefix] = (factory, installed)


def available_backends() -> list[str]:
    """Names accepted by :func:`make_backend` on this machine."""
    names = list(QP_BACKENDS)
    for prefix, (_, installed) in QP_FAMILIES.items():
        names += [f"{prefix}:{s}" for s in installed()]
    return names


def check_backend_name(name: str) -> None:
    """VmrtError naming the valid backends if ``name`` is not one (no solver is built)."""
    if name not in available_backends():
        raise VmrtError(f"qp backend {name!r}: not available (available: {', '.join(available_backends())})")


def make_backend(name: str) -> QPBackend:
    """Backend by config name: ``"piqp"``, ``"qpsolvers:<solver>"`` or a registered one."""
    if name in QP_BACKENDS:
        return QP_BACKENDS[name]()
    prefix, _, member = name.partition(":")
    if member and prefix in QP_FAMILIES:
        factory, _installed = QP_FAMILIES[prefix]
        return factory(member)
    raise VmrtError(f"qp backend {name!r}: unknown (available: {', '.join(available_backends())})")
