"""Walking MPC with automatic footstep placement (Herdt et al. 2010, "Online walking
motion generation with automatic footstep placement").

Decision variables, one QP per replan (every sample ``T``)::

    w = (X_jerk (N), X_f (m), Y_jerk (N), Y_f (m))

the CoM jerks of both axes over the horizon and the positions of the ``m`` next free
footsteps. Foot orientations are fixed beforehand (from the ``wz`` reference, by the gait
scheduler), so every constraint stays linear (Herdt 2010, sec. III-C):

- ZMP of sample ``j`` inside the support polygon of its support foot ``i``:
  ``R(theta_i)^T (Z_j - F_i)`` in a box (Herdt eq. 13); in double support, inside the
  convex hull of both (known) feet.
- reachability of each free footstep from the previous one:
  ``R(theta_{i-1})^T (F_i - F_{i-1})`` in a side-dependent box (Herdt eq. 14).

Cost (Herdt 2010 eq. 11)::

    alpha/2 |C_dot - C_dot_ref|^2 + beta/2 |Z - Z_ref(F)|^2 + gamma/2 |jerk|^2

with ``C_dot_ref`` the reference velocity (vx, vy) rotated by the predicted heading and
``Z_ref`` the centre of the support polygon of each sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vmrt.errors import VmrtError
from vmrt.locomotion.lipm import GRAVITY, LipmPrediction
from vmrt.locomotion.qp import DEFAULT_BACKEND, QPBackend, make_backend
from vmrt.transforms import rot_z

LEFT = 1
RIGHT = -1
DS = -1  # sample_step value of a double-support sample (known polygon)


@dataclass
class MpcParams:
    """Tuning of the walking MPC (units: s, m, rad). Defaults fit the Nao model."""

    T: float = 0.1  # sample period
    N: int = 16  # horizon length (samples)
    com_height: float = 0.26
    gravity: float = GRAVITY
    alpha: float = 10.0  # velocity tracking weight
    beta: float = 5.0  # ZMP-centering weight
    gamma: float = 1e-6  # jerk weight
    # velocity tracked as the mean over a sliding window of this many samples (one step);
    # 1 = the instantaneous velocity of Herdt 2010 eq. 11, which makes the QP trade the
    # mean lateral velocity against the unavoidable sway and under-track side steps
    velocity_window: int = 4
    # ZMP box in the foot frame (foot frame at the sole, under the ankle)
    zmp_x: tuple[float, float] = (-0.035, 0.065)
    zmp_y: tuple[float, float] = (-0.025, 0.025)
    # reachability box of a footstep in the previous footstep's frame; y for a left step
    # (a right step uses the mirrored interval)
    reach_x: tuple[float, float] = (-0.05, 0.08)
    reach_y: tuple[float, float] = (0.11, 0.17)
    feet_spacing: float = 0.12  # nominal lateral distance between consecutive footsteps
    delta: float = 30.0  # weight pulling the lateral step distance to feet_spacing

    @property
    def zmp_center(self) -> np.ndarray:
        """Centre of the ZMP box in the foot frame (the ZMP reference)."""
        return np.array([sum(self.zmp_x) / 2.0, sum(self.zmp_y) / 2.0])

    def foot_polygon(self) -> np.ndarray:
        """Corners (4, 2) of the ZMP box in the foot frame, counter-clockwise."""
        (x0, x1), (y0, y1) = self.zmp_x, self.zmp_y
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


@dataclass
class Step:
    """One footstep of the plan: side (LEFT/RIGHT), yaw (rad), ``xy`` or None when free."""

    side: int
    yaw: float
    xy: np.ndarray | None = None


@dataclass
class HorizonPlan:
    """What the gait scheduler hands the MPC for one replan.

    ``steps[0]`` is the current support foot (known). ``sample_step[j]`` is the index of the
    step carrying the ZMP at sample ``j`` (time ``(j+1) T``), or ``DS`` for a
    double-support sample whose ZMP must satisfy ``ds_A z <= ds_b``. ``v_ref`` (N, 2) is the
    CoM velocity reference in the world frame at each sample.
    """

    steps: list[Step]
    sample_step: np.ndarray
    v_ref: np.ndarray
    ds_A: np.ndarray | None = None
    ds_b: np.ndarray | None = None
    ds_zref: np.ndarray | None = None
    step_duration: float = 0.4


@dataclass
class MpcSolution:
    """Result of one replan: jerks (N, 2), every step position (len(steps), 2), predictions."""

    jerk: np.ndarray
    footsteps: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    zmp: np.ndarray


def convex_hull_halfplanes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half-planes ``A z <= b`` of the convex hull of 2-D points (monotone chain)."""
    pts = sorted(map(tuple, np.asarray(points, dtype=float)))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 1e-12:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 1e-12:
            upper.pop()
        upper.append(p)
    hull = np.array(lower[:-1] + upper[:-1])  # counter-clockwise
    A, b = [], []
    for k in range(len(hull)):
        p, q = hull[k], hull[(k + 1) % len(hull)]
        e = q - p
        n = np.array([e[1], -e[0]])  # outward normal of a ccw polygon
        n /= np.linalg.norm(n)
        A.append(n)
        b.append(n @ p)
    return np.array(A), np.array(b)


