"""The Nao model: loads, mass and height, camera intrinsics, HipYawPitch coupling, MJCF == URDF."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from vmrt_sim.model import JOINT_NAMES, NAO_MJCF, NAO_URDF, SCENE_MJCF, STAND_POSTURE
from vmrt_sim.model.build_model import nao_description, write_mjcf, write_urdf


def _load(path=SCENE_MJCF):
    m = mujoco.MjModel.from_xml_path(str(path))
    return m, mujoco.MjData(m)


def test_generated_files_are_up_to_date():
    links, frames = nao_description()
    assert NAO_MJCF.read_text() == write_mjcf(links, frames), "run python sim/vmrt_sim/model/build_model.py"
    assert NAO_URDF.read_text() == write_urdf(links, frames), "run python sim/vmrt_sim/model/build_model.py"


def test_model_loads_with_nao_mass_and_height():
    m, d = _load()
    assert [m.joint(i).name for i in range(1, m.njnt)] == JOINT_NAMES
    mass = float(m.body_mass.sum())
    assert abs(mass - 5.305) / 5.305 < 0.05
    d.qpos[:] = 0
    d.qpos[3] = 1.0
    mujoco.mj_kinematics(m, d)
    robot = [g for g in range(m.ngeom) if m.geom_bodyid[g] > 0]
    top = max(d.geom_xpos[g][2] + (m.geom_size[g][0] if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE else 0)
              for g in robot)
    sole = min(d.site("left_foot").xpos[2], d.site("right_foot").xpos[2])
    assert abs((top - sole) - 0.57) / 0.57 < 0.05


def test_camera_intrinsics_match_field_of_view():
    m, _ = _load()
    cam = m.camera("CameraTop")
    fovy = math.radians(float(cam.fovy[0]))
    f = 240 / math.tan(fovy / 2)
    assert abs(math.degrees(2 * math.atan(320 / f)) - 60.9) < 0.5
    assert abs(f - 544) < 2


def test_camera_matches_optical_frame_site():
    m, d = _load()
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    R_mj = d.cam("CameraTop").xmat.reshape(3, 3)
    R_opt = d.site("CameraTop_optical_frame").xmat.reshape(3, 3)
    np.testing.assert_allclose(R_mj @ np.diag([1, -1, -1]), R_opt, atol=1e-5)
    np.testing.assert_allclose(d.cam("CameraTop").xpos, d.site("CameraTop_optical_frame").xpos, atol=1e-9)
    # looking forward and 1.2 deg down
    assert R_opt[0, 2] > 0.99 and R_opt[2, 2] == pytest.approx(-math.sin(0.0209), abs=1e-4)


def test_hip_yaw_pitch_coupling_holds():
    m, d = _load()
    mujoco.mj_resetDataKeyframe(m, d, 0)
    assert "RHipYawPitch" not in [m.actuator(i).name for i in range(m.nu)]
    d.actuator("LHipYawPitch").ctrl[0] = -0.3
    for _ in range(500):
        mujoco.mj_step(m, d)
    q_left, q_right = d.joint("LHipYawPitch").qpos[0], d.joint("RHipYawPitch").qpos[0]
    assert q_left < -0.2
    assert abs(q_left - q_right) < 0.01


def test_mjcf_and_urdf_agree():
    import pinocchio as pin
    pm = pin.buildModelFromUrdf(str(NAO_URDF), pin.JointModelFreeFlyer())
    pd = pm.createData()
    m = mujoco.MjModel.from_xml_path(str(NAO_MJCF))
    d = mujoco.MjData(m)
    for n in JOINT_NAMES:
        jid = pm.getJointId(n)
        assert jid < pm.njoints, n
        lo, hi = m.joint(n).range
        assert pm.lowerPositionLimit[pm.idx_qs[jid]] == pytest.approx(lo, abs=1e-6)
        assert pm.upperPositionLimit[pm.idx_qs[jid]] == pytest.approx(hi, abs=1e-6)
    assert set(JOINT_NAMES) == {pm.names[i] for i in range(2, pm.njoints)}
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = pin.neutral(pm)
        d.qpos[:] = 0
        d.qpos[3] = 1
        for n in JOINT_NAMES:
            v = rng.uniform(*m.joint(n).range)
            d.joint(n).qpos[0] = v
            q[pm.idx_qs[pm.getJointId(n)]] = v
        mujoco.mj_kinematics(m, d)
        pin.framesForwardKinematics(pm, pd, q)
        for f in ("trunk", "left_foot", "right_foot", "CameraTop_optical_frame"):
            T = pd.oMf[pm.getFrameId(f)]
            assert np.abs(T.translation - d.site(f).xpos).max() < 1e-3, f
            assert np.abs(T.rotation - d.site(f).xmat.reshape(3, 3)).max() < 1e-3, f


def test_stands_ten_seconds_with_constant_targets():
    m, d = _load()
    mujoco.mj_resetDataKeyframe(m, d, 0)
    ctrl = np.array([STAND_POSTURE[m.actuator(i).name] for i in range(m.nu)])
    for _ in range(int(10.0 / m.opt.timestep)):
        d.ctrl[:] = ctrl
        mujoco.mj_step(m, d)
    z_axis = d.body("torso").xmat.reshape(3, 3)[:, 2]
    assert d.body("torso").xpos[2] > 0.28
    assert z_axis[2] > math.cos(math.radians(10))


def test_scene_steps_one_second_without_warnings():
    m, d = _load()
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_step(m, d, nstep=500)
    assert all(w.number == 0 for w in d.warning)
