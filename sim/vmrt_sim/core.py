"""The simulation: a MuJoCo Nao in a world, in dynamic or kinematic mode. No Zenoh here.

Modes
- ``dynamic``: full physics; the position servos track ``set_joint_targets``.
- ``kinematic``: no physics; the base is moved holonomically by ``set_base_velocity``
  (vx, vy in m/s in the body frame, wz in rad/s) with the legs posed in the standing
  posture and, optionally, a gait-like sway of the torso/head (lateral swing, vertical bob,
  roll) so that images look like those of a walking robot. Head and arm targets are
  applied directly as joint positions.

Frames: world (x, y on the floor, z up); torso = the ``torso`` body; camera =
``CameraTop_optical_frame`` (z forward, x right of the image, y down). Images are RGB
uint8 (H, W, 3), row 0 at the top; intrinsics ``K`` follow the OpenCV convention (pixel
centres at integer coordinates, so cx = (W - 1) / 2).

Camera model (``camera``, :class:`vmrt_sim.params.CameraParams`; None = an ideal pinhole):
every image goes through :class:`vmrt_sim.camera.CameraModel`. With blur, an image is the
mean of renders at the camera poses of its exposure [t - T, t]: ``render_camera`` takes them
from the simulation's own recent states (kept for the longest exposure), ``render_at`` from
the body twist and gait phase it is given.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from vmrt.errors import VmrtError  # noqa: E402
from vmrt.transforms import quat_from_matrix, rot_xyz, wrap_angle, yaw_of  # noqa: E402

from .camera import CameraModel, blur_sample_count, exposure_offsets, image_motion_px  # noqa: E402
from .model import JOINT_NAMES, STAND_POSTURE  # noqa: E402
from .params import CameraParams, SimParams  # noqa: E402
from .worlds import World, build_world  # noqa: E402

_P = SimParams()  # the library's defaults are the sim node's

MODES = ("kinematic", "dynamic")
CAMERA = "CameraTop"
CAMERA_SITE = "CameraTop_optical_frame"


@dataclass(frozen=True)
class Sway:
    """Gait-like torso motion in kinematic mode (body frame), at the stride frequency.

    A stride is two steps of ``step_period`` s; lateral swing and roll at the stride
    frequency, vertical bob at twice it. Amplitudes in m and rad.
    """

    enabled: bool = True
    step_period: float = 0.385
    lateral: float = 0.012
    vertical: float = 0.004
    roll: float = 0.025
    yaw: float = 0.01
    tau: float = 0.3  # s, ramp in/out of the sway when starting/stopping


def _mj_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """MuJoCo quaternion (w, x, y, z; vmrt.transforms' are x, y, z, w) of Rz(yaw) Ry(pitch) Rx(roll)."""
    x, y, z, w = quat_from_matrix(rot_xyz(roll, pitch, yaw))
    return np.array([w, x, y, z])


def integrate_body_twist(x: float, y: float, yaw: float, vx: float, vy: float, wz: float,
                         dt: float) -> tuple[float, float, float]:
    """Exact pose after ``dt`` s of a constant body-frame twist (vx, vy, wz) from (x, y, yaw).

    Displacement = R(yaw) [∫_0^dt R(wz t) dt] (vx, vy).
    """
    th = wz * dt
    if abs(th) < 1e-9:
        a, b = dt, 0.5 * wz * dt * dt
    else:
        a, b = math.sin(th) / wz, (1.0 - math.cos(th)) / wz
    lx, ly = a * vx - b * vy, b * vx + a * vy
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * lx - s * ly, y + s * lx + c * ly, wrap_angle(yaw + th)


class Simulation:
    """A Nao in a world. See the module docstring for modes and frames.

    ``render_camera`` renders on demand (the node decides how often). ``fall_height`` (m,
    torso height) and ``fall_tilt`` (rad, torso tilt from vertical) define a fall in dynamic
    mode. The defaults are the sim node's (:class:`vmrt_sim.params.SimParams`).
    """

    def __init__(self, world: World | str = _P.world, mode: str = _P.mode, width: int = _P.width,
                 height: int = _P.height, seed: int = _P.seed, sway: Sway | bool = _P.sway,
                 fall_height: float = _P.fall_height, fall_tilt: float = _P.fall_tilt,
                 start: tuple[float, float, float] | None = None, camera: CameraParams | None = _P.camera) -> None:
        if mode not in MODES:
            raise VmrtError(f"Simulation: unknown mode {mode!r} (known: {', '.join(MODES)})")
        if width <= 0 or height <= 0:
            raise VmrtError(f"Simulation: bad image size {width} x {height}")
        self.world = world if isinstance(world, World) else build_world(world, seed=seed)
        self.mode = mode
        self.width, self.height = int(width), int(height)
        self.sway = sway if isinstance(sway, Sway) else Sway(enabled=bool(sway))
        self.fall_height, self.fall_tilt = float(fall_height), float(fall_tilt)
        self.rng = np.random.default_rng(seed)

        self.model = self.world.model()
        m = self.model
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, self.width)
        m.vis.global_.offheight = max(m.vis.global_.offheight, self.height)
        self.data = mujoco.MjData(m)
        self._key_home = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
        self._qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in JOINT_NAMES])
        self._dadr = np.array([m.jnt_dofadr[m.joint(n).id] for n in JOINT_NAMES])
        self._lo = np.array([m.jnt_range[m.joint(n).id][0] for n in JOINT_NAMES])
        self._hi = np.array([m.jnt_range[m.joint(n).id][1] for n in JOINT_NAMES])
        self._index = {n: i for i, n in enumerate(JOINT_NAMES)}
        act = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in JOINT_NAMES]
        self._act_joint = np.array([i for i, a in enumerate(act) if a >= 0])
        self._act_id = np.array([a for a in act if a >= 0])
        self._leg = np.array([i for i, n in enumerate(JOINT_NAMES) if "Hip" in n or "Knee" in n or "Ankle" in n])
        self._cam_id = m.camera(CAMERA).id
        self._cam_site = m.site(CAMERA_SITE).id
        self._torso = m.body("torso").id
        self._z_stand = float(m.key_qpos[self._key_home][2])
        self._stand = np.array([STAND_POSTURE[n] for n in JOINT_NAMES])
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._fovy = float(m.cam_fovy[self._cam_id])
        self.camera: CameraModel | None = None
        if camera is not None and camera.active:
            self.camera = CameraModel(camera, self.camera_intrinsics(), (self.width, self.height), seed=seed)
            rw, rh = self.camera.render_size
            m.vis.global_.offwidth = max(m.vis.global_.offwidth, rw)
            m.vis.global_.offheight = max(m.vis.global_.offheight, rh)
        #: blur of the last image: (image motion over the exposure px, renders averaged)
        self.last_blur: tuple[float, int] = (0.0, 1)
        # blur: (time, qpos) of the recent states, long enough for the longest exposure
        self._history: list[tuple[float, np.ndarray]] | None = (
            [] if self.camera is not None and camera.blur.enabled else None)
        self._scene_opt = mujoco.MjvOption()
        for g in (2, 3, 4):  # robot visuals, robot collision shapes, sites: not in the head camera
            self._scene_opt.geomgroup[g] = 0
        self._scene_opt.sitegroup[4] = 0
        self.reset(*(start if start is not None else self.world.start))

    # ------------------------------------------------------------------ state
    def reset(self, x: float | None = None, y: float | None = None, yaw: float | None = None) -> None:
        """Put the robot standing at (x, y, yaw) (default: the world's start), at rest."""
        sx, sy, syaw = self.world.start
        x = sx if x is None else float(x)
        y = sy if y is None else float(y)
        yaw = syaw if yaw is None else float(yaw)
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, self._key_home)
        d.qpos[0:2] = x, y
        d.qpos[3:7] = _mj_quat(0.0, 0.0, yaw)
        self._targets = self._stand.copy()
        d.ctrl[self._act_id] = self._targets[self._act_joint]
        self._base = (x, y, yaw)
        self._cmd = (0.0, 0.0, 0.0)
        self._phase = 0.0
        self._sway_gain = 0.0
        self._time = 0.0
        self._dt_acc = 0.0
        self._dirty = True
        mujoco.mj_forward(m, d)
        self._dirty = False
        if self._history is not None:
            self._history[:] = [(0.0, d.qpos.copy())]

    @property
    def time(self) -> float:
        """Simulated time since the last reset, s."""
        return self._time

    def base_pose(self) -> tuple[float, float, float]:
        """Kinematic mode: the commanded base (x, y, yaw) without sway. Dynamic: the torso's."""
        if self.mode == "kinematic":
            return self._base
        T = self.T_world_torso()
        return float(T[0, 3]), float(T[1, 3]), yaw_of(T)

    def set_base_velocity(self, vx: float, vy: float, wz: float) -> None:
        """Kinematic mode: body-frame holonomic velocity (m/s, m/s, rad/s). Ignored in dynamic mode."""
        self._cmd = (float(vx), float(vy), float(wz))

    def set_joint_targets(self, targets: Mapping[str, float] | Sequence[float] | np.ndarray) -> None:
        """Position targets (rad): a name -> angle mapping or an array in ``JOINT_NAMES`` order.

        Clipped to the joint limits. RHipYawPitch follows LHipYawPitch (one motor).
        """
        t = self._targets.copy()
        if isinstance(targets, Mapping):
            for n, v in targets.items():
                i = self._index.get(n)
                if i is None:
                    raise VmrtError(f"set_joint_targets: unknown joint {n!r}")
                t[i] = float(v)
        else:
            a = np.asarray(targets, float).reshape(-1)
            if a.shape[0] != len(JOINT_NAMES):
                raise VmrtError(f"set_joint_targets: expected {len(JOINT_NAMES)} values, got {a.shape[0]}")
            t[:] = a
        if not np.all(np.isfinite(t)):
            raise VmrtError("set_joint_targets: non-finite target")
        t[self._index["RHipYawPitch"]] = t[self._index["LHipYawPitch"]]
        self._targets = np.clip(t, self._lo, self._hi)
        self._dirty = True

    # ------------------------------------------------------------------ stepping
    def step(self, dt: float | None = None) -> None:
        """Advance by ``dt`` s (default one physics step, 2 ms)."""
        m, d = self.model, self.data
        dt = m.opt.timestep if dt is None else float(dt)
        if dt < 0:
            raise VmrtError(f"Simulation.step: negative dt {dt}")
        if self.mode == "dynamic":
            d.ctrl[self._act_id] = self._targets[self._act_joint]
            self._dt_acc += dt
            n = int(math.floor(self._dt_acc / m.opt.timestep + 1e-9))
            if n > 0:
                mujoco.mj_step(m, d, nstep=n)
                self._dt_acc -= n * m.opt.timestep
                self._dirty = True  # mj_step leaves positions of the pre-step state in xpos
            self._time += dt
            self._record()
            return
        vx, vy, wz = self._cmd
        self._base = integrate_body_twist(*self._base, vx, vy, wz, dt)
        moving = math.hypot(vx, vy) > 1e-3 or abs(wz) > 1e-2
        if self.sway.enabled:
            a = 1.0 - math.exp(-dt / self.sway.tau)
            self._sway_gain += a * ((1.0 if moving else 0.0) - self._sway_gain)
            if self._sway_gain > 1e-3:
                self._phase = (self._phase + math.pi * dt / self.sway.step_period) % (2 * math.pi)
        self._time += dt
        d.time = self._time
        self._dirty = True
        self._record()

    def _record(self) -> None:
        """Blur: keep this state's qpos for the exposures of the next images."""
        if self._history is None:
            return
        self._sync()
        h = self._history
        h.append((self._time, self.data.qpos.copy()))
        keep = self._time - self.camera.params.exposure.max_time_s - 0.05
        while len(h) > 2 and h[1][0] < keep:
            h.pop(0)

    def _qpos_at(self, t: float) -> np.ndarray:
        """Blur: the recorded qpos at time t (linear between records, the base quaternion
        normalized; clamped to the oldest and newest record)."""
        h = self._history
        if t <= h[0][0]:
            return h[0][1].copy()
        for (t0, q0), (t1, q1) in zip(h[:-1], h[1:]):
            if t <= t1:
                a = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
                q = (1 - a) * q0 + a * q1
                if float(q0[3:7] @ q1[3:7]) < 0:  # the same rotation, opposite sign: blend the near one
                    q[3:7] = (1 - a) * q0[3:7] - a * q1[3:7]
                q[3:7] /= np.linalg.norm(q[3:7])
                return q
        return h[-1][1].copy()

    def _pose_robot(self, x: float, y: float, yaw: float, phase: float, gain: float) -> None:
        """Kinematic mode: write base pose (with sway) and joint positions into qpos."""
        d = self.data
        s = self.sway
        g = gain if s.enabled else 0.0
        ly = g * s.lateral * math.sin(phase)
        dz = -g * s.vertical * math.cos(2 * phase)
        roll = -g * s.roll * math.sin(phase)
        dyaw = g * s.yaw * math.sin(phase)
        c, sn = math.cos(yaw), math.sin(yaw)
        d.qpos[0] = x - sn * ly
        d.qpos[1] = y + c * ly
        d.qpos[2] = self._z_stand + dz
        d.qpos[3:7] = _mj_quat(roll, 0.0, yaw + dyaw)
        q = self._targets.copy()
        q[self._leg] = self._stand[self._leg]
        d.qpos[self._qadr] = q
        d.qvel[:] = 0.0

    def _sync(self) -> None:
        if not self._dirty:
            return
        if self.mode == "kinematic":
            self._pose_robot(*self._base, self._phase, self._sway_gain)
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        self._dirty = False

    # ------------------------------------------------------------------ sensing
    def joint_state(self) -> tuple[list[str], np.ndarray, np.ndarray]:
        """(names, q rad, dq rad/s) in ``JOINT_NAMES`` order."""
        self._sync()
        d = self.data
        return list(JOINT_NAMES), d.qpos[self._qadr].copy(), d.qvel[self._dadr].copy()

    def joint_efforts(self) -> np.ndarray:
        """Actuator forces (N m) in ``JOINT_NAMES`` order (0 for the unactuated joint)."""
        e = np.zeros(len(JOINT_NAMES))
        e[self._act_joint] = self.data.actuator_force[self._act_id]
        return e

    def T_world_torso(self) -> np.ndarray:
        """4x4 pose of the torso in the world."""
        self._sync()
        d = self.data
        T = np.eye(4)
        T[:3, :3] = d.xmat[self._torso].reshape(3, 3)
        T[:3, 3] = d.xpos[self._torso]
        return T

    def T_world_camera(self) -> np.ndarray:
        """4x4 pose of the top camera's optical frame (z forward, x right, y down) in the world."""
        self._sync()
        d = self.data
        T = np.eye(4)
        T[:3, :3] = d.site_xmat[self._cam_site].reshape(3, 3)
        T[:3, 3] = d.site_xpos[self._cam_site]
        return T

    def camera_intrinsics(self) -> np.ndarray:
        """3x3 pinhole K (px) of the top camera at the configured resolution (square pixels)."""
        fovy = math.radians(float(self.model.cam_fovy[self._cam_id]))
        f = 0.5 * self.height / math.tan(fovy / 2)
        return np.array([[f, 0.0, (self.width - 1) / 2], [0.0, f, (self.height - 1) / 2], [0.0, 0.0, 1.0]])

    def fallen(self) -> bool:
        """Dynamic mode: torso below ``fall_height`` or tilted more than ``fall_tilt``. Kinematic: never."""
        if self.mode == "kinematic":
            return False
        self._sync()
        d = self.data
        z_axis_z = float(d.xmat[self._torso][8])
        return bool(d.xpos[self._torso][2] < self.fall_height or z_axis_z < math.cos(self.fall_tilt))

    def in_collision(self, margin: float = 0.12) -> bool:
        """Kinematic mode: the base is within ``margin`` m of a solid (it would have hit it)."""
        x, y, _ = self.base_pose()
        return not self.world.is_free(x, y, margin)

    # ------------------------------------------------------------------ rendering
    @property
    def renderer(self) -> mujoco.Renderer:
        """The offscreen renderer of the image size."""
        return self._renderer_of(self.width, self.height)

    def _renderer_of(self, width: int, height: int) -> mujoco.Renderer:
        r = self._renderers.get((width, height))
        if r is not None:
            return r
        import importlib

        try:
            gl_context = importlib.import_module("mujoco.rendering.classic.gl_context")
        except ImportError:  # older mujoco
            from mujoco import gl_context
        backend = gl_context.GLContext.__module__
        if backend.endswith("glfw") and not os.environ.get("DISPLAY") and os.environ.get("MUJOCO_GL") == "egl":
            # mujoco was imported before vmrt_sim set MUJOCO_GL: pick the backend again
            importlib.reload(gl_context)
            backend = gl_context.GLContext.__module__
        if backend.endswith("glfw") and not os.environ.get("DISPLAY"):
            raise VmrtError(
                "MuJoCo chose GLFW rendering but there is no display: mujoco was imported before "
                "MUJOCO_GL=egl was set; import vmrt_sim before mujoco or export MUJOCO_GL=egl"
            )
        try:
            r = mujoco.Renderer(self.model, height, width)
        except Exception as e:  # noqa: BLE001 - GL setup errors come in many types
            raise VmrtError(
                f"cannot create an offscreen renderer ({e}); is MUJOCO_GL={os.environ.get('MUJOCO_GL')} "
                "usable here? (EGL needs libEGL/Mesa; try MUJOCO_GL=osmesa)"
            ) from None
        self._renderers[(width, height)] = r
        return r

    def _render_now(self) -> np.ndarray:
        """One render from the current kinematics: the image size, or the camera model's wider
        render (the same focal length, a margin on every side) when it distorts."""
        if self.camera is None or self.camera.margin == 0:
            r = self.renderer
            r.update_scene(self.data, camera=self._cam_id, scene_option=self._scene_opt)
            return r.render()
        w, h = self.camera.render_size
        f = self.camera_intrinsics()[1, 1]
        m = self.model
        m.cam_fovy[self._cam_id] = math.degrees(2 * math.atan(0.5 * h / f))
        try:
            r = self._renderer_of(w, h)
            r.update_scene(self.data, camera=self._cam_id, scene_option=self._scene_opt)
            return r.render()
        finally:
            m.cam_fovy[self._cam_id] = self._fovy

    def _render_exposure(self, qposes: Sequence[np.ndarray]) -> np.ndarray:
        """The mean render over the robot configurations ``qposes`` (the state is restored)."""
        d = self.data
        if len(qposes) == 1:
            saved = d.qpos.copy()
            d.qpos[:] = qposes[0]
            mujoco.mj_kinematics(self.model, d)
            mujoco.mj_camlight(self.model, d)
            img = self._render_now()
        else:
            saved = d.qpos.copy()
            acc = None
            for q in qposes:
                d.qpos[:] = q
                mujoco.mj_kinematics(self.model, d)
                mujoco.mj_camlight(self.model, d)
                r = self._render_now()
                acc = r.astype(np.float32) if acc is None else acc + r
            img = acc / np.float32(len(qposes))
        d.qpos[:] = saved
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)
        return img

    def _camera_T_of(self, qpos: np.ndarray) -> np.ndarray:
        d = self.data
        saved = d.qpos.copy()
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)
        T = np.eye(4)
        T[:3, :3] = d.site_xmat[self._cam_site].reshape(3, 3)
        T[:3, 3] = d.site_xpos[self._cam_site]
        d.qpos[:] = saved
        mujoco.mj_kinematics(self.model, d)
        return T

    def _exposure_qposes(self, qpos_at) -> list[np.ndarray]:
        """The configurations to render for one image: ``qpos_at(tau)`` at the offsets tau (s,
        <= 0) spread over the exposure, as many as the image motion needs (one without blur)."""
        cam = self.camera
        if cam is None or not cam.params.blur.enabled:
            return [qpos_at(0.0)]
        T_exp = cam.exposure_time
        q0, q1 = qpos_at(-T_exp), qpos_at(0.0)
        motion = image_motion_px(self._camera_T_of(q1), self._camera_T_of(q0), self.camera_intrinsics(),
                                 (self.width, self.height))
        n = blur_sample_count(motion, cam.params.blur.step_px, cam.params.blur.max_samples)
        self.last_blur = (motion, n)
        if n == 1:
            return [q1]
        return [qpos_at(float(tau)) for tau in exposure_offsets(T_exp, n)]

    def camera_distortion(self) -> list[float]:
        """The images' distortion coefficients (plumb_bob k1 k2 p1 p2 k3); empty = none."""
        return [] if self.camera is None else self.camera.D

    def render_camera(self) -> np.ndarray:
        """The top camera image now: (H, W, 3) uint8 RGB (through the camera model, if any:
        with blur, the exposure ends now)."""
        self._sync()
        if self.camera is None:
            r = self.renderer
            r.update_scene(self.data, camera=self._cam_id, scene_option=self._scene_opt)
            return r.render()
        now = self._time
        qposes = self._exposure_qposes(lambda tau: self._qpos_at(now + tau) if self._history else self.data.qpos.copy())
        return self.camera.finish(self._render_exposure(qposes))

    def render_at(self, x: float, y: float, yaw: float, joints: Mapping[str, float] | None = None,
                  sway_phase: float | None = None,
                  velocity: tuple[float, float, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Render from a standing robot at base pose (x, y, yaw); returns (image, T_world_camera).

        ``joints`` overrides head/arm positions; ``sway_phase`` (rad) adds the gait sway at
        that phase. With a camera model the image goes through it; with blur, the exposure
        ends at this pose and before it the robot walked with the body twist ``velocity``
        (vx, vy, wz; default still) and, with ``sway_phase``, swayed at the gait's rate. The
        simulation state is left unchanged.
        """
        d = self.data
        saved_q, saved_v = d.qpos.copy(), d.qvel.copy()
        saved_targets, was_dirty = self._targets, self._dirty
        vx, vy, wz = velocity if velocity is not None else (0.0, 0.0, 0.0)
        gain = 0.0 if sway_phase is None else 1.0

        def qpos_at(tau: float) -> np.ndarray:
            bx, by, byaw = integrate_body_twist(float(x), float(y), float(yaw), vx, vy, wz, tau) if tau else (
                float(x), float(y), float(yaw))
            phase = (sway_phase or 0.0) + math.pi * tau / self.sway.step_period
            self._pose_robot(bx, by, byaw, phase, gain)
            return d.qpos.copy()

        try:
            if joints:
                self.set_joint_targets(joints)
            q_end = qpos_at(0.0)
            qposes = self._exposure_qposes(qpos_at) if self.camera is not None else [q_end]
            d.qpos[:] = q_end
            mujoco.mj_kinematics(self.model, d)
            self._dirty = False
            T = self.T_world_camera()
            img = self._render_exposure(qposes)
            if self.camera is not None:
                img = self.camera.finish(img)
        finally:
            self._targets, self._dirty = saved_targets, was_dirty
            d.qpos[:], d.qvel[:] = saved_q, saved_v
            mujoco.mj_kinematics(self.model, d)
            mujoco.mj_camlight(self.model, d)
        return img, T

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self) -> Simulation:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