def foot_corners(params: MpcParams, xy: np.ndarray, yaw: float) -> np.ndarray:
    """World corners (4, 2) of the ZMP box of a foot at ``xy``, ``yaw``."""
    return np.asarray(xy) + params.foot_polygon() @ rot_z(yaw)[:2, :2].T


class WalkingMpc:
    """Builds and solves the Herdt 2010 QP; stateless between calls (state lives in the gait)."""

    def __init__(self, params: MpcParams | None = None, backend: str | QPBackend = DEFAULT_BACKEND):
        self.params = params or MpcParams()
        p = self.params
        self.pred = LipmPrediction.build(p.T, p.N, p.com_height, p.gravity)
        self.backend = make_backend(backend) if isinstance(backend, str) else backend

    def build(self, x_hat: np.ndarray, y_hat: np.ndarray, plan: HorizonPlan, relax: float = 0.0):
        """Dense QP ``(P, q, G, h_l, h_u, free)`` for CoM states ``x_hat``, ``y_hat`` (3,).

        ``relax`` (m) widens the ZMP and reachability boxes (a fallback when infeasible).
        """
        p, pr = self.params, self.pred
        N = p.N
        ss = np.asarray(plan.sample_step, dtype=int)
        if ss.shape != (N,) or plan.v_ref.shape != (N, 2):
            raise VmrtError(f"walking mpc: plan has sample_step {ss.shape}, v_ref "
                            f"{plan.v_ref.shape}, expected ({N},) and ({N}, 2)")
        used = sorted({int(s) for s in ss if s >= 0})
        last = max(used) if used else 0
        free = [i for i in range(1, last + 1) if plan.steps[i].xy is None]
        col = {i: k for k, i in enumerate(free)}
        m = len(free)
        nv = N + m
        n = 2 * nv
        x_hat = np.asarray(x_hat, float)
        y_hat = np.asarray(y_hat, float)
        if plan.steps[0].xy is None:
            raise VmrtError("walking mpc: the current support step has no position")

        # Z_ref = U F + zc (per axis)
        U = np.zeros((N, m))
        zc = np.zeros((N, 2))
        for j, s in enumerate(ss):
            if s == DS:
                zc[j] = plan.ds_zref
                continue
            st = plan.steps[s]
            off = rot_z(st.yaw)[:2, :2] @ p.zmp_center  # R(theta_i) c
            if st.xy is None:
                U[j, col[s]] = 1.0
                zc[j] = off
            else:
                zc[j] = np.asarray(st.xy) + off

        W = max(1, min(p.velocity_window, N))
        S = np.zeros((N - W + 1, N))  # sliding-window mean over W samples
        for r in range(N - W + 1):
            S[r, r : r + W] = 1.0 / W
        P = np.zeros((n, n))
        q = np.zeros(n)
        for a, xh in enumerate((x_hat, y_hat)):
            Mv = np.hstack([S @ pr.Pvu, np.zeros((N - W + 1, m))])
            rv = S @ (pr.Pvs @ xh - plan.v_ref[:, a])
            Mz = np.hstack([pr.Pzu, -U])
            rz = pr.Pzs @ xh - zc[:, a]
            Pa = p.alpha * Mv.T @ Mv + p.beta * Mz.T @ Mz  # Herdt eq. 11
            Pa[:N, :N] += p.gamma * np.eye(N)
            Pa[N:, N:] += 1e-9 * np.eye(m)
            qa = p.alpha * Mv.T @ rv + p.beta * Mz.T @ rz
            sl = slice(a * nv, (a + 1) * nv)
            P[sl, sl] = Pa
            q[sl] = qa

        # nominal lateral spacing of consecutive footsteps (a small regularization)
        for i in free:
            prev, st = plan.steps[i - 1], plan.steps[i]
            c, sn = np.cos(prev.yaw), np.sin(prev.yaw)
            E = np.zeros(n)
            E[N + col[i]] += -sn
            E[nv + N + col[i]] += c
            # nominal: the spacing plus the lateral reference displacement of one step
            j_i = int(np.argmax(ss == i)) if (ss == i).any() else N - 1
            v_lat = -sn * plan.v_ref[j_i, 0] + c * plan.v_ref[j_i, 1]
            e = -(st.side * p.feet_spacing + v_lat * plan.step_duration)
            if prev.xy is None:
                E[N + col[i - 1]] -= -sn
                E[nv + N + col[i - 1]] -= c
            else:
                e -= -sn * prev.xy[0] + c * prev.xy[1]
            P += p.delta * np.outer(E, E)
            q += p.delta * E * e

        n_rows = sum(len(plan.ds_b) if s_ == DS else 2 for s_ in ss) + 2 * len(free)
        G = np.zeros((n_rows, n))
        lo = np.full(n_rows, -np.inf)
        hi = np.full(n_rows, np.inf)
        zx0, zy0 = pr.Pzs @ x_hat, pr.Pzs @ y_hat
        r = 0

        # ZMP in the support polygon (Herdt eq. 13): rows cx Z_x[j] + cy Z_y[j] (- foot)
        for j, s_ in enumerate(ss):
            if s_ == DS:
                k = len(plan.ds_b)
                A = plan.ds_A
                G[r:r + k, 0:N] = np.outer(A[:, 0], pr.Pzu[j])
                G[r:r + k, nv:nv + N] = np.outer(A[:, 1], pr.Pzu[j])
                hi[r:r + k] = plan.ds_b + relax - (A[:, 0] * zx0[j] + A[:, 1] * zy0[j])
                r += k
                continue
            st = plan.steps[s_]
            c, sn = np.cos(st.yaw), np.sin(st.yaw)
            for (cx, cy), (bl, bu) in (((c, sn), p.zmp_x), ((-sn, c), p.zmp_y)):
                G[r, 0:N] = cx * pr.Pzu[j]
                G[r, nv:nv + N] = cy * pr.Pzu[j]
                c0 = cx * zx0[j] + cy * zy0[j]
                if st.xy is None:
                    G[r, N + col[s_]] = -cx
                    G[r, nv + N + col[s_]] = -cy
                else:
                    c0 -= cx * st.xy[0] + cy * st.xy[1]
                lo[r], hi[r] = bl - relax - c0, bu + relax - c0
                r += 1

        # reachability (Herdt eq. 14)
        for i in free:
            prev = plan.steps[i - 1]
            st = plan.steps[i]
            if st.side == prev.side:
                raise VmrtError(f"walking mpc: steps {i - 1} and {i} are on the same side")
            c, sn = np.cos(prev.yaw), np.sin(prev.yaw)
            ry = p.reach_y if st.side == LEFT else (-p.reach_y[1], -p.reach_y[0])
            for (cx, cy), (bl, bu) in (((c, sn), p.reach_x), ((-sn, c), ry)):
                G[r, N + col[i]] += cx
                G[r, nv + N + col[i]] += cy
                c0 = 0.0
                if prev.xy is None:
                    G[r, N + col[i - 1]] -= cx
                    G[r, nv + N + col[i - 1]] -= cy
                else:
                    c0 = cx * prev.xy[0] + cy * prev.xy[1]
                lo[r], hi[r] = bl - relax + c0, bu + relax + c0
                r += 1
        return P, q, G, lo, hi, free

    def solve(self, x_hat: np.ndarray, y_hat: np.ndarray, plan: HorizonPlan) -> MpcSolution:
        """One replan: the QP solution with predicted CoM, ZMP and all footstep positions."""
        N, pr = self.params.N, self.pred
        for relax in (0.0, 0.01, 0.03, 0.1):  # infeasible (after a disturbance): widen the boxes
            P, q, G, h_l, h_u, free = self.build(x_hat, y_hat, plan, relax)
            try:
                w = self.backend.solve(P, q, None, None, G, h_l, h_u)
                break
            except VmrtError:
                if relax == 0.1:
                    raise
        m = len(free)
        nv = N + m
        jx, fx = w[:N], w[N:nv]
        jy, fy = w[nv : nv + N], w[nv + N :]
        steps = np.zeros((len(plan.steps), 2))
        for i, st in enumerate(plan.steps):
            if st.xy is not None:
                steps[i] = st.xy
            elif i in free:
                k = free.index(i)
                steps[i] = (fx[k], fy[k])
            else:
                steps[i] = np.nan
        xh, yh = np.asarray(x_hat, float), np.asarray(y_hat, float)
        com = np.stack([pr.Pps @ xh + pr.Ppu @ jx, pr.Pps @ yh + pr.Ppu @ jy], axis=1)
        vel = np.stack([pr.Pvs @ xh + pr.Pvu @ jx, pr.Pvs @ yh + pr.Pvu @ jy], axis=1)
        zmp = np.stack([pr.Pzs @ xh + pr.Pzu @ jx, pr.Pzs @ yh + pr.Pzu @ jy], axis=1)
        return MpcSolution(np.stack([jx, jy], axis=1), steps, com, vel, zmp)
