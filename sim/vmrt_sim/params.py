"""Parameters of the sim node (pydantic only: importing this stays fast, no MuJoCo)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field, field_validator, model_validator

# The Nao V5 top camera (Aldebaran's published figures for its MT9M114 sensor): maximum SNR 37 dB
# and dynamic range 70 dB; 30 frames per second. A shot-noise-limited pixel at full scale has
# SNR = sqrt(full well), so full well = 10^(37/10) e-; the dynamic range is full well / read noise.
NAO_SNR_MAX_DB = 37.0
NAO_DYNAMIC_RANGE_DB = 70.0
NAO_FRAME_RATE = 30.0
NAO_FULL_WELL_E = 10 ** (NAO_SNR_MAX_DB / 10)  # ~5012 e-
NAO_READ_NOISE_E = NAO_FULL_WELL_E / 10 ** (NAO_DYNAMIC_RANGE_DB / 20)  # ~1.58 e-


class NoiseParams(BaseModel):
    """Sensor noise: shot noise (Poisson in the collected electrons) and read noise, scaled by the gain."""

    model_config = {"extra": "forbid"}

    enabled: bool = Field(False, description="add shot and read noise to every image")
    full_well_e: float = Field(NAO_FULL_WELL_E, gt=0, le=1e7, description="electrons at full scale (255) at "
                               "gain 1; default from the Nao's 37 dB maximum SNR")
    read_noise_e: float = Field(NAO_READ_NOISE_E, ge=0, le=1e4, description="read noise, electrons rms; default "
                                "from the Nao's 70 dB dynamic range")


class BlurParams(BaseModel):
    """Motion blur: the image is the mean of renders at camera poses spread over the exposure."""

    model_config = {"extra": "forbid"}

    enabled: bool = Field(False, description="integrate the camera's own motion over the exposure time")
    step_px: float = Field(1.0, gt=0, le=50, description="most image motion between two sub-renders, px")
    max_samples: int = Field(8, ge=2, le=64, description="most renders per image")


class ExposureParams(BaseModel):
    """Exposure time and analog gain, fixed or set by auto-exposure from the previous image."""

    model_config = {"extra": "forbid"}

    enabled: bool = Field(False, description="scale the image by exposure x gain (and auto-expose if auto)")
    time_s: float = Field(1 / 60, gt=0, le=1.0, description="exposure time (also the blur's), s; the start value "
                          "with auto")
    reference_time_s: float = Field(1 / 60, gt=0, le=1.0, description="the exposure at which the rendered "
                                    "image is the sensor's signal at gain 1")
    gain: float = Field(1.0, ge=1.0, le=64.0, description="analog gain (noise scales with it); the start value "
                        "with auto")
    auto: bool = Field(False, description="auto-exposure: steer time, then gain, to hold the mean at target")
    target: float = Field(110.0, gt=0, lt=255, description="auto-exposure: mean gray level aimed at")
    speed: float = Field(0.5, gt=0, le=1.0, description="auto-exposure: share of the error (in EV) corrected "
                         "per image")
    max_time_s: float = Field(1 / NAO_FRAME_RATE, gt=0, le=1.0, description="auto-exposure: longest exposure, s "
                              "(default: the frame period at the Nao's 30 fps)")
    max_gain: float = Field(8.0, ge=1.0, le=64.0, description="auto-exposure: highest analog gain")
    light: float = Field(1.0, gt=0, le=100.0, description="scene light relative to the rendered one (a dimmer "
                         "or brighter room with the same lamps: MuJoCo's lighting is linear)")


class DistortionParams(BaseModel):
    """Radial-tangential lens distortion (OpenCV plumb_bob), carried in the image message's D."""

    model_config = {"extra": "forbid"}

    enabled: bool = Field(False, description="distort the images; their messages carry D")
    coefficients: tuple[float, float, float, float, float] = Field(
        (-0.06, 0.01, 0.0, 0.0, 0.0), description="k1 k2 p1 p2 k3 (not published for the Nao: a mild barrel, "
        "about 13 px at the corners)")


class CameraParams(BaseModel):
    """The simulated camera's imperfections, each off unless enabled (docs/sim.md, "The camera model")."""

    model_config = {"extra": "forbid"}

    noise: NoiseParams = Field(default_factory=NoiseParams)
    blur: BlurParams = Field(default_factory=BlurParams)
    exposure: ExposureParams = Field(default_factory=ExposureParams)
    distortion: DistortionParams = Field(default_factory=DistortionParams)
    seed: int | None = Field(None, description="noise seed; default: the simulation's seed")

    @property
    def active(self) -> bool:
        return any(p.enabled for p in (self.noise, self.blur, self.exposure, self.distortion))

    @model_validator(mode="after")
    def _exposure_limits(self) -> CameraParams:
        e = self.exposure
        if e.auto and e.time_s > e.max_time_s:
            raise ValueError(f"exposure.time_s ({e.time_s:g}) exceeds exposure.max_time_s ({e.max_time_s:g})")
        return self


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
    camera: CameraParams | None = Field(None, description="camera model {noise, blur, exposure, distortion}, "
                                        "each off unless enabled; null: an ideal pinhole camera")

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
