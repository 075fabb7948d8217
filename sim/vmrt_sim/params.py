"""Parameters of the sim node (pydantic only: importing this stays fast, no MuJoCo)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field, field_validator


class SimParams(BaseModel):
    """Parameters of the sim node (the ``params`` of a ``sim_mujoco`` node in a session config)."""

    world: str = Field("open_room", description="built-in world name or a .json/.yaml world description")
    seed: int = Field(0, description="world generation and simulation seed")
    mode: Literal["kinematic", "dynamic"] = "kinematic"
    camera_hz: float = Field(10.0, ge=0.0, le=120.0, description="top camera rate in simulated Hz; 0 = no images")
    width: int = Field(640, ge=16, le=4096)
    height: int = Field(480, ge=16, le=4096)
    realtime_factor: float = Field(1.0, ge=0.0, le=1000.0,
                                   description="simulated s per wall s; 0 = as fast as possible")
    start: tuple[float, float, float] | None = Field(None, description="start pose (x, y, yaw); default: the world's")
    sway: bool = Field(True, description="kinematic mode: gait-like sway of torso and head")
    fall_height: float = Field(0.2, gt=0.0, le=1.0, description="m, torso height below which the robot has fallen")
    fall_tilt: float = Field(0.8, gt=0.0, le=3.1416, description="rad, torso tilt above which the robot has fallen")
    reset_on_fall: bool = Field(False, description="put the robot back at its start pose after a fall")
    control_period: float = Field(0.01, ge=0.002, le=0.1, description="simulated s per loop tick")
    state_hz: float = Field(100.0, gt=0.0, le=1000.0, description="rate of joint states and ground-truth poses")
    cmd_timeout: float = Field(0.5, gt=0.0, le=60.0,
                               description="kinematic mode: stop if no velocity command for this long")
    duration: float = Field(0.0, ge=0.0, le=1e7, description="simulated s to run, 0 = until stopped")
    viewer: bool = Field(False, description="open MuJoCo's viewer (needs a display)")
    lockstep: bool = Field(False, description="dynamic mode: once joint targets flow, wait each tick for "
                           "targets computed from the latest state (a controller in step with physics)")
    lockstep_timeout: float = Field(1.0, gt=0.0, le=600.0, description="wall s to wait for targets in lockstep")
    lockstep_period: float | None = Field(None, gt=0.0, le=1.0, description="the controller's period (s); "
                                          "default control_period")
    camera_lockstep: bool = Field(False, description="before each new image, wait until the previous one was "
                                  "handled (a vmrt.ServoState with its image_stamp on camera_ack): the vision loop "
                                  "in step with the camera, whatever the machine's speed")
    camera_lockstep_timeout: float = Field(2.0, gt=0.0, le=600.0, description="wall s to wait for camera_ack, "
                                           "then the camera goes on (and says so)")

    @field_validator("world")
    @classmethod
    def _known_world(cls, v: str) -> str:
        """A built-in world, or a world description file that loads (checked by `vmrt check`)."""
        from pathlib import Path

        from vmrt.errors import VmrtError

        from .worlds.builtin import BUILTIN

        if v in BUILTIN:
            return v
        path = Path(v).expanduser()
        if path.suffix not in (".json", ".yaml", ".yml"):
            raise ValueError(f"unknown world {v!r}: a built-in one ({', '.join(sorted(BUILTIN))}) or a .json/.yaml "
                             "world description")
        if not path.is_file():
            raise ValueError(f"no such world description file: {path}")
        from .worlds.spec import WorldSpec

        try:
            WorldSpec.from_file(path)
        except VmrtError as e:
            raise ValueError(str(e)) from None
        return v

    @field_validator("start", mode="before")
    @classmethod
    def _start(cls, v):
        if v is not None and (not isinstance(v, (list, tuple)) or len(v) != 3):
            raise ValueError("start must be [x, y, yaw]")
        return v
